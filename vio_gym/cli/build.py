"""``vio-gym build {openvins,schurvins} --source DIR_OR_TARBALL``: build a real system from source into the cache."""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable

COMMAND = "build"
HELP = "build a real system from its source into the vio_gym cache (openvins, schurvins)"

_STEP = re.compile(r"^(?P<stage>[^:]+: [^:]+): \[\s*(?P<pct>\d+)%\]")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("system", choices=["openvins", "schurvins"], help="the system to build")
    parser.add_argument("--source", required=True, metavar="DIR_OR_TARBALL",
                        help="the system's source: a checkout or a .tar.gz (e.g. "
                             "../shared/third_party/open_vins-6948812.tar.gz, "
                             "../shared/third_party/schurvins-d8ab6df.tar.gz)")
    parser.add_argument("-j", "--jobs", type=int, default=None,
                        help="parallel compile jobs (default: the number of CPUs)")


def progress_printer(stream=None) -> Callable[[str], None]:
    """One progress line: rewritten in place on a terminal, else printed every 10 %."""
    out = stream or sys.stderr
    tty = out.isatty()
    last: dict[str, int] = {}

    def show(line: str) -> None:
        if tty:
            out.write("\r" + line[:100].ljust(100))
            out.flush()
            return
        m = _STEP.match(line)
        if m is not None:
            stage, pct = m.group("stage"), int(m.group("pct"))
            if stage in last and pct < last[stage] + 10 and pct != 100:
                return
            last[stage] = pct
        print(line, file=out, flush=True)

    return show


def run(args: argparse.Namespace) -> int:
    if args.system == "schurvins":
        return _run_schurvins(args)
    from vio_gym_adapters.openvins.build import build_openvins

    show = progress_printer()
    try:
        built = build_openvins(args.source, jobs=args.jobs, progress=show)
    finally:
        if sys.stderr.isatty():
            sys.stderr.write("\n")
    note = f"built in {built.seconds:.0f} s" if built.seconds else "cached"
    print(f"openvins: {note}: bridge {built.bridge}")
    print(f"openvins: library {built.library}")
    return 0


def _run_schurvins(args: argparse.Namespace) -> int:
    from vio_gym_adapters.schurvins.build import build_schurvins

    show = progress_printer()
    try:
        built = build_schurvins(args.source, jobs=args.jobs, progress=show)
    finally:
        if sys.stderr.isatty():
            sys.stderr.write("\n")
    note = f"built in {built.seconds:.0f} s" if built.seconds else "cached"
    print(f"schurvins: {note}: bridge {built.bridge}")
    print(f"schurvins: library {built.library} (compiled in {built.library_seconds:.0f} s wall, "
          f"{built.library_cpu_seconds:.0f} s CPU)")
    return 0
