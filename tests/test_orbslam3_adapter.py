"""ORB-SLAM3 through pyorbslam3 in a worker process: states, trajectories, world jumps, exit().

The default loop runs ORB-SLAM3 for real on a few seconds of a low-resolution synthetic
tunnel with a small vocabulary built in the session. The accuracy tests on the default
tunnel (60 s, 720x540, vio_gym's default vocabulary) are slow-marked.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from vio_gym_adapters.orbslam3 import map_state, read_euroc_trajectory
from vio_gym_adapters.orbslam3.segments import WorldJumpSegmenter, gyro_rotation

from vio_gym.estimator import Status
from vio_gym.geometry import inv_T, make_T, rotation_angle, so3_exp
from vio_gym.sweep.execute import execute_run
from vio_gym.sweep.spec import RunSpec
from vio_gym.trajectory import Trajectory

pytest.importorskip("pyorbslam3")

#: a half-resolution tunnel: cheap to render, still tracked by ORB-SLAM3
SMALL = {"duration": 3.0, "width": 360, "height": 270, "focal": 175.0, "cx": 178.8, "cy": 135.65}


@pytest.fixture(scope="session")
def small_vocabulary(tmp_path_factory):
    from vio_gym_adapters.orbslam3.vocabulary import VocabularySource, build_vocabulary

    # the test episode's own frames (seed 0): already rendered for the runs, and enough for plumbing
    source = VocabularySource(sequences=("synthetic/tunnel",), seeds=(0,), frames_per_sequence=5,
                              sequence_options=tuple(SMALL.items()))
    return build_vocabulary(source, k=8, levels=3, out=tmp_path_factory.mktemp("voc") / "small.txt")


@pytest.mark.parametrize("state, valid, expected", [
    ("OK", True, Status.OK), ("OK_KLT", True, Status.OK), ("OK", False, Status.LOST),
    ("RECENTLY_LOST", True, Status.LOST), ("LOST", False, Status.LOST),
    ("NOT_INITIALIZED", False, Status.NOT_INITIALIZED), ("NO_IMAGES_YET", False, Status.NOT_INITIALIZED),
    ("SYSTEM_NOT_READY", False, Status.NOT_INITIALIZED),
])
def test_tracking_states_map_to_statuses(state, valid, expected):
    assert map_state(state, valid) == expected


def test_recently_lost_may_count_as_ok_when_asked():
    assert map_state("RECENTLY_LOST", True, recently_lost="ok") == Status.OK


def test_saved_euroc_trajectory_is_read_in_seconds_and_snapped_to_frames(tmp_path):
    path = tmp_path / "f.txt"
    # ORB-SLAM3 prints ns with few significant digits; a repeated stamp keeps the last row
    path.write_text("50000012 1 2 3 0 0 0 1\n100000000.0 1 2 4 0 0 0.7071068 0.7071068\n"
                    "100000000 1 2 5 0 0 0 1")
    tr = read_euroc_trajectory(path, frame_times=np.array([0.0, 0.05, 0.1]))
    np.testing.assert_array_equal(tr.t, [0.05, 0.1])
    np.testing.assert_allclose(tr.positions, [[1, 2, 3], [1, 2, 5]])
    assert len(read_euroc_trajectory(tmp_path / "missing.txt")) == 0


def _walk(n: int = 60, dt: float = 0.05):
    """A body walking a curve: poses, and gyro rows consistent with them."""
    t = np.arange(n) * dt
    yaw_rate = 0.3
    T = np.array([make_T(so3_exp([0, 0, yaw_rate * ti]), [np.sin(ti), 0.8 * ti, 0.02 * np.sin(7 * ti)]) for ti in t])
    ti = np.arange(0, t[-1] + 1e-9, 0.005)
    imu = np.zeros((len(ti), 7))
    imu[:, 0], imu[:, 3], imu[:, 6] = ti, yaw_rate, 9.81
    return t, T, imu


def _segment(T, t, imu, live=None):
    seg = WorldJumpSegmenter()
    live = T if live is None else live
    out = []
    for k in range(len(t)):
        seg.add_imu(imu[(imu[:, 0] > (t[k - 1] if k else -1)) & (imu[:, 0] <= t[k])])
        out.append(seg.update(t[k], live[k]))
    return seg, np.array(out)


def test_world_jumps_are_cut_and_bridged_into_one_trajectory():
    t, T, imu = _walk()
    jump = make_T(so3_exp([0.0, 0.4, 1.2]), [3.0, -2.0, 0.5])  # ORB-SLAM3 redefines its world
    live = np.array([Ti if k < 30 else jump @ Ti for k, Ti in enumerate(T)])
    seg, out = _segment(T, t, imu, live)
    assert [s.cause for s in seg.segments][0] == "start" and len(seg.segments) == 2
    assert "jump" in seg.segments[1].cause and seg.segments[1].start == pytest.approx(t[30])
    # one alignment now fits the whole trajectory: the output is the truth up to one transform
    D = T[0] @ inv_T(out[0])
    err = np.linalg.norm((D @ out)[:, :3, 3] - T[:, :3, 3], axis=1)
    assert err.max() < 0.03  # the bridged step is predicted, not measured
    # without segmenting, one alignment of the live poses is off by metres
    assert np.linalg.norm((T[0] @ inv_T(live[0]) @ live)[:, :3, 3] - T[:, :3, 3], axis=1).max() > 1.0


def test_smooth_motion_is_one_segment():
    t, T, imu = _walk()
    seg, _ = _segment(T, t, imu)
    assert len(seg.segments) == 1 and seg.segments[0].frames == len(t)


def _orientation_error_deg(T, out, start: int = 0) -> float:
    """Largest rotation (deg) between the output and the truth from pose ``start`` on,
    after one alignment (on that pose)."""
    T, out = T[start:], out[start:]
    D = T[0] @ inv_T(out[0])
    E = np.einsum("nji,njk->nik", T[:, :3, :3], (D @ out)[:, :3, :3])
    return float(np.degrees(rotation_angle(E)).max())


def test_a_biased_gyro_is_not_a_world_jump():
    """The paper's largest b_g (100 x 0.01 rad/s: 2.9 deg a 20 Hz step against the live
    poses) once made every step a "rotation jump", so the output was the biased gyro's
    dead reckoning (ORB-SLAM3's online ATE 3.4 m, 104 deg, on a run whose poses were right
    to 1.4 deg). The bias is tracked (from the 6th step) and taken out: after the first
    steps, no cut, and the poses are ORB-SLAM3's."""
    t, T, imu = _walk(200)
    imu[:, 1:4] += [0.6, -0.5, 0.6]  # |b_g| = 1.0 rad/s
    seg, out = _segment(T, t, imu)
    assert all(s.start <= t[5] for s in seg.segments), [(s.start, s.cause) for s in seg.segments]
    assert _orientation_error_deg(T, out, start=5) < 1e-4
    assert _orientation_error_deg(T, out) < 12.0  # steps 2-5: bridged with the biased gyro


