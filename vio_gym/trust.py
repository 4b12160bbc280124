"""The trust model, in one place: which values read from data may name code or files.

Scenario files, spec files, result folders and the values given on the command line are
data. No such value selects code to import, a file whose content is executed, or a path
outside the folders the user named, except with the user's explicit permission:
``--allow-import`` on the command line, ``allow_import=True`` in the API. Without it the
input is refused with one line naming the key and saying why, before anything runs or is
written.

Every config key of every estimator (and every perturbation argument) is declared here
with the kind of value it takes (:data:`ESTIMATOR_KEYS`, :data:`WRAPPER_KEYS`):

``value``
    a number, flag, choice or a mapping of those: names nothing.
``module``
    a ``"module:attr"`` string that is imported and called (``gt_replay``'s ``fail_if``).
    Always refused without permission.
``execute``
    a file whose content is run: an OpenVINS build manifest (its bridge module is
    loaded), an external spec (its command runs). Refused without permission unless it
    is vio_gym's own (a shipped spec; a build in vio_gym's OpenVINS cache).
``read`` / ``write``
    a file read (a vocabulary) or a folder written into (a work folder). Allowed inside
    the folders the user named (see below) and vio_gym's cache; ``read`` also inside
    vio_gym's installed packages, ``write`` inside the system temp folder (the default
    parent of work folders); anything else needs permission.
``settings``
    a mapping handed on to the system's own settings (OpenVINS's options, ORB-SLAM3's
    extra settings, sequence options): every string in it that looks like a path (or
    sits under a key like ``*file*``, ``*path*``, ``*folder*``, ``*_dir``) is checked as
    ``read``.
``sequence``
    a sequence id: a catalogue name (``synthetic/tunnel``) names nothing; ``scheme:PATH``
    reads PATH (``read``).

A key no declaration covers (a third party's estimator without ``config_keys``, or a key
its declaration does not list) is judged by its value: a string that looks like
``module:attr``, or a path to a code file (``.py``, ``.so``, ``.sh``...), is refused; any
other path-like string is checked as ``read``.

The folders the user named: the folder of the scenario file a value came from (``file``),
else the current folder (a value given on the command line or in the API), or the
``roots`` a caller passes.

A third party declares its factory's keys with a ``config_keys`` attribute
(``{key: kind}``, kinds as above); a factory not in :data:`ESTIMATOR_KEYS` may also define
``untrusted_code(config) -> str | None``, a description of code a config would run
beyond the installed packages, or None (vio_gym's own factories are judged by the table
alone).
"""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

from vio_gym.errors import EstimatorError, PerturbationError, VioGymError

PERMISSION = "--allow-import (allow_import=True in the API)"

VALUE, MODULE, EXECUTE, READ, WRITE, SETTINGS, SEQUENCE = (
    "value", "module", "execute", "read", "write", "settings", "sequence")
#: Every kind of config value (see the module docstring).
KINDS = (VALUE, MODULE, EXECUTE, READ, WRITE, SETTINGS, SEQUENCE)
#: Kinds of keys that name code or files (a test lists them all and shows each refused).
NAMING_KINDS = (MODULE, EXECUTE, READ, WRITE, SETTINGS, SEQUENCE)

#: Suffixes of files that are code: an undeclared value naming one is refused.
CODE_SUFFIXES = (".py", ".pyc", ".pyw", ".so", ".dylib", ".dll", ".pyd", ".sh", ".bash", ".exe",
                 ".bat", ".cmd", ".pth", ".whl", ".egg")
_MODULE_REF = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_][\w.]*$")
_FILE_NAME = re.compile(r"^[^\s:]+\.[A-Za-z][A-Za-z0-9]{0,5}$")
_PATH_KEY = re.compile(r"(file|path|folder|(^|[_.])dirs?($|[_.]))", re.IGNORECASE)


@dataclass(frozen=True)
class Key:
    """One declared config key: its kind, and (``execute``) the test of values vio_gym
    vouches for, as ``"module:function"`` of an installed vio_gym module."""

    kind: str
    own: str | None = None
    what: str = ""


@dataclass(frozen=True)
class Schema:
    """The declared config keys of one factory.

    Attributes:
        keys: ``{key: kind or Key}``.
        fields_of: ``"module:Class"`` of a dataclass whose every field is also a ``value``
            key (the MSCKF's and the sliding window's settings, given as keywords).
    """

    keys: Mapping[str, str | Key]
    fields_of: str | None = None

    def kind_of(self, key: str) -> Key | None:
        k = self.keys.get(key)
        if k is None and self.fields_of is not None and key in _dataclass_fields(self.fields_of):
            return Key(VALUE)
        if k is None:
            return None
        return k if isinstance(k, Key) else Key(k)

    def all_keys(self) -> dict[str, Key]:
        out = {name: Key(VALUE) for name in (_dataclass_fields(self.fields_of) if self.fields_of else ())}
        out.update({k: (v if isinstance(v, Key) else Key(v)) for k, v in self.keys.items()})
        return out


