"""A store holding a malformed record -- any field of the wrong type, sealed with a
recomputed SHA-256 as a stranger's tool (or a store that wrote a bad record) would --
never crashes a reader or a sweep: ``results`` leaves it out with one warning naming
the file and the field, ``repair --verify`` lists it, ``repair`` sets it aside and
re-queues its run, and ``report``, ``card``, ``compare`` and a resumed ``sweep`` finish.
The store itself refuses to write what it could not read back."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from vio_gym.cli import main
from vio_gym.errors import StoreError
from vio_gym.sweep import load_scenario, run_sweep
from vio_gym.sweep.spec import RunRecord, RunSpec
from vio_gym.sweep.store import ResultStore, record_digest, validate_record
from vio_gym.trajectory import Trajectory

SCENARIO = """\
name: malformed
sequences:
  - id: synthetic/tunnel
    options: {duration: 1.0}
estimators: [gt_replay]
seeds: [0]
protocols:
  oat:
    kind: oat
    parameters:
      f:
        perturbation: {name: FocalLengthError, scale: $level}
        levels: [0.98, 1.02]
"""

#: name: (mutation of the record, the field the one line names)
MUTATIONS = {
    "status_not_a_status": (lambda d: d.update(status=5), "status"),
    "metric_a_string": (lambda d: d["metrics"].update(penalised_rmse="abc"), "metrics.penalised_rmse"),
    "metric_a_list": (lambda d: d["metrics"].update(coverage=[1]), "metrics.coverage"),
    "metric_nan": (lambda d: d["metrics"].update(ate_rmse=float("nan")), "metrics.ate_rmse"),
    "flag_a_number": (lambda d: d["metrics"].update(silent_divergence=3), "metrics.silent_divergence"),
    "reason_an_object": (lambda d: d.update(reason={"a": 1}), "reason"),
    "seed_beyond_64_bits": (lambda d: d["spec"].update(seed=2**63), "spec.seed"),
    "seed_a_string": (lambda d: d["spec"].update(seed="1"), "spec.seed"),
    "level_an_object": (lambda d: d["spec"]["tags"].update(level={"a": 1}), "spec.tags.level"),
    "level_nested": (lambda d: d["spec"]["tags"].update(level=[[1, 2], 3]), "spec.tags.level"),
    "label_a_list": (lambda d: d["spec"]["tags"].update(label=[1]), "spec.tags.label"),
    "parameter_a_number": (lambda d: d["spec"]["tags"].update(parameter=3), "spec.tags.parameter"),
    "axes_a_string": (lambda d: d["spec"]["tags"].update(axes="x"), "spec.tags.axes"),
    "tags_a_list": (lambda d: d["spec"].update(tags=[1]), "spec.tags"),
    "spec_unknown_key": (lambda d: d["spec"].update(bogus=1), "spec"),
    "files_a_list": (lambda d: d.update(files=["x"]), "files"),
    "files_unknown_key": (lambda d: d["files"].update(notes="x.txt"), "files.notes"),
    "files_name_the_record": (lambda d: d["files"].update(trajectory="record.json"), "files.trajectory"),
    "checksums_a_list": (lambda d: d.update(checksums=[1]), "checksums"),
    "run_id_of_another_run": (lambda d: d.update(run_id="0" * 16), "run_id"),
    "finished_a_string": (lambda d: d.update(finished="x"), "finished"),
    "failure_time_a_string": (lambda d: d.update(failure_time="x"), "failure_time"),
    "perturbation_spec_an_object": (lambda d: d.update(perturbation_spec={"a": 1}), "perturbation_spec"),
    "metrics_null": (lambda d: d.update(metrics=None), "metrics"),
    "versions_a_list": (lambda d: d.update(versions=[1]), "versions"),
    "nan_deep_in_diagnostics": (lambda d: d["diagnostics"].update(per_frame=[1.0, float("nan")]),
                                "diagnostics.per_frame[1]"),
}


def seal(doc: dict) -> dict:
    doc["record_sha256"] = record_digest(doc)
    return doc


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("malformed")
    path = base / "malformed.yaml"
    path.write_text(SCENARIO)
    summary = run_sweep(load_scenario(path), base / "out", workers=1, progress=False)
    assert summary.executed == 3 and summary.errors == 0
    return path, base / "out"


def spoil(finished, tmp_path: Path, name: str) -> tuple[Path, Path, Path]:
    """A copy of the finished folder with one perturbed run's record spoiled by ``name``."""
    scenario, base = finished
    out = tmp_path / "out"
    shutil.copytree(base, out)
    for run_dir in sorted((out / "runs").iterdir()):
        doc = json.loads((run_dir / "record.json").read_text())
        if doc["spec"]["tags"].get("protocol") == "oat":
            break
    MUTATIONS[name][0](doc)
    (run_dir / "record.json").write_text(json.dumps(seal(doc)))
    return scenario, out, run_dir / "record.json"


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))  # a crash raises here: main catches only vio_gym's errors
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    return code, cap.out, cap.err


