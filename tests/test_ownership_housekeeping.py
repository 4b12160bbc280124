"""Stale temporary folders are removed only when their owner file was written for that
very folder: a copy of a dead run's folder (owner file and all) stays, and so does a
folder without an owner file, however old."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

from vio_gym.sweep.housekeeping import remove_stale_tempdirs


def _dead_run_folder(root):
    code = ("import os; from vio_gym.sweep.housekeeping import owned_tempdir\n"
            f"cm = owned_tempdir('vio_gym_run_', root={str(root)!r}); p = cm.__enter__()\n"
            "open(os.path.join(p, 'trajectory.txt'), 'w').write('1 2 3')\n"
            "print(p, flush=True); os._exit(0)  # no clean-up, as after SIGKILL")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.strip()


def test_a_copy_of_a_dead_runs_folder_stays_and_the_folder_itself_goes(tmp_path):
    folder = _dead_run_folder(tmp_path)
    owner = json.loads(open(os.path.join(folder, ".owner")).read())
    kept = tmp_path / "vio_gym_run_kept_for_debugging"
    shutil.copytree(folder, kept)  # the user keeps the failing run's files
    old = tmp_path / "vio_gym_dask_mine"  # the user's, no owner file, two days old
    old.mkdir()
    (old / "notes.txt").write_text("mine")
    os.utime(old, (time.time() - 2 * 86400,) * 2)
    assert [str(p) for p in remove_stale_tempdirs(root=tmp_path)] == [folder]
    assert not os.path.exists(folder)
    assert (kept / "trajectory.txt").read_text() == "1 2 3" and (old / "notes.txt").is_file()
    assert owner["inode"] != kept.stat().st_ino  # what tells the copy from the folder