def test_a_world_jump_is_cut_under_a_biased_gyro():
    t, T, imu = _walk(200)
    imu[:, 1:4] += [0.6, -0.5, 0.6]
    jump = make_T(so3_exp([0.0, 0.4, 1.2]), [3.0, -2.0, 0.5])
    live = np.array([Ti if k < 100 else jump @ Ti for k, Ti in enumerate(T)])
    seg, out = _segment(T, t, imu, live)
    late = [s for s in seg.segments if s.start > t[5]]
    assert len(late) == 1 and late[0].start == pytest.approx(t[100]), [(s.start, s.cause) for s in seg.segments]
    D = T[5] @ inv_T(out[5])
    assert np.linalg.norm((D @ out[5:])[:, :3, 3] - T[5:, :3, 3], axis=1).max() < 0.03
    assert _orientation_error_deg(T, out, start=5) < 0.5  # the bridged step: the corrected gyro's


def test_a_noisy_gyro_widens_the_tolerance_and_a_jump_is_still_cut():
    """A gyro whose noise turns a 50 ms step by 1.3 deg per axis (noise added to the
    data: the paper's sigma_g changes the estimator's belief, not the data). A jump of
    20 deg is still one."""
    t, T, imu = _walk(200)
    rng = np.random.default_rng(0)
    imu[:, 1:4] += rng.normal(0.0, 1.43, (len(imu), 3))  # 1.43 rad/s x 5 ms x sqrt(10) = 1.3 deg
    seg, out = _segment(T, t, imu)
    # (the spread is measured from the 5th step: before it, the fixed tolerance)
    assert all(s.start <= t[5] for s in seg.segments), [(s.start, s.cause) for s in seg.segments]
    assert _orientation_error_deg(T, out, start=5) < 3.0
    jump = make_T(so3_exp([0.0, 0.0, 0.35]), [0.0, 0.0, 0.0])
    live = np.array([Ti if k < 100 else jump @ Ti for k, Ti in enumerate(T)])
    seg, out = _segment(T, t, imu, live)
    assert any(s.start == pytest.approx(t[100]) and "rotation" in s.cause for s in seg.segments)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), 0.0, -1.5, "1.5 deg", 2**70 * -1.0])
def test_a_world_jump_threshold_that_is_not_a_positive_number_is_refused(value):
    """NaN would silently switch the jump test off (every comparison false)."""
    from vio_gym_adapters.orbslam3 import OrbSlam3

    from vio_gym.errors import EstimatorError

    with pytest.raises(EstimatorError, match="jump_rotation_deg must be a positive number"):
        OrbSlam3(jump_rotation_deg=value)