@pytest.mark.parametrize("name", sorted(MUTATIONS))
def test_a_malformed_record_is_one_warning_for_readers_and_a_problem_for_verify(finished, tmp_path, capsys, name):
    _, out, rec = spoil(finished, tmp_path, name)
    field = MUTATIONS[name][1]
    code, table, err = run_cli(capsys, "results", str(out), "--all", "--columns", "all")
    assert code == 0 and table.count(" ok ") == 2
    (line,) = err.strip().splitlines()
    assert line.startswith(f"vio-gym: warning: {rec}: {field}")
    code, text, _ = run_cli(capsys, "repair", str(out), "--verify")
    assert code == 1 and f"problem: {rec}: {field}" in text
    with ResultStore(out) as store, pytest.raises(StoreError) as exc:
        store.load(rec.parent.name)
    assert exc.value.file == str(rec) and exc.value.field == field


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(MUTATIONS))
def test_a_malformed_record_never_crashes_report_card_compare_repair_or_a_resumed_sweep(
        finished, tmp_path, capsys, name):
    scenario, out, rec = spoil(finished, tmp_path, name)
    _, base = finished
    for argv in (["report", str(out), "--to", str(tmp_path / "report")], ["card", str(out), "--out", str(tmp_path / "cards")],
                 ["compare", str(base), str(out)]):
        code, _, err = run_cli(capsys, *argv)
        assert code in (0, 1), (argv[0], err)
        assert any(ln.startswith(f"vio-gym: warning: {rec}: ") for ln in err.splitlines()), (argv[0], err)
    code, text, _ = run_cli(capsys, "repair", str(out))
    assert code == 1 and f"{rec}: {MUTATIONS[name][1]}" in text and not rec.exists()
    code, _, err = run_cli(capsys, "sweep", str(scenario), "--out", str(out), "--workers", "1", "--quiet")
    assert code == 0, err
    code, table, err = run_cli(capsys, "results", str(out))
    assert code == 0 and err == "" and table.count(" ok ") == 3


def _spec(seed: int = 0) -> RunSpec:
    return RunSpec(sequence="synthetic/tunnel", estimator="gt_replay", seed=seed,
                   tags={"protocol": "oat", "parameter": "f", "level": 1.0, "label": "gt_replay"})


def _line(n: int = 5) -> Trajectory:
    t = np.arange(n) * 0.05
    return Trajectory.from_pq(t, np.column_stack([t, t * 0, t * 0]), np.tile([0, 0, 0, 1.0], (n, 1)))


def test_a_written_record_is_sealed_and_an_edit_of_any_field_breaks_the_seal(tmp_path):
    store = ResultStore(tmp_path / "out", create=True)
    path = store.write(RunRecord(spec=_spec(), status="ok", metrics={"ate_rmse": 0.1}, trajectory=_line(),
                                 ground_truth=_line()))
    doc = json.loads(path.read_text())
    assert doc["record_sha256"] == record_digest(doc) and validate_record(doc, path) == doc
    for edit in (lambda d: d["metrics"].update(ate_rmse=0.01), lambda d: d.update(status="failed"),
                 lambda d: d["checksums"][d["files"]["trajectory"]].update(sha256="0" * 64)):
        spoilt = json.loads(path.read_text())
        edit(spoilt)
        with pytest.raises(StoreError, match="does not match its own SHA-256") as exc:
            validate_record(spoilt, path)
        assert exc.value.field == "record_sha256"


