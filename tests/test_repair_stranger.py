"""A results folder from a stranger, from the command line: an edited metric is refused
(its record's SHA-256) and never shown as the index's old value; a record naming a file
outside its run folder is refused with one line naming the file and the field; a record
with a seed beyond 64 bits (or any malformed record) never crashes ``sweep``,
``results``, ``report``, ``card``, ``compare``; short and degenerate trajectories are
drawn; ``vio-gym repair OUT [--verify]`` checks, sets aside, re-queues, rewrites the
index and deletes nothing a record names."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sqlite3
from pathlib import Path

import pytest

from vio_gym.cli import main
from vio_gym.errors import StoreError
from vio_gym.sweep import ResultStore, load_scenario, run_sweep
from vio_gym.sweep.store import record_digest

SCENARIO = """\
name: stranger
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
    out: dict[str, bytes | str] = {}
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            p = Path(folder) / name
            rel = str(p.relative_to(root))
            out[rel] = "-> " + os.readlink(p) if p.is_symlink() else (p.read_bytes() if p.is_file() else "dir")
    return out


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("stranger")
    path = base / "stranger.yaml"
    path.write_text(SCENARIO)
    summary = run_sweep(load_scenario(path), base / "out", workers=2, progress=False)
    assert summary.executed == 6 and summary.errors == 0
    return path, base / "out"


@pytest.fixture
def sweep(finished, tmp_path) -> tuple[Path, Path]:
    path, out = finished
    shutil.copytree(out, tmp_path / "out", symlinks=True)
    return path, tmp_path / "out"


def oat_run(out: Path) -> tuple[Path, dict]:
    """The run folder and record of the first perturbed run."""
    for run_dir in sorted((out / "runs").iterdir()):
        doc = json.loads((run_dir / "record.json").read_text())
        if doc["spec"]["tags"].get("protocol") == "oat":
            return run_dir, doc
    raise AssertionError("no oat run")


def rewrite(run_dir: Path, doc: dict, *, seal: bool = True) -> None:
    """Write ``doc`` as the run's record; ``seal``: with its SHA-256 recomputed (as a
    stranger's tool, or a store that wrote a bad record, would), else as edited by hand."""
    if seal:
        doc["record_sha256"] = record_digest(doc)
    (run_dir / "record.json").write_text(json.dumps(doc))


def cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def test_an_edited_metric_is_refused_by_readers_listed_by_verify_and_set_aside_by_repair(sweep, capsys):
    scenario, out = sweep
    run_dir, doc = oat_run(out)
    rid = run_dir.name
    doc["metrics"]["penalised_rmse"] = 123.0  # a prettier (or uglier) number, edited by hand
    (run_dir / "record.json").write_text(json.dumps(doc))
    code, table, err = cli(capsys, "results", str(out), "--columns", "run_id,penalised_rmse")
    assert code == 0
    warning = one_line(err)
    assert warning.startswith(f"vio-gym: warning: {run_dir / 'record.json'}: record_sha256: ")
    assert "edited after the run wrote it" in warning
    assert rid not in table and "123" not in table and table.count("\n") >= 5  # left out, not the index's old value
    before = tree(out)
    code, report, err = cli(capsys, "repair", str(out), "--verify")
    assert code == 1 and err == "" and tree(out) == before  # verify changes nothing
    assert f"problem: {run_dir / 'record.json'}: record_sha256: record does not match its own SHA-256" in report
    assert "verify: 6 records, 5 check out" in report
    code, report, err = cli(capsys, "repair", str(out))
    assert code == 1
    moved = Path(report.split("moved to ")[1].split(",")[0])
    assert moved.parent == out / "corrupt" and json.loads(moved.read_text())["metrics"]["penalised_rmse"] == 123.0
    assert sorted(p.name for p in (out / "corrupt").iterdir()) == sorted(
        [moved.name] + [moved.name.replace("record.json", n) for n in doc["files"].values()])  # nothing deleted
    assert cli(capsys, "repair", str(out), "--verify")[0] == 0
    summary = run_sweep(load_scenario(scenario), out, workers=1, progress=False)
    assert (summary.executed, summary.skipped) == (1, 5)
    with ResultStore(out) as store:
        assert store.load(rid).metrics["penalised_rmse"] < 1e-6