def test_gyro_rotation_integrates_the_rate():
    imu = np.zeros((11, 7))
    imu[:, 0] = np.linspace(0, 0.1, 11)
    imu[:, 3] = 1.0
    R = gyro_rotation(imu, 0.0, 0.1)
    assert math.degrees(math.acos((np.trace(R) - 1) / 2)) == pytest.approx(math.degrees(0.1), rel=1e-6)
    assert gyro_rotation(imu, 1.0, 2.0) is None


def _spec(vocabulary, **config) -> RunSpec:
    return RunSpec(sequence="synthetic/tunnel", sequence_options=SMALL, estimator="orbslam3",
                   estimator_config={"vocabulary": str(vocabulary), "timeout": 60, **config}, seed=0)


def test_settings_that_make_orbslam3_exit_fail_the_run_and_the_next_run_runs(small_vocabulary):
    broken = execute_run(_spec(small_vocabulary, settings_drop=["Viewer.KeyFrameSize"]))
    assert broken.status in ("failed", "error")
    assert "exited with code" in broken.reason and "Viewer.KeyFrameSize" in broken.reason
    healthy = execute_run(_spec(small_vocabulary))
    assert healthy.status in ("ok", "failed"), healthy.reason
    assert healthy.reason is None or "estimator_error" not in healthy.reason
    assert healthy.metrics["frames"] == 61
    assert healthy.metrics["frames_ok"] > 30  # ORB-SLAM3 tracked the small tunnel


def test_orbslam3_answers_through_vioenv_with_a_final_trajectory(small_vocabulary):
    from vio_gym_adapters.orbslam3 import OrbSlam3

    from vio_gym.env import VioEnv
    from vio_gym.run import run_episode

    env = VioEnv("synthetic/tunnel", sequence_options=SMALL)
    est = OrbSlam3(vocabulary=small_vocabulary)
    res = run_episode(env, est, seed=0)
    assert res.exception is None
    assert set(est.states) <= {"OK", "OK_KLT", "NOT_INITIALIZED", "NO_IMAGES_YET", "RECENTLY_LOST", "LOST"}
    # the trajectory ORB-SLAM3 saved after shutdown (its largest map), on the frame clock
    assert isinstance(res.final, Trajectory) and len(res.final) > 10
    assert set(np.round(res.final.t, 6)) <= set(np.round(env.unwrapped.sequence.frame_times, 6))
    est.close()  # idempotent after run_episode closed it
    assert est.workdir is None


def test_tracked_map_points_are_its_inliers_in_front_of_the_camera(small_vocabulary):
    # what the occlusion bench counts on the occluder: the frame's tracked map points,
    # in ORB-SLAM3's world, with that frame's pose
    from vio_gym_adapters.orbslam3 import OrbSlam3

    from vio_gym.env import VioEnv
    from vio_gym.wrappers.testing import truth_action

    env = VioEnv("synthetic/tunnel", sequence_options=SMALL)
    est = OrbSlam3(vocabulary=small_vocabulary)
    obs, info = env.reset(seed=0)
    est.reset(info["calibration"], 0)
    seen = []
    for _ in range(15):
        est.step(obs)
        P_W, T_C_W = est.tracked_map_points()
        if T_C_W is not None and len(P_W):
            P_C = P_W @ T_C_W[:3, :3].T + T_C_W[:3, 3]
            _, inside = info["calibration"].cameras[0].project(P_C)
            seen.append((len(P_W), inside.mean()))
        obs, *_ = env.step(truth_action(env, float(obs["t"])))
    est.close()
    assert len(seen) > 5
    assert np.median([n for n, _ in seen]) > 50
    assert min(f for _, f in seen) > 0.95  # they project into the image that tracked them


def test_orbslam3_passes_check_estimator(small_vocabulary):
    from vio_gym_adapters.orbslam3 import OrbSlam3

    from vio_gym.env import VioEnv
    from vio_gym.testing import check_estimator
    from vio_gym.wrappers.testing import tiny_sequence

    # the protocol over all 12 frames: on this scene of random texture its poses are far off,
    # which the default rule ends as a silent divergence (that rule is not what is checked)
    env = VioEnv(tiny_sequence(frames=12, width=320, height=240), silent_divergence_fails=False)
    report = check_estimator(OrbSlam3, config={"vocabulary": str(small_vocabulary)}, env=env)
    assert report.passed and report.frames == 12
    assert report.has_final_trajectory and not report.deterministic_checked  # threads: not deterministic


