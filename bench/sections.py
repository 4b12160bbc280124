"""Each bench writes its own section of ``bench/RESULTS.md``.

A section is the text between two marker comments::

    <!-- bench:msckf begin -->
    <!-- provenance {"script": "bench/bench_msckf.py", "commit": "abc1234", ...} -->
    *Written by `bench/bench_msckf.py` at commit abc1234 on 2026-12-16 15:30 UTC, ...*

    ## MSCKF (`bench/bench_msckf.py`)
    ...
    <!-- bench:msckf end -->

The provenance comment is machine-readable (JSON): the script, the commit and whether the
tree was dirty, the UTC date, the load average and the versions of everything the numbers
depend on (the synthetic generator and texture atlas, the estimators measured). A test
compares those versions with the current code, so a section measured on an older
generator or estimator is caught as stale; ``make bench`` rewrites every section.

Use from a bench script::

    from sections import write_section      # bench/ is on sys.path when a script runs
    write_section("msckf", markdown, script=__file__, estimators=["msckf"])

Text outside the markers (the file's introduction) is left alone; a new section is
appended at the end.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import re
import subprocess
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "RESULTS.md"

if str(ROOT) not in sys.path:  # a bench run as a script from anywhere imports vio_gym from here
    sys.path.insert(0, str(ROOT))

_NAME = re.compile(r"^[a-z0-9][a-z0-9_.-]*$")
_BLOCK = re.compile(
    r"<!-- bench:(?P<name>[a-z0-9][a-z0-9_.-]*) begin -->\n(?P<body>.*?)<!-- bench:(?P=name) end -->\n?",
    re.S,
)
_PROVENANCE = re.compile(r"<!-- provenance (?P<json>\{.*?\}) -->")


@dataclass(frozen=True)
class Section:
    """One generated section: its name, provenance (parsed JSON) and text."""

    name: str
    provenance: dict
    text: str


def estimator_version(name: str) -> str:
    """The ``version`` attribute of a registered estimator's class ("unversioned" if none)."""
    from vio_gym.estimators import load_estimator

    return str(getattr(load_estimator(name), "version", "unversioned"))


def current_versions(estimators: Iterable[str] = (), synthetic: bool = True) -> dict[str, str]:
    """Versions of what a section's numbers depend on, as recorded in its provenance."""
    versions: dict[str, str] = {}
    if synthetic:
        from vio_gym.data.synthetic.sequence import GENERATOR_VERSION
        from vio_gym.data.synthetic.texture import _ATLAS_VERSION

        versions["synthetic_generator"] = str(GENERATOR_VERSION)
        versions["synthetic_atlas"] = str(_ATLAS_VERSION)
    for name in sorted(set(estimators)):
        versions[f"estimator:{name}"] = estimator_version(name)
    return versions


def _git(*args: str) -> str:
    try:
        out = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return ""
    return out.stdout.strip()


def provenance(script: str, estimators: Iterable[str] = (), synthetic: bool = True) -> dict:
    """What a section records about how its numbers were made."""
    script_path = Path(script).resolve()
    try:
        script_rel = str(script_path.relative_to(ROOT))
    except ValueError:
        script_rel = script_path.name
    return {
        "script": script_rel,
        "commit": _git("rev-parse", "--short=10", "HEAD") or "unknown",
        # the results file itself is rewritten bench after bench: not a change of the code
        "dirty": bool(_git("status", "--porcelain", "--untracked-files=no", "--", ".",
                           ":(exclude)bench/RESULTS.md")),
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "load": [round(x, 2) for x in os.getloadavg()],
        "cpus": os.cpu_count(),
        "versions": current_versions(estimators, synthetic),
        "argv": [portable_argument(a) for a in sys.argv[1:]],
    }


