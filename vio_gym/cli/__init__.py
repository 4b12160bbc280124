"""The ``vio-gym`` command line.

Each subcommand is a module in this package named after it, defining ``COMMAND`` (its
name), ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``. Modules
keep heavy imports inside ``run``; the parser of ``vio-gym VERB ...`` imports only that
verb's module and ``vio-gym --version`` none (``import vio_gym`` itself imports neither
gymnasium nor numpy), so a CI job can call the command hundreds of times.

User errors (:class:`vio_gym.errors.VioGymError`, and ``OSError`` such as an output
folder that cannot be created) print as one line on stderr and exit with code 2;
nothing else is printed. A malformed command line (an unknown flag, ``--seed abc``) is
the same one line (``vio-gym: error: run: argument --seed: ...``), not argparse's usage
block.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from vio_gym import __version__
from vio_gym.errors import DataWarning, VioGymError


def _module_names() -> list[str]:
    """The verb modules of this package, by file name (nothing imported; ``pkgutil`` would
    cost more than the rest of ``vio-gym --version``)."""
    names = {f[:-3] for d in __path__ for f in os.listdir(d) if f.endswith(".py")}
    return sorted(n for n in names if n.isidentifier() and not n.startswith("_"))


def _commands(only: Sequence[str] | None = None) -> list:
    mods = []
    for name in _module_names() if only is None else only:
        mod = importlib.import_module(f"{__name__}.{name}")
        if hasattr(mod, "COMMAND") and hasattr(mod, "run"):
            mods.append(mod)
    return sorted(mods, key=lambda m: m.COMMAND)


def _verbs_needed(argv: Sequence[str]) -> list[str] | None:
    """The verb modules a command line needs: ``[VERB]`` for ``vio-gym VERB ...``, none for
    ``vio-gym --version``, or None (all: the top-level help lists them, and a misspelt verb
    is answered with the list of the real ones)."""
    for arg in argv:
        if arg in ("-h", "--help"):
            return None
        if arg == "--version":
            return []
        if not arg.startswith("-"):
            # a module named after its verb, whose COMMAND says so, is all it takes
            return [arg] if arg in _module_names() else None
    return None


def _terminal_width() -> int:
    """``shutil.get_terminal_size().columns`` without importing shutil (which imports bz2
    and lzma: argparse's own formatter costs a verb more than its parser otherwise)."""
    try:
        if int(os.environ["COLUMNS"]) > 0:
            return int(os.environ["COLUMNS"])
    except (KeyError, ValueError):
        pass
    try:
        return os.get_terminal_size(sys.__stdout__.fileno()).columns or 80
    except (AttributeError, ValueError, OSError):
        return 80


def _formatter(prog: str) -> argparse.HelpFormatter:
    return argparse.HelpFormatter(prog, width=_terminal_width() - 2)  # argparse's own margin


class _OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr and exit code 2."""

    def error(self, message: str):  # noqa: D102 - argparse's hook
        where = self.prog.removeprefix("vio-gym").strip()
        prefix = f"{where}: " if where else ""
        self.exit(2, f"vio-gym: error: {prefix}{message} (see: {self.prog} --help)\n")


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser of every verb; with ``argv``, of only the verb(s) that command line needs."""
    parser = _OneLineParser(
        prog="vio-gym",
        formatter_class=_formatter,
        description="Stress-test visual-inertial odometry: environments, perturbations, "
        "sweeps, reports and failure-threshold search.",
    )
    parser.add_argument("--version", action="version", version=f"vio-gym {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    only = None if argv is None else _verbs_needed(argv)
    mods = _commands(only)
    if only and [m.COMMAND for m in mods] != [*only]:  # (`list` here is the verb module)
        mods = _commands()  # a module whose COMMAND is not its name: build them all
    for mod in mods:
        p = sub.add_parser(mod.COMMAND, help=mod.HELP, description=mod.HELP,
                           formatter_class=_formatter)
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

    argv = sys.argv[1:] if argv is None else [*argv]
    parser = build_parser(argv)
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