def test_an_older_records_edit_is_read_as_the_record_says_and_repair_rewrites_the_index(sweep, capsys):
    _, out = sweep
    run_dir, doc = oat_run(out)
    del doc["record_sha256"]  # as an older version wrote it: no SHA-256 of its own
    doc["metrics"]["penalised_rmse"] = 123.0
    (run_dir / "record.json").write_text(json.dumps(doc))
    code, table, err = cli(capsys, "results", str(out), "--columns", "run_id,penalised_rmse")
    assert code == 0 and err == ""
    assert any(run_dir.name in ln and "123" in ln for ln in table.splitlines())  # the record, not the index
    code, report, _ = cli(capsys, "repair", str(out), "--verify")
    assert code == 1
    assert f"row of runs/{run_dir.name} disagrees with its record (metrics.penalised_rmse)" in report
    code, report, _ = cli(capsys, "repair", str(out))
    assert code == 1 and "index.sqlite: 1 rows disagreed with their records" in report
    code, report, _ = cli(capsys, "repair", str(out), "--verify")
    assert code == 0 and "1 records of an older version carry no SHA-256 of their own" in report
    assert cli(capsys, "repair", str(out))[0] == 0  # clean: nothing to do


@pytest.mark.parametrize("how", ["dotdot", "absolute", "symlink"])
def test_a_record_naming_a_file_outside_its_run_folder_is_refused_naming_file_and_field(sweep, tmp_path, capsys, how):
    _, out = sweep
    run_dir, doc = oat_run(out)
    outside = tmp_path / "secret.tum"
    shutil.copy(run_dir / doc["files"]["trajectory"], outside)  # a readable trajectory: only the name is wrong
    name = {"dotdot": os.path.relpath(outside, run_dir), "absolute": str(outside), "symlink": "0badf00d.trajectory.tum"}[how]
    if how == "symlink":
        (run_dir / name).symlink_to(outside)
    doc["checksums"][name] = doc["checksums"][doc["files"]["trajectory"]]
    doc["files"]["trajectory"] = name
    rewrite(run_dir, doc)
    code, table, err = cli(capsys, "results", str(out))
    assert code == 0 and run_dir.name not in table
    warning = one_line(err)
    assert warning.startswith(f"vio-gym: warning: {run_dir / 'record.json'}: files.trajectory: names {name!r}")
    with ResultStore(out) as store, pytest.raises(StoreError) as exc:
        store.load(run_dir.name)
    assert exc.value.field == "files.trajectory" and exc.value.file == str(run_dir / "record.json")
    code, _, err = cli(capsys, "report", str(out), "--to", str(tmp_path / "rep"))
    assert code == 0 and "files.trajectory" in one_line(err)
    before = outside.read_bytes()
    code, report, _ = cli(capsys, "repair", str(out))
    assert code == 1 and f"{run_dir / 'record.json'}: files.trajectory: names {name!r}" in report
    assert outside.read_bytes() == before and not (run_dir / "record.json").exists()
    if how == "symlink":
        assert (run_dir / name).is_symlink()  # a link is never followed, moved or deleted


def test_a_record_with_a_seed_beyond_64_bits_never_crashes_results_or_a_resumed_sweep(sweep, capsys):
    """What ``seeds: [2**63]`` left: a record the index cannot hold (SQLite integers are
    64-bit): readers leave it out with one line, a sweep sets it aside and goes on."""
    scenario, out = sweep
    run_dir, doc = oat_run(out)
    doc["spec"]["seed"] = 2**63
    rewrite(run_dir, doc)
    db = sqlite3.connect(out / "index.sqlite")  # the sweep crashed between the record and its row
    with db:
        db.execute("DELETE FROM runs WHERE run_id = ?", (run_dir.name,))
    db.close()
    code, table, err = cli(capsys, "results", str(out))
    assert code == 0 and table.count(" ok ") == 5
    assert "spec.seed: is 9223372036854775808, not an integer of 64 bits" in one_line(err)
    code, _, err = cli(capsys, "sweep", str(scenario), "--out", str(out), "--workers", "1")
    assert code == 0 and "Traceback" not in err
    assert f"repair: {run_dir / 'record.json'}: spec.seed: is 9223372036854775808" in err
    code, table, err = cli(capsys, "results", str(out))
    assert code == 0 and err == "" and table.count(" ok ") == 6


