"""The ``vio-gym`` command line.

Each subcommand is a module in this package defining ``COMMAND`` (its name), ``HELP``
(one line), ``add_arguments(parser)`` and ``run(args) -> int``. Modules keep heavy
imports inside ``run`` so ``vio-gym --help`` stays fast.

User errors (:class:`vio_gym.errors.VioGymError`, and ``OSError`` such as an output
folder that cannot be created) print as one line on stderr and exit with code 2;
nothing else is printed. A malformed command line (an unknown flag, ``--seed abc``) is
the same one line (``vio-gym: error: run: argument --seed: ...``), not argparse's usage
block.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

from vio_gym import __version__
from vio_gym.errors import DataWarning, VioGymError


def _commands() -> list:
    mods = []
    for info in pkgutil.iter_modules(__path__):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(mod, "COMMAND") and hasattr(mod, "run"):
            mods.append(mod)
    return sorted(mods, key=lambda m: m.COMMAND)


class _OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr and exit code 2."""

    def error(self, message: str):  # noqa: D102 - argparse's hook
        where = self.prog.removeprefix("vio-gym").strip()
        prefix = f"{where}: " if where else ""
        self.exit(2, f"vio-gym: error: {prefix}{message} (see: {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(
        prog="vio-gym",
        description="Stress-test visual-inertial odometry: environments, perturbations, "
        "sweeps, reports and failure-threshold search.",
    )
    parser.add_argument("--version", action="version", version=f"vio-gym {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for mod in _commands():
        p = sub.add_parser(mod.COMMAND, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser




def _show_data_warning(original):
    """A ``showwarning`` that prints :class:`DataWarning` as one line, the rest as before."""

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, DataWarning):
            print(f"vio-gym: warning: {message}", file=sys.stderr if file is None else file)
        else:
            original(message, category, filename, lineno, file, line)

    return show


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``vio-gym`` console script; returns the exit code."""
    import warnings

    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "_run", None) is None:
        parser.print_help()
        return 0
    previous = warnings.showwarning
    warnings.showwarning = _show_data_warning(previous)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", DataWarning)  # each file's warning, every time
            code = args._run(args)
    except VioGymError as exc:
        print(f"vio-gym: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        # an output folder that cannot be created, a permission, a full disk: the user's
        # environment, not a bug -- one line naming the path, like any other bad input
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"vio-gym: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vio-gym: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = previous
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
