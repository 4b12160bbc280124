"""Episodes: the failure rule, estimator crashes, scoring of online and final trajectories."""

from __future__ import annotations

import json

import gymnasium
import numpy as np
import pytest
from test_env_support import TinySequence, synthetic, tiny_env  # noqa: F401

from vio_gym.env import VioEnv
from vio_gym.estimators import make_estimator
from vio_gym.geometry import make_T, so3_exp
from vio_gym.run import run_episode


def test_ground_truth_replay_gets_zero_error_and_a_full_episode():
    env = tiny_env(duration=10.0)
    res = run_episode(env, make_estimator("gt_replay"), seed=0)
    m = res.metrics
    assert not res.failed and res.record.end == "data_end" and res.exception is None
    assert m["frames"] == m["frames_ok"] == len(env.unwrapped.sequence)
    assert m["ate_rmse"] < 1e-9 and m["penalised_rmse"] < 1e-9 and m["coverage"] == 1.0
    assert np.nanmax(np.abs(res.record.error_translation)) < 1e-9
    assert np.all(np.abs(res.record.reward) < 1e-9)


def test_lost_from_10s_on_a_30s_sequence_fails_at_10s_plus_lost_timeout():
    env = tiny_env(duration=30.0)
    res = run_episode(env, make_estimator("gt_replay", failure_time=10.0), seed=0)
    assert res.failed and res.failure.reason == "lost"
    assert res.failure.time == pytest.approx(11.0, abs=1e-9)
    assert res.metrics["failure_time"] == pytest.approx(11.0)
    assert res.record.t[-1] == pytest.approx(11.0)  # the episode terminated there
    # constant speed on the circle: coverage is the time fraction
    assert res.metrics["coverage"] == pytest.approx(11.0 / 30.0, abs=1e-6)
    assert res.metrics["ate_rmse"] < 1e-9
    assert res.metrics["penalised_rmse"] > 0.1  # drift penalty over the 19 s lost
    d = json.loads(json.dumps(res.to_dict()))
    assert d["record"]["failure"]["reason"] == "lost" and d["metrics"]["failed"] is True


def test_lost_timeout_is_a_constructor_argument():
    env = tiny_env(duration=30.0, lost_timeout=2.5)
    res = run_episode(env, make_estimator("gt_replay", failure_time=10.0), seed=0)
    assert res.failure.time == pytest.approx(12.5)


def test_recovering_before_the_lost_timeout_is_not_a_failure():
    env = tiny_env(duration=5.0)
    res = run_episode(env, make_estimator("gt_replay", failure_time=1.0, recover_time=1.9), seed=0)
    assert not res.failed and res.metrics["frames_ok"] < res.metrics["frames"]


def test_no_initialisation_within_init_timeout_fails():
    env = tiny_env(duration=30.0, init_timeout=5.0)
    res = run_episode(env, make_estimator("gt_replay", init_time=8.0), seed=0)
    assert res.failure.reason == "init_timeout" and res.failure.time == pytest.approx(5.0)
    # nothing was tracked before the rule gave up: no distance covered
    assert res.metrics["coverage"] == 0.0


def test_never_initialising_before_the_data_ends_fails():
    env = tiny_env(duration=2.0)  # shorter than the 10 s init timeout
    res = run_episode(env, make_estimator("gt_replay", init_time=100.0), seed=0)
    assert res.failure.reason == "not_initialized" and res.failure.time == pytest.approx(2.0)
    assert np.isnan(res.metrics["ate_rmse"]) and res.notes
    assert res.metrics["coverage"] == 0.0


def test_a_divergent_estimate_fails_the_run():
    env = tiny_env(duration=5.0, divergence=5.0)
    res = run_episode(env, make_estimator("gt_replay", position_noise=50.0), seed=0)
    assert res.failure.reason == "divergence" and res.failure.frame_index <= 3