def _set_trajectories(out: Path, poses: list[tuple[float, float, float, float]], gt_shift: float = 0.0) -> None:
    """Give every perturbed run the trajectory ``poses`` (t, x, y, z) and its ground
    truth (times shifted by ``gt_shift``), sealed as the store would."""
    for run_dir in sorted((out / "runs").iterdir()):
        doc = json.loads((run_dir / "record.json").read_text())
        if doc["spec"]["tags"].get("protocol") != "oat":
            continue
        for key, name in doc["files"].items():
            shift = gt_shift if key == "ground_truth" else 0.0
            text = "".join(f"{t + shift:.9f} {x} {y} {z} 0 0 0 1\n" for t, x, y, z in poses)
            (run_dir / name).write_text(text)
            data = (run_dir / name).read_bytes()
            doc["checksums"][name] = {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest(),
                                      "mtime_ns": (run_dir / name).stat().st_mtime_ns}
        rewrite(run_dir, doc)


@pytest.mark.parametrize("case", ["two_poses_apart_from_ground_truth", "three_on_a_line", "one_point_thrice"])
def test_report_draws_short_and_degenerate_trajectories(sweep, tmp_path, capsys, case):
    _, out = sweep
    if case == "two_poses_apart_from_ground_truth":
        _set_trajectories(out, [(0.0, 0, 0, 0), (0.05, 1, 0, 0)], gt_shift=0.5)
    elif case == "three_on_a_line":
        _set_trajectories(out, [(0.0, 0, 0, 0), (0.05, 1, 0, 0), (0.1, 2, 0, 0)])
    else:
        _set_trajectories(out, [(0.0, 1, 2, 3), (0.05, 1, 2, 3), (0.1, 1, 2, 3)])
    code, text, err = cli(capsys, "report", str(out), "--to", str(tmp_path / "rep"))
    assert code == 0 and "Traceback" not in err, err
    assert (tmp_path / "rep" / "index.html").is_file() and list((tmp_path / "rep").glob("gallery_*.png"))


def test_a_trajectory_changed_under_its_time_stamp_is_one_warning_in_the_report_and_found_by_verify(
        sweep, tmp_path, capsys):
    """Same size, time stamp put back: only its SHA-256 tells; the report reads the file
    for the gallery, so it checks it there and draws the panel without it."""
    _, out = sweep
    for run_dir in sorted((out / "runs").iterdir()):  # every perturbed run: the gallery shows one of them
        doc = json.loads((run_dir / "record.json").read_text())
        if doc["spec"]["tags"].get("protocol") != "oat":
            continue
        traj = run_dir / doc["files"]["trajectory"]
        st = traj.stat()
        data = bytearray(traj.read_bytes())
        data[-3] = ord("7") if data[-3] != ord("7") else ord("3")
        traj.write_bytes(bytes(data))
        os.utime(traj, ns=(st.st_atime_ns, st.st_mtime_ns))
    code, _, err = cli(capsys, "report", str(out), "--to", str(tmp_path / "rep"))
    assert code == 0 and "Traceback" not in err
    lines = err.strip().splitlines()
    assert lines and all(ln.startswith("vio-gym: warning: ") and "files.trajectory: does not match the size and "
                         "SHA-256 its record gives it; its gallery panel is drawn without it" in ln for ln in lines)
    code, report, _ = cli(capsys, "repair", str(out), "--verify")
    assert code == 1 and report.count("does not match its SHA-256 in the record") == 4


def test_repair_moves_a_damaged_run_aside_and_deletes_nothing_a_record_names(sweep, capsys):
    scenario, out = sweep
    run_dir, doc = oat_run(out)
    traj = run_dir / doc["files"]["trajectory"]
    traj.write_bytes(traj.read_bytes()[:100])
    (run_dir / "my_notes.txt").write_text("mine")
    contents = sorted(p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != "index.sqlite")
    code, report, _ = cli(capsys, "repair", str(out))
    assert code == 1
    assert f"runs/{run_dir.name}: trajectory file {traj.name} has 100 bytes" in report and "run re-queued" in report
    after = sorted(p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != "index.sqlite")
    assert after == contents  # every byte is still somewhere: moved to corrupt/, not deleted
    assert (run_dir / "my_notes.txt").read_text() == "mine" and sorted(os.listdir(run_dir)) == ["my_notes.txt"]
    summary = run_sweep(load_scenario(scenario), out, workers=1, progress=False)
    assert (summary.executed, summary.skipped, summary.repairs) == (1, 5, ())