_TRUTH_KEYS = {"sequence": SEQUENCE, "sequence_options": SETTINGS}
_EXTERNAL_KEYS = {"timeout": VALUE, "options": SETTINGS, "vocabulary": READ, "workdir": WRITE,
                  "keep_workdir": VALUE}
_DEAD_RECKONING = Schema({
    "init": VALUE, "method": VALUE, "bias_gyro": VALUE, "bias_accel": VALUE, "static_start": VALUE,
    "static_window": VALUE, "static_max_motion": VALUE, **_TRUTH_KEYS})

#: The config keys of every estimator shipped with vio_gym, by factory (``module:qualname``).
ESTIMATOR_KEYS: dict[str, Schema] = {
    "vio_gym_adapters.baselines:GroundTruthReplay": Schema({
        "position_noise": VALUE, "rotation_noise": VALUE, "init_time": VALUE, "failure_time": VALUE,
        "recover_time": VALUE, "raise_at": VALUE, "tolerance": VALUE, "params": VALUE,
        "param_bounds": VALUE, "fail_if": MODULE, "trigger_time": VALUE, "world": VALUE,
        "final": VALUE, **_TRUTH_KEYS}),
    "vio_gym_adapters.baselines:DeadReckoning": _DEAD_RECKONING,
    "vio_gym_adapters.baselines:RawDeadReckoning": _DEAD_RECKONING,
    "vio_gym_adapters.msckf.msckf:Msckf": Schema(
        {"config": VALUE}, fields_of="vio_gym_adapters.msckf.config:MsckfConfig"),
    "vio_gym_adapters.sliding_window.estimator:SlidingWindow": Schema(
        {"config": VALUE}, fields_of="vio_gym_adapters.sliding_window.config:SlidingWindowConfig"),
    "vio_gym_adapters.orbslam3.adapter:OrbSlam3": Schema({
        "vocabulary": READ, "vocabulary_options": SETTINGS, "options": VALUE, "timeout": VALUE,
        "open_timeout": VALUE, "recently_lost": VALUE, "jump_translation": VALUE,
        "jump_rotation_deg": VALUE, "settings_drop": VALUE, "settings_extra": SETTINGS,
        "workdir": WRITE, "keep_workdir": VALUE}),
    "vio_gym_adapters.openvins.adapter:OpenVins": Schema({
        "options": SETTINGS, "online_calibration": VALUE, "timeout": VALUE, "open_timeout": VALUE,
        "build": Key(EXECUTE, own="vio_gym_adapters.openvins.build:is_own_build",
                     what="a build manifest whose bridge module is loaded"),
        "workdir": WRITE, "keep_workdir": VALUE}),
    "vio_gym_adapters.schurvins.adapter:SchurVinsLive": Schema({
        "options": SETTINGS, "imu_noise": VALUE, "timeout": VALUE, "open_timeout": VALUE,
        "build": Key(EXECUTE, own="vio_gym_adapters.schurvins.build:is_own_build",
                     what="a build manifest whose bridge module is loaded"),
        "workdir": WRITE, "keep_workdir": VALUE}),
    "vio_gym_adapters.external.adapter:ExternalProcess": Schema({
        "spec": Key(EXECUTE, own="vio_gym_adapters.external.spec:is_shipped_spec_value",
                    what="an external spec whose command is run"),
        **_EXTERNAL_KEYS}),
    **{f"vio_gym_adapters.external.adapter:{cls}": Schema(_EXTERNAL_KEYS)
       for cls in ("OpenVinsRos", "SchurVins", "AirSlam", "OrbSlam3Upstream")},
}