def test_an_estimator_exception_is_a_failed_episode_with_the_exception_recorded():
    closed = []

    class Crashing:
        def reset(self, calibration, seed=None):
            self.n = 0

        def step(self, obs):
            self.n += 1
            if self.n == 5:
                raise ZeroDivisionError("boom")
            from vio_gym.estimator import Estimate

            return Estimate(np.eye(4))

        def close(self):
            closed.append(True)

    env = tiny_env(duration=3.0)
    res = run_episode(env, Crashing(), seed=0)
    assert res.failed and res.failure.reason == "estimator_error"
    assert "ZeroDivisionError: boom" in res.failure.detail and "boom" in res.exception
    assert res.failure.frame_index == 4 and len(res.record) == 5 and closed == [True]


def test_an_estimator_returning_a_non_finite_pose_fails_the_episode_clearly():
    class Nan:
        def reset(self, calibration, seed=None):
            pass

        def step(self, obs):
            return {"pose": np.full(7, np.nan), "status": 0}

        def close(self):
            pass

    res = run_episode(tiny_env(), Nan(), seed=0)
    assert res.failure.reason == "estimator_error" and "not finite" in res.failure.detail


def test_crash_in_reset_and_in_final_trajectory_are_failures():
    class BadReset:
        def reset(self, calibration, seed=None):
            raise RuntimeError("no vocabulary")

        def step(self, obs):  # pragma: no cover - never reached
            raise AssertionError

        def close(self):
            pass

    res = run_episode(tiny_env(), BadReset(), seed=0)
    assert res.failure.reason == "estimator_error" and "no vocabulary" in res.failure.detail

    replay = make_estimator("gt_replay", final="truth")
    replay.final_trajectory = lambda: 1 / 0
    res = run_episode(tiny_env(), replay, seed=0)
    assert res.failed and "final_trajectory" in res.failure.detail and "ZeroDivisionError" in res.exception


def test_the_final_trajectory_is_scored_apart_from_the_online_one():
    env = tiny_env(duration=5.0)
    res = run_episode(env, make_estimator("gt_replay", position_noise=0.02, final="truth"), seed=1)
    m = res.metrics
    assert m["final_source"] == "estimator"
    assert m["final_ate_rmse"] < 1e-9 < 0.02 < m["ate_rmse"] < 0.06
    again = run_episode(env, make_estimator("gt_replay", position_noise=0.02, final="truth"), seed=1)
    assert again.metrics["ate_rmse"] == m["ate_rmse"]  # seeded noise


def test_the_agent_may_use_its_own_world_frame():
    W = make_T(so3_exp([0.0, 0.0, 2.0]), [100.0, -20.0, 3.0])
    res = run_episode(tiny_env(duration=5.0), make_estimator("gt_replay", world=W), seed=0)
    assert res.metrics["ate_rmse"] < 1e-9 and np.all(np.abs(res.record.reward) < 1e-9)


class _RotateBelievedExtrinsic(gymnasium.Wrapper):
    """A belief perturbation for this test: camera 0's believed T_B_C rotated by `deg`."""

    def __init__(self, env, deg):
        super().__init__(env)
        self.deg = deg

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        cal = info["calibration"]
        cam = cal.cameras[0]
        T = cam.T_B_C @ make_T(so3_exp([0.0, np.radians(self.deg), 0.0]), np.zeros(3))
        info["calibration"] = cal.with_camera(0, cam.replace(T_B_C=T))
        return obs, info


@pytest.mark.parametrize("deg, fails", [(0.4, False), (1.2, True)])
def test_replay_loses_track_when_the_believed_calibration_exceeds_a_tolerance(deg, fails):
    env = _RotateBelievedExtrinsic(tiny_env(duration=5.0), deg)
    est = make_estimator("gt_replay", tolerance={"rotation_deg": 1.0}, trigger_time=2.0)
    res = run_episode(env, est, seed=0)
    assert res.failed is fails
    assert est.deviation["rotation_deg"] == pytest.approx(deg, rel=1e-6)
    if fails:
        assert res.failure.time == pytest.approx(3.0) and "tolerance" in est.failure_cause