def test_repair_never_moves_a_users_file_a_damaged_record_names(sweep, capsys):
    _, out = sweep
    run_dir, doc = oat_run(out)
    (run_dir / "my_notes.txt").write_text("mine, not a trajectory")
    old = doc["files"]["trajectory"]
    doc["checksums"]["my_notes.txt"] = doc["checksums"].pop(old)  # sizes and hashes of another file
    doc["files"]["trajectory"] = "my_notes.txt"
    rewrite(run_dir, doc)
    code, report, _ = cli(capsys, "repair", str(out))
    assert code == 1 and f"runs/{run_dir.name}: trajectory file my_notes.txt has 22 bytes" in report
    assert (run_dir / "my_notes.txt").read_text() == "mine, not a trajectory"
    assert not (run_dir / "record.json").exists() and not list((out / "corrupt").glob("*my_notes.txt"))


def test_repair_exit_codes(sweep, tmp_path, capsys):
    _, out = sweep
    assert cli(capsys, "repair", str(out), "--verify")[:2] == (0, f"verify: 6 records, 6 check out, 0 problems -> {out}\n")
    assert cli(capsys, "repair", str(out))[0] == 0
    (tmp_path / "plain").mkdir()
    code, _, err = cli(capsys, "repair", str(tmp_path / "plain"))
    assert code == 2 and "is not a vio-gym results folder" in one_line(err)
    with ResultStore(out, create=True).lock():
        code, _, err = cli(capsys, "repair", str(out))
    assert code == 2 and "another sweep is writing this results folder" in one_line(err)
    shutil.move(out / "runs", tmp_path / "runs_elsewhere")
    (out / "runs").symlink_to(tmp_path / "runs_elsewhere", target_is_directory=True)
    for verb in (["--verify"], []):
        code, _, err = cli(capsys, "repair", str(out), *verb)
        assert code == 2 and "runs: is a symbolic link" in one_line(err)
    with pytest.raises(SystemExit):
        main(["repair", "--help"])
    text = capsys.readouterr().out
    assert "exit codes:" in text and "0  the folder is clean" in text and "2  bad input" in text


def test_an_index_of_another_shape_is_set_aside_and_rebuilt_by_repair(sweep, capsys):
    """Before: every write failed (``table runs has 2 columns but 16 values were
    supplied``), so no sweep could resume in that folder."""
    _, out = sweep
    (out / "index.sqlite").unlink()
    db = sqlite3.connect(out / "index.sqlite")
    with db:
        db.execute("CREATE TABLE runs (run_id TEXT PRIMARY KEY, note TEXT)")
        db.execute("INSERT INTO runs VALUES ('0000000000000000', 'not ours')")
    db.close()
    code, text, _ = cli(capsys, "repair", str(out), "--verify")
    assert code == 1 and "index.sqlite: no row for runs/" in text
    code, text, _ = cli(capsys, "repair", str(out))
    assert code == 1 and "index.sqlite could not be read; rebuilt from the records (old file: index.sqlite.corrupt-" in text
    assert len(list(out.glob("index.sqlite.corrupt-*"))) == 1  # kept, not deleted
    assert cli(capsys, "repair", str(out), "--verify")[0] == 0


def test_an_older_records_trajectories_are_parsed_only_where_they_are_drawn_or_verified(sweep, tmp_path, capsys):
    """A record of an older version lists its files without sizes or hashes: a reader of
    the table only needs them to exist (parsing every trajectory of a large folder for a
    table would cost seconds); the report parses what it draws, verify parses all."""
    _, out = sweep
    for run_dir in sorted((out / "runs").iterdir()):
        doc = json.loads((run_dir / "record.json").read_text())
        if doc["spec"]["tags"].get("protocol") != "oat":
            continue
        del doc["record_sha256"], doc["checksums"]
        (run_dir / doc["files"]["trajectory"]).write_text("not a trajectory\n")
        (run_dir / "record.json").write_text(json.dumps(doc))
    code, table, err = cli(capsys, "results", str(out))
    assert code == 0 and err == "" and table.count(" ok ") == 6
    code, _, err = cli(capsys, "report", str(out), "--to", str(tmp_path / "rep"))
    assert code == 0 and "trajectory unreadable" in err and "its gallery panel is drawn without it" in err
    code, text, _ = cli(capsys, "repair", str(out), "--verify")
    assert code == 1 and text.count("is unreadable") == 4
