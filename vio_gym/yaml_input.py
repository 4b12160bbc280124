"""YAML a user wrote: files and ``KEY=VALUE`` options, parsed in one place.

A malformed document raises the caller's typed error (a
:class:`~vio_gym.errors.VioGymError` subclass) naming the file and the line PyYAML
points at, so every YAML input fails the same way and the command line prints one line.
"""

from __future__ import annotations

from collections.abc import Iterable
from os import PathLike
from typing import Any

from vio_gym.errors import VioGymError

#: How deep a YAML document a user wrote may nest (mappings and lists): far beyond any
#: scenario, spec or calibration, far below the recursion limits of the parser and of
#: whatever walks the data later (JSON, freezing, hashing).
MAX_DEPTH = 32


def load_yaml(
    text: str,
    *,
    error: type[VioGymError] = VioGymError,
    file: str | PathLike[str] | None = None,
    field: str | None = None,
    strict: bool = False,
) -> Any:
    """``yaml.safe_load(text)``; malformed YAML raises ``error`` naming ``file`` and the line.

    With ``strict`` (scenario files, level tables, perturbation specs), a key written twice
    in one mapping and a document nested deeper than :data:`MAX_DEPTH` are errors too
    (PyYAML keeps the last of two keys silently); the line is the second key's.
    """
    import yaml

    try:
        if not strict:
            return yaml.safe_load(text)
        return _strict_load(text, error, file=file, field=field)
    except yaml.YAMLError as exc:
        raise yaml_error(exc, error, file=file, field=field) from None
    except RecursionError:
        raise error(f"malformed YAML (nested deeper than {MAX_DEPTH} levels)", file=file, field=field) from None


def compose_yaml(
    text: str,
    *,
    error: type[VioGymError] = VioGymError,
    file: str | PathLike[str] | None = None,
) -> Any:
    """The node tree of ``text`` (for line numbers), with the errors of :func:`load_yaml`."""
    import yaml

    try:
        return yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        raise yaml_error(exc, error, file=file) from None
    except RecursionError:
        raise error(f"malformed YAML (nested deeper than {MAX_DEPTH} levels)", file=file) from None


def _strict_load(text: str, error: type[VioGymError], *, file: Any, field: str | None) -> Any:
    import yaml

    class Loader(yaml.SafeLoader):
        depth = 0

        def compose_node(self, parent, index):  # noqa: ANN001 - PyYAML's hook
            self.depth += 1
            try:
                if self.depth > MAX_DEPTH:
                    mark = self.peek_event().start_mark
                    raise error(f"malformed YAML (nested deeper than {MAX_DEPTH} levels)", file=file,
                                field=field, line=mark.line + 1)
                return super().compose_node(parent, index)
            finally:
                self.depth -= 1

        def construct_mapping(self, node, deep=False):  # noqa: ANN001 - PyYAML's hook
            if isinstance(node, yaml.MappingNode):
                seen: set = set()
                for key_node, _ in node.value:  # the keys written here (a merge '<<' may be overridden)
                    if key_node.tag == "tag:yaml.org,2002:merge":
                        continue
                    key = self.construct_object(key_node, deep=True)
                    try:
                        twice = key in seen
                        seen.add(key)
                    except TypeError:  # an unhashable key: PyYAML's own error follows
                        continue
                    if twice:
                        where = f"{field}.{key}" if field else str(key)
                        raise error(f"key {key!r} is written twice in one mapping (YAML keeps only "
                                    "the last: remove one)", file=file, field=where,
                                    line=key_node.start_mark.line + 1)
            return super().construct_mapping(node, deep=deep)

    loader = Loader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def yaml_error(
    exc: Exception,
    error: type[VioGymError] = VioGymError,
    *,
    file: str | PathLike[str] | None = None,
    field: str | None = None,
) -> VioGymError:
    """The typed error for a ``yaml.YAMLError`` (for callers that also compose the node tree)."""
    mark = getattr(exc, "problem_mark", None)
    return error(
        f"malformed YAML ({getattr(exc, 'problem', None) or exc})",
        file=file, field=field, line=None if mark is None else mark.line + 1,
    )


def parse_key_values(
    items: Iterable[str], *, field: str, error: type[VioGymError] = VioGymError
) -> dict[str, Any]:
    """``["seed=3", "noise_free=true"]`` -> ``{"seed": 3, "noise_free": True}`` (YAML values).

    Args:
        items: the ``KEY=VALUE`` strings of a repeatable command-line option.
        field: the option's name for error messages (``"--option"``).
        error: the error type raised for a missing ``=``, an empty key or a bad value.
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise error(f"expected KEY=VALUE, got {item!r}", field=field)
        out[key] = load_yaml(value, error=error, field=f"{field} {key}")
    return out
