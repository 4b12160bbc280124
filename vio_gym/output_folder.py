"""Output folders vio_gym writes whole, and the only ones ``--force`` may replace.

A command that writes a whole folder (``vio-gym synth``) puts a marker file in it
(:data:`MARKER`, naming the command). ``--force`` replaces an existing folder only if it
holds that marker -- vio_gym wrote it, so nothing of the user's is in it -- and never
the current folder, one of its parents, the home folder or the file-system root, marker
or not. Everything else is refused with one line, and nothing is deleted.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from vio_gym.errors import VioGymError

MARKER = ".vio_gym_output"


def write_marker(folder: str | os.PathLike[str], command: str) -> Path:
    """Mark ``folder`` as written by vio_gym's ``command`` (e.g. ``"synth"``)."""
    from vio_gym import __version__

    path = Path(folder) / MARKER
    path.write_text(json.dumps({"written_by": f"vio-gym {command}", "version": __version__}) + "\n",
                    encoding="utf-8")
    return path


def check_replaceable(
    folder: str | os.PathLike[str],
    *,
    force: bool,
    error: type[VioGymError] = VioGymError,
    flag: str = "--force",
) -> bool:
    """Whether ``folder`` exists and may be replaced; raises ``error`` if it may not.

    Returns False if ``folder`` does not exist (nothing to replace), True if it exists,
    ``force`` is given and the folder is one vio_gym wrote (it holds :data:`MARKER`) and
    is not the current folder, a parent of it, the home folder or the root.
    """
    path = Path(folder)
    if not path.exists() and not path.is_symlink():
        return False
    if not force:
        raise error(f"output folder exists (use {flag} to replace a folder vio-gym wrote)", file=path)
    if path.is_symlink() or not path.is_dir():
        raise error(f"is not a folder vio-gym wrote ({'a symbolic link' if path.is_symlink() else 'a file'}); "
                    f"{flag} replaces only those", file=path)
    real = path.resolve()
    cwd = Path.cwd().resolve()
    protected = {cwd, *cwd.parents, Path.home().resolve(), Path(real.anchor)}
    if real in protected:
        what = "the current folder" if real == cwd else ("the home folder" if real == Path.home().resolve()
                                                         else "a parent of the current folder")
        raise error(f"is {what}; {flag} never replaces it", file=path)
    if not (real / MARKER).is_file():
        raise error(f"was not written by vio-gym (no {MARKER} in it); {flag} replaces only folders vio-gym "
                    "wrote: remove it yourself or choose another --out", file=path)
    return True
