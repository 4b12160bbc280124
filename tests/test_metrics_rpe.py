"""RPE: identical to evo (the oracle) for frame and distance windows, SE(3) and Sim(3)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from _metrics_trajectories import perturbed_estimate, smooth_trajectory, to_evo

from vio_gym.errors import TrajectoryError
from vio_gym.metrics import rpe, window_pairs
from vio_gym.trajectory import Trajectory

evo_sync = pytest.importorskip("evo.core.sync")
from evo.core import metrics as evo_metrics  # noqa: E402
from evo.core.units import Unit  # noqa: E402

REL = 1e-9
STATS = ("rmse", "mean", "median", "std", "min", "max", "sse")
UNITS = {"frames": Unit.frames, "m": Unit.meters}


def evo_rpe(gt, est, *, delta, unit, align=None, all_pairs=False, from_ref=False):
    ref_e, est_e = evo_sync.associate_trajectories(to_evo(gt), to_evo(est), max_diff=0.01)
    est_e = copy.deepcopy(est_e)
    if align:
        est_e.align(ref_e, correct_scale=align == "sim3")
    out = {}
    for name, rel in (("trans", evo_metrics.PoseRelation.translation_part),
                      ("rot", evo_metrics.PoseRelation.rotation_angle_deg)):
        m = evo_metrics.RPE(rel, delta=delta, delta_unit=UNITS[unit], rel_delta_tol=0.1,
                            all_pairs=all_pairs, pairs_from_reference=from_ref)
        m.process_data((ref_e, est_e))
        out[name] = (m.get_all_statistics(), m.delta_ids)
    return out


CASES = [
    dict(delta=1, unit="frames"),
    dict(delta=7, unit="frames"),
    dict(delta=5, unit="frames", all_pairs=True),
    dict(delta=2.0, unit="m"),
    dict(delta=10.0, unit="m", align="se3"),
    dict(delta=3.0, unit="m", align="sim3"),
    dict(delta=4.0, unit="m", all_pairs=True),
    dict(delta=2.5, unit="m", all_pairs=True, align="sim3", from_ref=True),
    dict(delta=5.0, unit="m", from_ref=True),
]


@pytest.mark.parametrize("case", CASES, ids=[str(c) for c in CASES])
@pytest.mark.parametrize("seed", [0, 3])
def test_rpe_statistics_equal_evo(case, seed):
    gt = smooth_trajectory(700, seed=seed, jitter=0.1)
    scale = 0.6 if case.get("align") == "sim3" else 1.0
    est = perturbed_estimate(gt, seed, scale=scale)
    res = rpe(gt, est, delta=case["delta"], delta_unit=case["unit"],
              all_pairs=case.get("all_pairs", False), align=case.get("align") or "none",
              pairs_from_reference=case.get("from_ref", False))
    theirs = evo_rpe(gt, est, delta=case["delta"], unit=case["unit"], align=case.get("align"),
                     all_pairs=case.get("all_pairs", False), from_ref=case.get("from_ref", False))
    np.testing.assert_array_equal(res.windows[:, 1], theirs["trans"][1])
    for name, stats in (("trans", res.trans), ("rot", res.rot)):
        for k in STATS:
            assert getattr(stats, k) == pytest.approx(theirs[name][0][k], rel=REL, abs=1e-12), \
                (name, k)


def test_time_windows_follow_the_timestamps():
    t = np.array([0.0, 0.4, 1.0, 1.1, 2.5, 3.0, 3.6])
    T = np.tile(np.eye(4), (t.size, 1, 1))
    np.testing.assert_array_equal(window_pairs(T, t, 1.0, "s"), [[0, 2], [2, 4], [4, 6]])
    ap = window_pairs(T, t, 1.0, "s", all_pairs=True, rel_tol=0.1)
    assert [0, 2] in ap.tolist() and all(abs(t[j] - t[i] - 1.0) <= 0.1 for i, j in ap)


def test_rpe_of_a_rigidly_moved_copy_is_zero():
    gt = smooth_trajectory(300, seed=1)
    from _metrics_trajectories import random_rigid

    from vio_gym.geometry import make_T
    R, t, _ = random_rigid(2)
    est = gt.transform(left=make_T(R, t))
    res = rpe(gt, est, delta=1.0, delta_unit="m")
    assert res.trans.max < 1e-9 and res.n_pairs > 10


def test_rpe_window_longer_than_the_trajectory_is_an_error():
    gt = smooth_trajectory(50, seed=1)
    with pytest.raises(TrajectoryError, match="no window"):
        rpe(gt, gt, delta=1e6, delta_unit="m")
    with pytest.raises(TrajectoryError):
        rpe(gt, gt, delta=1.5, delta_unit="frames")
    with pytest.raises(TrajectoryError):
        rpe(gt, Trajectory(gt.t, gt.T), delta=1.0, delta_unit="parsecs")