def test_the_store_refuses_to_write_a_record_it_could_not_read_back_and_writes_nothing(tmp_path):
    store = ResultStore(tmp_path / "out", create=True)
    rec = RunRecord(spec=_spec(seed=2**63), status="ok", trajectory=_line(), ground_truth=_line())
    with pytest.raises(StoreError) as exc:
        store.write(rec)
    assert exc.value.field == "spec.seed" and "not an integer of 64 bits" in exc.value.message
    assert not (tmp_path / "out" / "runs").exists() and store.statuses() == {}
    nan_deep = RunRecord(spec=_spec(), status="ok", diagnostics={"per_frame": [1.0, float("nan")]})
    with pytest.raises(StoreError, match="cannot be stored"):
        store.write(nan_deep)
    assert not (tmp_path / "out" / "runs").exists()


def _protocol(plan: dict, **change) -> dict:
    return {**plan, "scenario": {**plan["scenario"], "protocols": [{**plan["scenario"]["protocols"][0], **change}]}}


#: name: (mutation of plan.json, the field the one line names)
PLAN_MUTATIONS = {
    "a_list": (lambda p: [], ""),
    "runs_missing": (lambda p: {k: v for k, v in p.items() if k != "runs"}, "runs"),
    "runs_a_number": (lambda p: {**p, "runs": 5}, "runs"),
    "run_a_string": (lambda p: {**p, "runs": ["x", *p["runs"]]}, "runs[0]"),
    "scenario_a_list": (lambda p: {**p, "scenario": [1]}, "scenario"),
    "name_a_list": (lambda p: {**p, "scenario": {**p["scenario"], "name": [1]}}, "scenario.name"),
    "failure_factor_a_string": (lambda p: {**p, "scenario": {**p["scenario"], "failure_factor": "x"}},
                                "scenario.failure_factor"),
    "protocols_an_object": (lambda p: {**p, "scenario": {**p["scenario"], "protocols": {"a": 1}}}, "scenario.protocols"),
    "protocol_without_kind": (lambda p: {**p, "scenario": {**p["scenario"], "protocols": [{"name": "oat"}]}},
                              "scenario.protocols[0]"),
    "parameters_a_string": (lambda p: _protocol(p, parameters="x"), "scenario.protocols[0].parameters"),
    "levels_a_string": (lambda p: _protocol(p, parameters=[{"name": "f", "levels": "x"}]),
                        "scenario.protocols[0].parameters[0].levels"),
    "axes_a_string": (lambda p: _protocol(p, axes="x"), "scenario.protocols[0].axes"),
}


@pytest.mark.parametrize("name", sorted(PLAN_MUTATIONS))
def test_a_malformed_plan_is_one_line_for_every_reader_and_a_problem_for_verify(finished, tmp_path, capsys, name):
    """Before: AttributeError, KeyError or TypeError tracebacks in results, report, card
    and compare (the plan is read for the table's order and the report's protocols)."""
    _, base = finished
    out = tmp_path / "out"
    shutil.copytree(base, out)
    mutate, field = PLAN_MUTATIONS[name]
    plan = json.loads((out / "plan.json").read_text())
    (out / "plan.json").write_text(json.dumps(mutate(plan)))
    where = f"{out / 'plan.json'}: {field}: " if field else f"{out / 'plan.json'}: "
    for argv in (["results", str(out)], ["report", str(out), "--to", str(tmp_path / "report")],
                 ["card", str(out), "--out", str(tmp_path / "cards")], ["compare", str(base), str(out)]):
        code, _, err = run_cli(capsys, *argv)
        (line,) = err.strip().splitlines()
        assert code == 2 and line.startswith(f"vio-gym: error: {where}"), (argv[0], err)
    code, text, _ = run_cli(capsys, "repair", str(out), "--verify")
    assert code == 1 and f"problem: {where}" in text
