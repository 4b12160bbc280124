"""worst_case: a combination beats every single-axis run when the error needs both axes."""

from __future__ import annotations

import numpy as np
import pytest
from vio_gym_adapters.baselines import calibration_deviation

from vio_gym.env import VioEnv
from vio_gym.estimator import Estimate
from vio_gym.estimators import make_estimator
from vio_gym.search import Evaluator, dimension, worst_case


class InteractionReplay:
    """Ground truth plus a vertical drift that needs both a rotation and a focal error:
    z += 0.5 * (deg * |f - 1| * 100) * t^2 (an error no single belief perturbation causes)."""

    def __init__(self):
        self.inner = make_estimator("gt_replay")

    def bind_ground_truth(self, gt, calibration):
        self.true = calibration
        self.inner.bind_ground_truth(gt, calibration)

    def reset(self, calibration, seed=None):
        d = calibration_deviation(calibration, self.true)
        self.k = d["rotation_deg"] * d["focal_ratio"] * 100.0
        self.t0 = None
        self.inner.reset(calibration, seed)

    def step(self, obs):
        est = self.inner.step(obs)
        t = float(obs["t"])
        self.t0 = t if self.t0 is None else self.t0
        T = est.T_W_B.copy()
        T[2, 3] += 0.5 * self.k * (t - self.t0) ** 2
        return Estimate(T, est.status)

    def close(self):
        pass


BOX = [
    dimension("ExtrinsicRotationError.angle", -1.0, 1.0, 0.01, label="R_IC"),
    dimension("FocalLengthError.scale", 0.97, 1.03, 0.001, label="f"),
]


def _env():
    return VioEnv("synthetic/tunnel", sequence_options={"duration": 2.0})


def test_worst_case_finds_an_interaction_no_single_axis_run_shows():
    ev = Evaluator(InteractionReplay, _env)
    res = worst_case(ev, BOX, budget=16)
    assert res.executed <= 16
    assert set(res.single_axis) == {"R_IC", "f"} and all(len(v) == 2 for v in res.single_axis.values())
    assert res.single_axis_best < 1e-6  # each axis alone: no error
    assert res.exceeds_single_axis and res.value > 1e-3
    assert res.levels["R_IC"] != 0.0 and res.levels["f"] != 1.0
    # the seeded corner (both at a bound) is the true worst point of this box
    assert abs(res.levels["R_IC"]) == pytest.approx(1.0) and abs(res.levels["f"] - 1.0) == pytest.approx(0.03)
    assert res.trial.penalised_rmse == pytest.approx(res.value)


def test_worst_case_respects_its_budget_and_snaps_to_the_grid():
    ev = Evaluator(InteractionReplay, _env)
    res = worst_case(ev, BOX, budget=7)
    assert ev.executed == res.executed == 7
    for t in res.runs:
        for e in t.perturbations:
            level = e.get("angle", e.get("scale"))
            step = 0.01 if "angle" in e else 0.001
            assert np.isclose(level / step, round(level / step))
