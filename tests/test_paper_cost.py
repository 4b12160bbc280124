"""What a run of the paper's protocol costs: each run records its CPU time
(``run_cpu_time``: this process plus the estimator's child processes), and
``vio-gym paper`` sums runs done / runs of the full protocol, wall and CPU time per
system and protocol, and extrapolates to the full protocol, labelled so."""

from __future__ import annotations

import pytest
from vio_gym_adapters.baselines import GroundTruthReplay

from vio_gym.sweep.execute import execute_run
from vio_gym.sweep.spec import RunSpec

CHILD_CPU = 250.0  # s: what the "child process" of ChildReporting says it used


class ChildReporting(GroundTruthReplay):
    """Ground-truth replay whose (pretend) worker process reports CHILD_CPU seconds."""

    child_cpu_seconds = CHILD_CPU


@pytest.mark.slow  # two 2 s tunnel runs: ~70 s under the background sweep's load
def test_a_run_records_its_cpu_time_with_its_childrens():
    spec = RunSpec(sequence="synthetic/tunnel", sequence_options={"duration": 2.0}, estimator="gt_replay")
    plain = execute_run(spec)
    assert plain.status == "ok", plain.reason
    cpu = plain.metrics["run_cpu_time"]
    # the whole run (rendering, wrappers, scoring) costs more CPU than the estimator's steps
    assert cpu > plain.metrics["cost_total"] >= 0.0
    child = execute_run(RunSpec(sequence="synthetic/tunnel", sequence_options={"duration": 2.0},
                                estimator="tests.test_paper_cost:ChildReporting"))
    assert child.status == "ok", child.reason
    assert CHILD_CPU < child.metrics["run_cpu_time"] < CHILD_CPU + 10 * max(cpu, 1.0)
