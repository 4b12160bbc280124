"""Repair checks what it trusts: a record lists its files with sizes and hashes, so a
deleted or truncated trajectory re-queues its run; a corrupt record is set aside (its new
place printed) and the sweep finishes; a symbolic link out of the results folder is
refused and nothing outside is touched; a user's own file is never deleted; an emptied
index is rebuilt from the records; a full disk is one line and leaves a folder that
resumes."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from vio_gym.cli import main
from vio_gym.sweep import ResultStore, load_scenario, run_sweep

SCENARIO = """\
name: repair
sequences:
  - id: synthetic/tunnel
    options: {duration: 1.0}
estimators: [gt_replay]
seeds: [0, 1]
protocols:
  oat:
    kind: oat
    parameters:
      f:
        perturbation: {name: FocalLengthError, scale: $level}
        levels: [0.98, 1.02]
"""


def tree(root: Path) -> dict[str, bytes | str]:
    """Every file under ``root`` with its bytes (a link: its target), for byte-identity."""
    out: dict[str, bytes | str] = {}
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            p = Path(folder) / name
            rel = str(p.relative_to(root))
            if p.is_symlink():
                out[rel] = "-> " + os.readlink(p)
            elif p.is_file():
                out[rel] = p.read_bytes()
    return out


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> tuple[Path, Path]:
    """A finished sweep (6 runs): its scenario file and results folder (copy before use)."""
    base = tmp_path_factory.mktemp("finished")
    path = base / "repair.yaml"
    path.write_text(SCENARIO)
    summary = run_sweep(load_scenario(path), base / "out", workers=2, progress=False)
    assert summary.executed == 6 and summary.errors == 0
    return path, base / "out"


@pytest.fixture
def sweep(finished, tmp_path):
    path, out = finished
    shutil.copytree(out, tmp_path / "out", symlinks=True)
    return load_scenario(path), tmp_path / "out"


def _a_run(out: Path) -> tuple[str, dict]:
    rid = sorted(p.name for p in (out / "runs").iterdir())[0]
    return rid, json.loads((out / "runs" / rid / "record.json").read_text())


@pytest.mark.parametrize("damage", ["deleted", "truncated", "edited"])
def test_a_damaged_trajectory_file_is_detected_and_its_run_rerun(sweep, damage):
    scenario, out = sweep
    rid, doc = _a_run(out)
    traj = out / "runs" / rid / doc["files"]["trajectory"]
    if damage == "deleted":
        traj.unlink()
    elif damage == "truncated":
        traj.write_bytes(traj.read_bytes()[: traj.stat().st_size // 2])
    else:  # same size, other content
        data = bytearray(traj.read_bytes())
        data[-3] = ord("7") if data[-3] != ord("7") else ord("3")
        traj.write_bytes(bytes(data))
    summary = run_sweep(scenario, out, workers=1, progress=False)
    (line,) = summary.repairs
    assert line.startswith(f"runs/{rid}: trajectory file") and line.endswith("run re-queued")
    assert {"deleted": "is missing", "truncated": "bytes, its record says",
            "edited": "does not match its SHA-256"}[damage] in line
    assert (summary.executed, summary.skipped) == (1, 5)
    with ResultStore(out) as store:
        rec = store.load(rid)
    assert rec.status == "ok" and rec.trajectory is not None and len(rec.trajectory) == 21


def test_a_corrupt_record_is_set_aside_with_its_path_printed_and_the_sweep_finishes(sweep, capsys):
    scenario, out = sweep
    rid, _ = _a_run(out)
    (out / "runs" / rid / "record.json").write_text('{"run_id": "torn')
    summary = run_sweep(scenario, out, workers=1, progress=True)
    err = capsys.readouterr().err
    (line,) = summary.repairs
    assert f"repair: {out / 'runs' / rid / 'record.json'}: record is unreadable" in err
    moved = Path(line.split("moved to ")[1].split(",")[0])
    assert moved.parent == out / "corrupt" and moved.read_text() == '{"run_id": "torn'
    assert (summary.executed, summary.skipped) == (1, 5)
    with ResultStore(out) as store:
        assert len(store.rows()) == 6 and store.load(rid).status == "ok"


def test_a_symlinked_run_folder_pointing_outside_is_refused_and_nothing_outside_is_touched(sweep, tmp_path, capsys):
    scenario, out = sweep
    rid, _ = _a_run(out)
    outside = tmp_path / "elsewhere"
    shutil.move(out / "runs" / rid, outside)
    (outside / "0badf00d.trajectory.tum").write_text("what an orphan of ours would look like\n")
    (outside / "notes.txt").write_text("mine")
    (out / "runs" / rid).symlink_to(outside, target_is_directory=True)
    before_out, before_outside = tree(out), tree(outside)
    code = main(["sweep", str(scenario.path), "--out", str(out), "--workers", "1", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert f"{out / 'runs' / rid}: is a symbolic link (to {outside})" in err
    assert tree(outside) == before_outside and tree(out) == before_out


def test_repair_never_deletes_a_users_file(sweep):
    scenario, out = sweep
    rid, doc = _a_run(out)
    run_dir = out / "runs" / rid
    (run_dir / "my_notes.txt").write_text("mine")
    (run_dir / "plot.png").write_bytes(b"\x89PNG")
    (run_dir / doc["files"]["trajectory"]).unlink()  # the run is re-queued and written again
    run_sweep(scenario, out, workers=1, progress=False)
    assert (run_dir / "my_notes.txt").read_text() == "mine" and (run_dir / "plot.png").exists()
    doc = json.loads((run_dir / "record.json").read_text())
    assert sorted(p.name for p in run_dir.iterdir()) == sorted(
        ["record.json", "my_notes.txt", "plot.png", *doc["files"].values()])


@pytest.mark.parametrize("how", ["emptied", "garbage", "rows_deleted"])
def test_an_emptied_or_unreadable_index_is_rebuilt_from_the_records(sweep, capsys, how):
    scenario, out = sweep
    index = out / "index.sqlite"
    if how == "emptied":
        index.write_bytes(b"")
    elif how == "garbage":
        index.write_bytes(b"not a database, a user's accident" * 100)
    else:
        db = sqlite3.connect(index)
        with db:
            db.execute("DELETE FROM runs")
        db.close()
    before = tree(out)
    assert main(["results", str(out)]) == 0  # a reader rebuilds it in memory, writes nothing
    table = capsys.readouterr().out
    assert "(no finished runs)" not in table and table.count(" ok ") == 6
    assert tree(out) == before
    summary = run_sweep(scenario, out, workers=1, progress=False)  # a writer rebuilds the file
    assert summary.executed == 0 and summary.skipped == 6
    with ResultStore(out) as store:
        assert len(store.rows()) == 6
    if how == "garbage":
        assert len(list(out.glob("index.sqlite.corrupt-*"))) == 1
        assert "rebuilt from the records" in summary.repairs[0]


def test_failures_an_older_version_recorded_for_harness_faults_become_errors_and_rerun(sweep):
    scenario, out = sweep
    rid, doc = _a_run(out)
    doc.update(status="failed", reason="timeout: no result after 4 s, killed")
    del doc["record_sha256"]  # an older version wrote no SHA-256 of the record itself
    (out / "runs" / rid / "record.json").write_text(json.dumps(doc))
    summary = run_sweep(scenario, out, workers=1, progress=False)
    assert summary.executed == 1 and "now errors and run again" in summary.repairs[0]
    with ResultStore(out) as store:
        assert store.load(rid, trajectories=False).status == "ok"


def _can_mount_tmpfs(tmp_path: Path) -> bool:
    if shutil.which("unshare") is None or sys.platform != "linux":
        return False
    probe = tmp_path / "probe"
    probe.mkdir()
    r = subprocess.run(["unshare", "--user", "--map-root-user", "--mount", "sh", "-c",
                        f"mount -t tmpfs -o size=64k tmpfs {probe}"], capture_output=True)
    return r.returncode == 0


@pytest.mark.slow
def test_a_full_disk_is_one_line_and_the_folder_resumes(tmp_path):
    """A real full file system: a 96 KiB tmpfs in a private mount namespace."""
    if not _can_mount_tmpfs(tmp_path):
        pytest.skip("cannot mount a tmpfs here (no unshare or no user namespaces)")
    path = tmp_path / "full.yaml"
    path.write_text(SCENARIO.replace("levels: [0.98, 1.02]", "levels: [0.95, 0.96, 0.97, 0.98, 0.99, 1.01, 1.02, 1.03]"))
    disk, logs = tmp_path / "disk", tmp_path / "logs"
    disk.mkdir()
    logs.mkdir()
    sweep = f"{sys.executable} -m vio_gym.cli sweep {path} --out {disk}/out --workers 1 --quiet"
    script = f"""
        mount -t tmpfs -o size=96k tmpfs {disk} || exit 99
        {sweep} > {logs}/out1 2> {logs}/err1; echo $? > {logs}/rc1
        cp -a {disk}/out {logs}/after_full
        mount -o remount,size=64m {disk}
        {sweep} > {logs}/out2 2> {logs}/err2; echo $? > {logs}/rc2
        cp -a {disk}/out {logs}/after_resume
    """
    r = subprocess.run(["unshare", "--user", "--map-root-user", "--mount", "sh", "-c", script],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    err1 = (logs / "err1").read_text().strip()
    assert (logs / "rc1").read_text().strip() == "2", err1
    assert len(err1.splitlines()) == 1 and "Traceback" not in err1
    assert "disk full" in err1 or "No space left on device" in err1
    full = logs / "after_full"
    for rec in (full / "runs").glob("*/record.json"):  # whatever is there is whole
        doc = json.loads(rec.read_text())
        assert all((rec.parent / name).is_file() for name in doc["files"].values())
    n_before = len(list((full / "runs").glob("*/record.json")))
    assert 0 < n_before < 18
    assert (logs / "rc2").read_text().strip() == "0", (logs / "err2").read_text()
    done = logs / "after_resume"
    with ResultStore(done) as store:
        rows = store.rows()
    assert len(rows) == 18 and {r["status"] for r in rows} == {"ok"}
    assert not [p for p in done.rglob("*") if p.name.endswith(".tmp")]