def portable_argument(arg: str) -> str:
    """``arg`` as the section may record it: an absolute path inside the repository or
    ``../shared`` relative to the repository, any other (a scratch file of this machine) as
    ``<scratch>/NAME``, so RESULTS.md names no path of the machine it was measured on (also
    as ``--opt=PATH``)."""
    key, eq, value = arg.partition("=") if arg.startswith("--") and "=" in arg else ("", "", arg)
    path = Path(value)
    if path.is_absolute():
        resolved = path.resolve()
        tops = (ROOT, (ROOT.parent / "shared").resolve())
        if any(resolved == top or top in resolved.parents for top in tops):
            value = os.path.relpath(resolved, ROOT)  # bench/x, ../shared/data/x
        else:
            value = f"<scratch>/{path.name}"
    return f"{key}{eq}{value}"


def render_section(name: str, body: str, prov: dict) -> str:
    """The marked-up text of a section (markers, provenance comment, one human line, body)."""
    if not _NAME.match(name):
        raise ValueError(f"section name {name!r}: use lower-case letters, digits, '_', '-', '.'")
    load = "/".join(f"{x:.1f}" for x in prov["load"])
    versions = ", ".join(f"{k} {v}" for k, v in prov["versions"].items()) or "none"
    dirty = " (with uncommitted changes)" if prov.get("dirty") else ""
    args = " ".join(prov.get("argv") or [])
    command = f"`python {prov['script']}{' ' + args if args else ''}`"
    human = (
        f"*Written by {command} at commit {prov['commit']}{dirty} on {prov['date']}; "
        f"load average {load} on {prov['cpus']} cores; versions: {versions}.*"
    )
    text = body.strip("\n")
    return (
        f"<!-- bench:{name} begin -->\n<!-- provenance {json.dumps(prov, sort_keys=True)} -->\n"
        f"{human}\n\n{text}\n<!-- bench:{name} end -->\n"
    )


def table(header: list[str], rows: list[list[object]], align: str | None = None) -> str:
    """A Markdown table; ``align`` one of ``l``/``r`` per column (default: first left, rest right)."""
    align = align or "l" + "r" * (len(header) - 1)
    rule = ["---:" if a == "r" else "---" for a in align]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(rule) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def bench_arguments(parser) -> None:
    """The options every bench shares: ``--dry-run`` prints the section without writing it."""
    parser.add_argument("--dry-run", action="store_true",
                        help="print the section instead of writing it into bench/RESULTS.md")


def publish(name: str, body: str, args, *, script: str, estimators: Iterable[str] = (),
            synthetic: bool = True) -> None:
    """Print the section and, unless ``--dry-run``, write it (:func:`write_section`)."""
    print(body)
    if not getattr(args, "dry_run", False):
        out = write_section(name, body, script=script, estimators=estimators, synthetic=synthetic)
        print(f"\nwrote section {name!r} of {out}")


def read_sections(path: str | os.PathLike[str] = RESULTS) -> dict[str, Section]:
    """Every generated section of a results file, by name."""
    text = Path(path).read_text(encoding="utf-8")
    found: dict[str, Section] = {}
    for m in _BLOCK.finditer(text):
        p = _PROVENANCE.search(m.group("body"))
        prov = json.loads(p.group("json")) if p else {}
        found[m.group("name")] = Section(m.group("name"), prov, m.group(0))
    return found


def write_section(
    name: str,
    body: str,
    *,
    script: str,
    estimators: Iterable[str] = (),
    synthetic: bool = True,
    path: str | os.PathLike[str] = RESULTS,
) -> Path:
    """Replace (or append) section ``name`` of the results file, atomically.

    ``body`` is the section's Markdown (its own ``##`` heading included); ``script`` the
    bench's file (``__file__``); ``estimators`` the registered names whose numbers it holds.
    """
    from vio_gym.atomic import atomic_write

    path = Path(path)
    new = render_section(name, body, provenance(script, estimators, synthetic))
    old = path.read_text(encoding="utf-8") if path.exists() else ""
    for m in _BLOCK.finditer(old):
        if m.group("name") == name:
            text = old[: m.start()] + new + old[m.end():]
            break
    else:
        text = old.rstrip("\n") + ("\n\n" if old.strip() else "") + new
    return atomic_write(path, text)