#: The arguments of every perturbation (:data:`vio_gym.wrappers.PERTURBATIONS`). A
#: perturbation spec has no ``--allow-import`` path: every argument must stay a ``value``.
WRAPPER_KEYS: dict[str, dict[str, str]] = {
    name: {**dict.fromkeys(args, VALUE), "schedule": VALUE}  # schedule: times and fractions only
    for name, args in {
        "ImuBias": ("sensor", "x", "magnitude", "nominal", "axis"),
        "ImuNoise": ("sensor", "x", "target", "nominal", "added_density", "random_walk"),
        "ExtrinsicRotationError": ("angle", "axis", "mode", "cameras"),
        "ExtrinsicTranslationError": ("offset", "axis", "mode", "cameras"),
        "FocalLengthError": ("scale", "cameras"),
        "PrincipalPointError": ("offset", "direction", "cameras"),
        "DistortionError": ("scale", "cameras"),
        "Occlusion": ("rate", "dynamics", "style", "depth", "footprint", "speed"),
        "TimeOffset": ("offset", "target"),
        "Photometric": ("brightness", "contrast", "gamma"),
        "ImageNoise": ("sigma",),
        "MotionBlur": ("length", "angle"),
        "FrameDrop": ("rate",),
        "ImuGap": ("duration", "start"),
    }.items()
}


def _import(ref: str) -> Any:
    import importlib

    module, _, attr = ref.partition(":")
    obj: Any = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def _dataclass_fields(ref: str | None) -> tuple[str, ...]:
    import dataclasses

    if ref is None:
        return ()
    return tuple(f.name for f in dataclasses.fields(_import(ref)))


def factory_id(factory: Any) -> str:
    """``module:qualname`` of a factory: its key in :data:`ESTIMATOR_KEYS`."""
    return f"{getattr(factory, '__module__', '?')}:{getattr(factory, '__qualname__', type(factory).__qualname__)}"


def schema_of(factory: Any) -> Schema | None:
    """The declared keys of ``factory``: vio_gym's table, else its ``config_keys``, else
    the table's entry of the nearest vio_gym class it derives from (keys it adds are then
    undeclared), else None."""
    found = ESTIMATOR_KEYS.get(factory_id(factory))
    if found is not None:
        return found
    own = getattr(factory, "config_keys", None)
    if isinstance(own, Mapping):
        bad = {k: v for k, v in own.items() if (v.kind if isinstance(v, Key) else v) not in KINDS}
        if bad:
            raise EstimatorError(f"config_keys of {factory_id(factory)} has unknown kind(s) {bad}; "
                                 f"kinds: {', '.join(KINDS)}", field="config_keys")
        return Schema(dict(own))
    for base in getattr(factory, "__mro__", ())[1:]:
        found = ESTIMATOR_KEYS.get(factory_id(base))
        if found is not None:
            return found
    return None


# -- the folders values may name -----------------------------------------------------------
def _real(path: str | PathLike[str]) -> Path:
    return Path(os.path.realpath(Path(path).expanduser()))


def _inside(path: Path, roots: Iterable[Path]) -> bool:
    return any(path == r or r in path.parents for r in roots)


def user_roots(file: str | PathLike[str] | None = None,
               roots: Iterable[str | PathLike[str]] | None = None) -> list[Path]:
    """The folders the user named: ``roots`` if given, else the folder of ``file`` (a
    scenario or spec file), else the current folder."""
    if roots is not None:
        return [_real(r) for r in roots]
    if file is not None and str(file) and not str(file).startswith("-"):
        return [_real(Path(file)).parent]
    return [_real(Path.cwd())]


def _own_roots(*, write: bool = False) -> list[Path]:
    """vio_gym's own folders: its cache, and its installed packages (read only) or the
    system temp folder (write only: the default parent of every work folder)."""
    from vio_gym.data.frame_cache import cache_root

    out = [_real(cache_root())]
    if write:
        return [*out, _real(tempfile.gettempdir())]
    import vio_gym

    out.append(_real(Path(vio_gym.__file__).parent))
    try:
        import vio_gym_adapters

        out.append(_real(Path(vio_gym_adapters.__file__).parent))
    except ImportError:
        pass
    return out


# -- judging values ------------------------------------------------------------------------
def looks_like_module(value: Any) -> bool:
    """True for a ``module:attr`` string (``os:system``, ``pkg.mod:fn``)."""
    return isinstance(value, str) and bool(_MODULE_REF.match(value.strip()))


def looks_like_path(value: Any, key: str = "") -> bool:
    """True for a string that names a file or folder: it has a separator, starts with
    ``~``, is a file name with a suffix, or sits under a key that names files."""
    if isinstance(value, PathLike):
        return True
    if not isinstance(value, str) or not value.strip():
        return False
    s = value.strip()
    if "/" in s or "\\" in s or s.startswith("~") or s in (".", ".."):
        return True
    if _FILE_NAME.match(s):
        return True
    return bool(key) and bool(_PATH_KEY.search(key.rsplit(".", 1)[-1])) and not _is_number(s)


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _walk(value: Any, where: str) -> Iterator[tuple[str, Any]]:
    """``(key path, leaf)`` of every leaf in nested mappings and lists."""
    if isinstance(value, Mapping):
        for k, v in value.items():
            yield from _walk(v, f"{where}.{k}")
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            yield from _walk(v, f"{where}[{i}]")
    else:
        yield where, value