def lose_track_when_bias_is_large(believed, true, params):
    """A predicate given by name, as a serialisable run config would."""
    return 1.5 if params.get("bias", 0.0) > 0.1 else None


@pytest.mark.parametrize("bias, fails", [(0.05, False), (0.2, True)])
def test_replay_failure_predicate_and_parameter_bounds(bias, fails):
    est = make_estimator("gt_replay", fail_if="test_env_episode:lose_track_when_bias_is_large",
                         params={"bias": bias})
    res = run_episode(tiny_env(duration=5.0), est, seed=0)
    assert res.failed is fails
    if fails:
        assert res.failure.time == pytest.approx(2.5)
    est = make_estimator("gt_replay", params={"bias": bias}, param_bounds={"bias": 0.1})
    assert run_episode(tiny_env(duration=5.0), est, seed=0).failed is fails


def test_gymnasium_time_limit_truncation_is_recorded():
    from test_env_support import register_tiny

    env = gymnasium.make(register_tiny(), max_episode_steps=7)
    res = run_episode(env, make_estimator("gt_replay"), seed=0)
    assert not res.failed and len(res.record) == 7 and res.record.end == "truncated"
    assert res.metrics["mission_end"] == pytest.approx(0.30)


def test_diagnostics_are_recorded_per_frame():
    class WithDiag:
        def reset(self, calibration, seed=None):
            self.k = 0

        def step(self, obs):
            from vio_gym.estimator import Estimate

            self.k += 1
            return Estimate(np.eye(4))

        def diagnostics(self):
            return {"info_rank": 15, "info_dim": 15, "jacobian_cond": 10.0 * self.k, "hessian_min_eig": 1e-3}

        def close(self):
            pass

    res = run_episode(tiny_env(duration=1.0), WithDiag(), seed=0)
    assert res.record.diagnostics[2]["jacobian_cond"] == 30.0
    assert res.diagnostics_summary is not None


#: Short synthetic runs share one preset and seed, so their frames render once per session.
TUNNEL = {"duration": 3.0, "imu_noise": False, "imu_bias": False}


@pytest.mark.usefixtures("synthetic")
def test_synthetic_tunnel_replay_is_exact_and_lost_fails_at_lost_timeout():
    env = VioEnv("synthetic/tunnel", sequence_options=TUNNEL)
    res = run_episode(env, make_estimator("gt_replay"), seed=0)
    assert not res.failed and res.metrics["ate_rmse"] < 1e-9 and res.metrics["coverage"] == 1.0
    assert np.all(np.abs(res.record.reward) < 1e-9)
    res = run_episode(env, make_estimator("gt_replay", failure_time=1.0), seed=0)
    t0 = env.unwrapped.frame_times[0]
    assert res.failure.reason == "lost" and res.failure.time - t0 == pytest.approx(2.0, abs=1e-9)
    assert 0.5 < res.metrics["coverage"] < 0.8


@pytest.mark.slow
@pytest.mark.usefixtures("synthetic")
def test_synthetic_tunnel_30s_lost_from_10s_fails_at_11s():
    env = VioEnv("synthetic/tunnel", sequence_options={**TUNNEL, "duration": 30.0})
    res = run_episode(env, make_estimator("gt_replay", failure_time=10.0), seed=0)
    t0 = env.unwrapped.frame_times[0]
    assert res.failure.reason == "lost" and res.failure.time - t0 == pytest.approx(11.0, abs=1e-9)
    assert res.record.t[-1] - t0 == pytest.approx(11.0, abs=1e-9)


@pytest.mark.usefixtures("synthetic")
def test_dead_reckoning_follows_the_truth_on_a_noise_free_imu():
    env = VioEnv("synthetic/tunnel", sequence_options=TUNNEL)
    res = run_episode(env, make_estimator("dead_reckoning"), seed=0)
    assert not res.failed and res.metrics["ate_rmse"] < 1e-3, res.metrics
    level = run_episode(env, make_estimator("dead_reckoning", init="rest"), seed=0)
    assert level.metrics["ate_rmse"] > 10 * res.metrics["ate_rmse"]  # no initial velocity