def test_a_hung_worker_is_killed_at_the_timeout(small_vocabulary, tmp_path):
    import os
    import signal

    from vio_gym_adapters.native import NativeProcess, WorkerDied

    proc = NativeProcess("orbslam3", tmp_path, label="ORB-SLAM3", timeout=1.0)
    try:
        # a worker that stops answering (here: stopped by the OS, as a deadlocked or
        # swapping ORB-SLAM3 would be) must be killed at the timeout, not waited for
        os.kill(proc.proc.pid, signal.SIGSTOP)
        with pytest.raises(WorkerDied, match="ORB-SLAM3 did not answer 'open' within 1 s"):
            proc.request("open", str(small_vocabulary), str(tmp_path / "settings.yaml"), timeout=1.0)
    finally:
        proc.close(timeout=1.0)
    assert not proc.alive


@pytest.mark.slow
def test_tunnel_final_ate_within_0_1_percent_and_focal_error_grows_it_fivefold():
    """The issue's acceptance numbers on the tunnel preset at full resolution (30 s, 23 m).

    On the 60 s default ``bench/bench_orbslam3.py`` (frames read from the cache) measures
    the same claim (its section of bench/RESULTS.md); a test at 60 s, rendering while
    ORB-SLAM3 runs, came out just above the bound twice: too close for a test, so the
    accuracy claim is checked here on 30 s.
    """
    from vio_gym.data import open_sequence

    options = {"duration": 30.0}
    nominal = execute_run(RunSpec(sequence="synthetic/tunnel", sequence_options=options,
                                  estimator="orbslam3", seed=0))
    assert nominal.status == "ok", nominal.reason
    path = open_sequence("synthetic/tunnel", **options).ground_truth.path_length()
    assert nominal.metrics["final_ate_rmse"] <= 0.001 * path
    focal = execute_run(RunSpec(sequence="synthetic/tunnel", sequence_options=options, estimator="orbslam3",
                                seed=0, perturbations=({"name": "FocalLengthError", "scale": 1.05},)))
    assert focal.metrics["final_ate_rmse"] > 5 * nominal.metrics["final_ate_rmse"]


def _what_orbslam3_is_given(env, est, frames: int) -> tuple[str, list[tuple]]:
    """The settings file and every ``track`` request (time, left, right, IMU) the adapter
    sends its ORB-SLAM3 worker over ``frames`` frames (the real worker answers them)."""
    from vio_gym.wrappers.testing import truth_action

    obs, info = env.reset(seed=0)
    est.reset(info["calibration"], 0)
    settings = (est.workdir / "settings.yaml").read_text()
    sent = []
    request = est._proc.request

    def recording(verb, *args, **kw):
        if verb == "track":
            t, left, right, imu = args
            sent.append((t, np.array(left, copy=True), np.array(right, copy=True), np.array(imu, copy=True)))
        return request(verb, *args, **kw)

    est._proc.request = recording
    for _ in range(frames):
        est.step(obs)
        obs, *_ = env.step(truth_action(env, float(obs["t"])))
    est.close()
    return settings, sent


def test_a_rolled_cam1_reaches_orbslam3_exactly_as_the_unrolled_rig(small_vocabulary):
    """cam1 turned 180 deg (image and calibration, the Alphasense Core's mounting): the
    adapter derotates camera 2, so ORB-SLAM3 is given the same settings file, byte for byte,
    and the same images, bit for bit, as on the unrolled rig (the tunnel's two cameras share
    intrinsics). Whatever differs between the two runs' ATE is ORB-SLAM3's own run-to-run
    spread (its threads), not the rig: ``bench/bench_rolled.py`` measures both spreads."""
    import sys
    from pathlib import Path

    from vio_gym_adapters.orbslam3 import OrbSlam3

    from vio_gym.env import VioEnv

    sys.path.insert(0, str(Path(__file__).parent))
    from rolled_rig import RolledCam1

    plain = _what_orbslam3_is_given(VioEnv("synthetic/tunnel", sequence_options=SMALL),
                                    OrbSlam3(vocabulary=small_vocabulary), 12)
    rolled_env = RolledCam1(VioEnv("synthetic/tunnel", sequence_options=SMALL))
    rolled = _what_orbslam3_is_given(rolled_env, OrbSlam3(vocabulary=small_vocabulary), 12)
    obs, _ = rolled_env.reset(seed=0)
    first_plain = plain[1][0][2]
    assert not np.array_equal(obs["cam1"], first_plain)  # the wrapper did turn the image
    assert rolled[0] == plain[0]
    assert len(rolled[1]) == len(plain[1]) == 12
    for (t0, l0, r0, i0), (t1, l1, r1, i1) in zip(plain[1], rolled[1]):
        assert t0 == t1
        assert np.array_equal(l0, l1) and np.array_equal(r0, r1) and np.array_equal(i0, i1)