class _Judge:
    def __init__(self, roots: list[Path]) -> None:
        self.roots = roots
        self._own: dict[bool, list[Path]] = {}

    def own(self, write: bool) -> list[Path]:
        if write not in self._own:
            self._own[write] = _own_roots(write=write)
        return self._own[write]

    def path(self, where: str, value: Any, *, write: bool = False) -> str | None:
        if not isinstance(value, (str, PathLike)) or not str(value).strip():
            return None
        real = _real(value)
        if _inside(real, self.roots + self.own(write)):
            return None
        verb = "writes into" if write else "reads"
        named = " or ".join(str(r) for r in self.roots)
        shown = repr(str(value)) + ("" if str(real) == str(value) else f" ({real})")
        return (f"config key {where!r} {verb} {shown}, outside the folders the user named "
                f"({named}) and vio_gym's cache")

    def settings(self, where: str, value: Any) -> str | None:
        for leaf_where, leaf in _walk(value, where):
            if looks_like_path(leaf, leaf_where):
                why = self.path(leaf_where, leaf)
                if why is not None:
                    return why
        return None

    def undeclared(self, where: str, value: Any) -> str | None:
        for leaf_where, leaf in _walk(value, where):
            if looks_like_module(leaf):
                return (f"config key {leaf_where!r} is not declared and its value {leaf!r} names "
                        "a module to import")
            if looks_like_path(leaf, leaf_where):
                if str(leaf).strip().lower().endswith(CODE_SUFFIXES):
                    return (f"config key {leaf_where!r} is not declared and its value {str(leaf)!r} "
                            "names a code file")
                why = self.path(leaf_where, leaf)
                if why is not None:
                    return why
        return None

    def key(self, where: str, key: Key, value: Any) -> str | None:
        if value is None or key.kind == VALUE:
            return None
        if key.kind == MODULE:
            if isinstance(value, str):
                module, _, attr = value.partition(":")
                return (f"config key {where!r} names code: {value!r} imports module {module!r}"
                        + (f" and calls {attr!r}" if attr else ""))
            return None  # a callable given in the API is the caller's own code
        if key.kind == EXECUTE:
            if key.own is not None and _import(key.own)(value):
                return None
            if isinstance(value, Mapping):
                return f"config key {where!r} is an inline spec: it runs the command it names"
            what = f", {key.what}," if key.what else ""
            return (f"config key {where!r} names {str(value)!r}{what} which is not vio_gym's own: "
                    "the code it names would run")
        if key.kind in (READ, WRITE):
            return self.path(where, value, write=key.kind == WRITE)
        if key.kind == SETTINGS:
            return self.settings(where, value)
        if key.kind == SEQUENCE:
            if not isinstance(value, str):
                return None
            scheme, sep, rest = value.partition(":")
            if sep and rest:
                return self.path(where, rest)
            return None
        raise EstimatorError(f"unknown kind {key.kind!r} declared for {where!r}", field=where)


def config_problems(factory: Any, config: Mapping[str, Any], *,
                    roots: list[Path] | None = None) -> list[str]:
    """Every value of ``config`` (for ``factory``) that names code or a file it may not,
    as one description each; empty when the config names only vio_gym's own code and
    files inside ``roots`` (default: the current folder)."""
    judge = _Judge(user_roots() if roots is None else roots)
    schema = schema_of(factory)
    out: list[str] = []
    for key, value in config.items():
        declared = None if schema is None else schema.kind_of(str(key))
        why = (judge.undeclared(str(key), value) if declared is None
               else judge.key(str(key), declared, value))
        if why is not None:
            out.append(why)
    # vio_gym's own table decides for its own factories; a third party's hook adds to it
    hook = None if factory_id(factory) in ESTIMATOR_KEYS else getattr(factory, "untrusted_code", None)
    if not out and hook is not None:
        what = hook(dict(config))
        if what is not None:
            out.append(what)
    return out


def is_import_path(name: str) -> bool:
    """True for ``module:Class`` estimator names (imported, not looked up in the registry)."""
    return ":" in name


