"""The sliding-window estimator on the synthetic tunnel through the environment.

Rendering the tunnel costs ~0.2-1 s per frame here, so the runs on images are marked
slow; the full 60 s numbers are in ``bench/RESULTS.md`` (``bench/bench_sliding_window.py``).
"""

from __future__ import annotations

import numpy as np
import pytest
from vio_gym_adapters.sliding_window import SlidingWindow, SlidingWindowConfig

from vio_gym.env import VioEnv
from vio_gym.estimators import make_estimator
from vio_gym.run.episode import run_episode
from vio_gym.wrappers import FocalLengthError

DURATION = 8.0


def test_registered_as_sliding_window_with_config_overrides():
    est = make_estimator("sliding_window", window_size=7, pixel_sigma=0.8)
    assert isinstance(est, SlidingWindow)
    assert est.config.window_size == 7 and est.config.pixel_sigma == 0.8
    assert SlidingWindowConfig().window_size == 10


def _episode(env, seed=0):
    res = run_episode(env, SlidingWindow(), seed=seed)
    assert res.exception is None, res.exception
    return res


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tunnel_online_ate_below_half_a_percent_of_path(seed):
    env = VioEnv("synthetic/tunnel", sequence_options={"seed": seed, "duration": DURATION})
    res = _episode(env, seed)
    path = env.unwrapped.sequence.ground_truth.path_length()
    assert not res.metrics["failed"], res.metrics["failure_reason"]
    assert res.metrics["coverage"] > 0.9
    assert res.metrics["ate_rmse"] < 0.005 * path, (res.metrics["ate_rmse"], path)
    diag = res.record.diagnostics[-1] if res.record.diagnostics else None
    assert diag is not None and diag["info_rank"] == diag["info_dim"]


@pytest.mark.slow
def test_tunnel_focal_error_increases_the_error():
    """focal x 1.05 scales every bearing and the stereo depth: a clear increase even on 8 s.

    R_IC 2 deg is checked at feature level (test_sliding_window_estimator, with the VIO
    gauge alignment) and at 60 s by ``bench/bench_sliding_window.py --perturbed``: on 8-20 s
    tunnel runs the accelerometer bias absorbs most of the tilt and the increase is within
    the spread between renderings, so a test of it here would be a coin toss.
    """
    opts = {"seed": 0, "duration": DURATION}
    nominal = _episode(VioEnv("synthetic/tunnel", sequence_options=opts)).metrics["ate_rmse"]
    focal = _episode(FocalLengthError(VioEnv("synthetic/tunnel", sequence_options=opts), scale=1.05))
    assert focal.metrics["ate_rmse"] > 1.5 * nominal


@pytest.mark.slow
def test_tunnel_standstill_ten_seconds_drifts_less_than_2cm():
    env = VioEnv("synthetic/tunnel", sequence_options={"seed": 0, "duration": 11.5, "standstill": 12.0})
    res = _episode(env)
    online = res.online
    assert online.t[-1] - online.t[0] >= 10.0
    p = online.positions
    assert np.linalg.norm(p - p[0], axis=1).max() < 0.02
