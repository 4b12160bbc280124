"""The reference estimators on the rigs and starts a CERBERUS user meets.

- a rolled cam1 (the Alphasense Core mounts it upside down): image turned 180 deg and
  calibration transformed to match, on real EuRoC and on the tunnel: ATE within 1.2x of
  the unrolled run;
- a 30 % textured occluder present from frame 0 (d = 5): both initialise within the
  init timeout (the initialiser is robust to it) and keep tracking;
- an accelerometer bias of 10 m/s^2 (never initialises): the initialiser backs off, so
  the run processes many frames per alignment attempt.
"""

from __future__ import annotations

import numpy as np
import pytest
from rolled_rig import NudgedCam1, RolledCam1

from vio_gym.env import VioEnv
from vio_gym.estimator import Status
from vio_gym.estimators import make_estimator
from vio_gym.run.episode import run_episode
from vio_gym.wrappers import perturb

REFERENCE = ("msckf", "sliding_window")


def _euroc(shared_data) -> str:
    return f"euroc:{shared_data / 'euroc_v1_01_micro'}"


@pytest.mark.filterwarnings("ignore:.*rows name an image that is not in data")  # the corpus quirk (test_data_euroc_real)
@pytest.mark.parametrize("name", REFERENCE)
def test_rolled_cam1_on_real_euroc_tracks_like_the_unrolled_rig(shared_data, name):
    results = {}
    for rolled in (False, True):
        env = VioEnv(_euroc(shared_data))
        if rolled:
            env = RolledCam1(env)
        results[rolled] = run_episode(env, make_estimator(name), seed=0)
    nominal, rolled = results[False].metrics, results[True].metrics
    assert nominal["frames_ok"] >= 70 and rolled["frames_ok"] == nominal["frames_ok"]
    assert rolled["ate_rmse"] <= 1.2 * nominal["ate_rmse"], (rolled["ate_rmse"], nominal["ate_rmse"])


@pytest.mark.slow
@pytest.mark.parametrize("name", REFERENCE + ("orbslam3",))
def test_rolled_cam1_on_20_s_of_tunnel_tracks_like_the_unrolled_rig(name):
    """20 s of tunnel, cam1 turned 180 deg. The unrolled reference is the mean ATE of three
    runs that are the same to numerical precision (the believed extrinsic as is and turned
    by +-1e-9 rad): over 20 s both reference estimators are chaotic at that level (the
    spread of the three is in bench/RESULTS.md, section `rolled`), so one run alone is not a
    reference. ORB-SLAM3 is not deterministic (threads): its three reference runs differ
    anyway; its final trajectory is scored. Its thread races also, rarely, make a run of
    this very input diverge silently (once in CI: 4.4 m off at 19 s of an unrolled run;
    0 of 20 runs, 10 rolled and 10 unrolled, when measured here), so a failed ORB-SLAM3
    run is run once more: a rig it cannot use fails both."""
    if name == "orbslam3":
        pytest.importorskip("pyorbslam3")
    key = "final_ate_rmse" if name == "orbslam3" else "ate_rmse"
    options = {"seed": 0, "duration": 20.0}
    attempts = 2 if name == "orbslam3" else 1  # the filters are deterministic

    def ate_of(wrap) -> float:
        failures = []
        for _ in range(attempts):
            res = run_episode(wrap(VioEnv("synthetic/tunnel", sequence_options=options)), make_estimator(name),
                              seed=0)
            if not res.failed:
                return res.metrics[key]
            failures.append(res.failure)
        raise AssertionError(failures)

    reference = [ate_of(lambda e, eps=eps: NudgedCam1(e, eps)) for eps in (0.0, 1e-9, -1e-9)]
    rolled = ate_of(RolledCam1)
    # ORB-SLAM3 is given exactly the unrolled rig's input on the rolled rig (settings byte
    # for byte, images bit for bit: test_orbslam3_adapter.py), so its rolled run is one
    # more draw of its unrolled run-to-run spread, which alone spans 1.3-1.9x between
    # single runs (bench/RESULTS.md, section `rolled`, compares the means of repeated
    # runs). A single-run bound at 1.2x would test that spread; 2.5x still catches a rig
    # it cannot use (no stereo matches: failed, or metres off).
    bound = 2.5 if name == "orbslam3" else 1.2
    assert rolled <= bound * np.mean(reference), (rolled, reference)


def _occluded_tunnel(duration: float):
    env = VioEnv("synthetic/tunnel", sequence_options={"seed": 0, "duration": duration})
    return perturb(env, [{"name": "Occlusion", "rate": 0.3, "dynamics": 5.0}])


@pytest.mark.parametrize("name", REFERENCE)
def test_occluder_from_frame_0_does_not_stop_initialisation(name):
    """30 % textured occluder at d = 5 from the first frame: its features (more than the
    scene's) scroll 20 px a frame and once poisoned the moving-start alignment. Both
    estimators initialise at the end of their first window, well inside the 10 s init
    timeout, with a velocity from the static scene (no failure, centimetre ATE)."""
    env = _occluded_tunnel(6.0)
    res = run_episode(env, make_estimator(name), seed=0)
    assert res.record.init_time is not None and res.record.init_time - res.record.t[0] <= 1.5
    assert np.all(np.asarray(res.record.status)[res.record.t >= res.record.init_time] == Status.OK)
    assert not res.failed, res.failure
    assert res.metrics["ate_rmse"] < 0.05, res.metrics["ate_rmse"]


@pytest.mark.slow
@pytest.mark.parametrize("name", REFERENCE)
def test_occluder_from_frame_0_costs_little_accuracy_over_20_s(name):
    nominal = run_episode(VioEnv("synthetic/tunnel", sequence_options={"seed": 0, "duration": 20.0}),
                          make_estimator(name), seed=0)
    occluded = run_episode(_occluded_tunnel(20.0), make_estimator(name), seed=0)
    assert not occluded.failed, occluded.failure
    assert occluded.metrics["coverage"] > 0.99
    assert occluded.metrics["ate_rmse"] < max(3.0 * nominal.metrics["ate_rmse"], 0.05)


@pytest.mark.parametrize("name", REFERENCE)
def test_never_initialising_run_makes_one_alignment_attempt_per_many_frames(name):
    """Accelerometer bias 10 m/s^2: no window gives gravity. With the back-off the moving
    alignment runs on at most one frame in ten over 12 s (it ran on every frame before)."""
    env = VioEnv("synthetic/tunnel", sequence_options={"seed": 0, "duration": 12.0}, init_timeout=float("inf"))
    env = perturb(env, [{"name": "ImuBias", "sensor": "accel", "magnitude": 10.0}])
    est = make_estimator(name)
    res = run_episode(env, est, seed=0)
    assert res.metrics["frames_ok"] == 0 and res.metrics["frames"] == 241
    init = est.initializer
    assert init.frames == 241
    assert 5 <= init.attempts <= 24, init.attempts