def untrusted_code(name: str, config: Mapping[str, Any], *,
                   roots: Iterable[str | PathLike[str]] | None = None) -> str | None:
    """What estimator ``name`` with ``config`` would run or touch beyond vio_gym's own code
    and the folders the user named (``roots``, default the current folder), or None. An
    unknown or unloadable name is not judged here (None): the registry reports it."""
    if is_import_path(name):
        return f"estimator {name!r} is an import path: it imports module {name.partition(':')[0]!r} and runs its code"
    from vio_gym.estimators import load_estimator

    try:
        factory = load_estimator(name)
    except VioGymError:
        return None
    problems = config_problems(factory, config, roots=None if roots is None else user_roots(roots=roots))
    return problems[0] if problems else None


def check_trusted(
    name: str,
    config: Mapping[str, Any],
    *,
    allow_import: bool,
    file: str | PathLike[str] | None = None,
    field: str = "estimator",
    roots: Iterable[str | PathLike[str]] | None = None,
) -> None:
    """Refuse (EstimatorError naming ``file`` and ``field``) an estimator, or a config
    value, that would run code or touch a file the user did not name, unless ``allow_import``.

    The folders the user named are ``roots``, else the folder of ``file``, else the
    current folder (:func:`user_roots`).
    """
    if allow_import:
        return
    what = untrusted_code(name, config, roots=user_roots(file, roots))
    if what is not None:
        raise EstimatorError(
            f"{what}; scenario, spec and config values are data, so this needs {PERMISSION}",
            file=file, field=field,
        )


def check_sequence(sequence_id: str, options: Mapping[str, Any], *, allow_import: bool,
                   file: str | PathLike[str], field: str) -> None:
    """Refuse (ScenarioError naming ``file`` and ``field``) a sequence of a scenario file
    whose id (``scheme:PATH``) or options name a file or folder outside the folders the
    user named -- the scenario file's folder and the current folder -- and vio_gym's
    cache, unless ``allow_import``."""
    if allow_import:
        return
    from vio_gym.errors import ScenarioError

    judge = _Judge([*user_roots(file), _real(Path.cwd())])
    scheme, sep, rest = sequence_id.partition(":")
    why = judge.path(f"{field}.id", rest) if sep and rest and looks_like_path(rest) else None
    if why is None:
        why = judge.settings(f"{field}.options", dict(options))
    if why is not None:
        why = why.replace("config key", "sequence", 1)
        raise ScenarioError(f"{why}; scenario files are data, so this needs {PERMISSION}",
                            file=file, field=field)


def check_read(path: str | PathLike[str], *, allow_import: bool, file: str | PathLike[str], field: str) -> None:
    """Refuse (ScenarioError naming ``file`` and ``field``) a file a scenario file names to
    be read (its ``levels:`` table file) outside the folders the user named -- the
    scenario file's folder and the current folder -- and vio_gym's own, unless ``allow_import``."""
    if allow_import:
        return
    from vio_gym.errors import ScenarioError

    why = _Judge(list(dict.fromkeys([*user_roots(file), _real(Path.cwd())]))).path(field, path)
    if why is not None:
        why = why.replace("config key", "key", 1)
        raise ScenarioError(f"{why}; scenario files are data, so this needs {PERMISSION}", file=file, field=field)


def check_perturbation(name: str, arguments: Mapping[str, Any], *,
                       file: str | PathLike[str] | None = None, field: str = "perturbations") -> None:
    """Refuse a perturbation argument that is not declared a ``value`` in :data:`WRAPPER_KEYS`
    and looks like a module or a path (a perturbation spec has no ``--allow-import`` path)."""
    declared = WRAPPER_KEYS.get(name, {})
    for key, value in arguments.items():
        if declared.get(str(key)) == VALUE:
            continue
        for where, leaf in _walk(value, f"{name}.{key}"):
            if looks_like_module(leaf) or looks_like_path(leaf, where):
                raise PerturbationError(f"argument {where!r} is not declared and its value "
                                        f"{leaf!r} names a module or a file", file=file, field=field)


def declared_naming_keys() -> list[tuple[str, str, str]]:
    """``(factory, key, kind)`` of every declared estimator key that can name code or a file."""
    return sorted((fid, key, k.kind) for fid, schema in ESTIMATOR_KEYS.items()
                  for key, k in schema.all_keys().items() if k.kind in NAMING_KINDS)


__all__ = ["PERMISSION", "KINDS", "NAMING_KINDS", "ESTIMATOR_KEYS", "WRAPPER_KEYS", "Key", "Schema",
           "check_trusted", "check_perturbation", "untrusted_code", "config_problems", "schema_of",
           "factory_id", "user_roots", "looks_like_path", "looks_like_module", "is_import_path",
           "declared_naming_keys"]
