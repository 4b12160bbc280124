"""Specification of the window solver and marginalisation on a scene with known truth."""

from __future__ import annotations

import numpy as np
import sliding_window_scene as scene
from vio_gym_adapters.sliding_window.factors import (
    KeyframeState,
    Observations,
    Prior,
    StereoRig,
    reprojection,
)
from vio_gym_adapters.sliding_window.marginalization import marginalize_oldest
from vio_gym_adapters.sliding_window.preintegration import ImuNoise, Preintegration, imu_segment
from vio_gym_adapters.sliding_window.solver import (
    Graph,
    SolverOptions,
    linearize,
    solve,
    total_cost,
)

from vio_gym.geometry import make_T

CALIB = scene.calibration()
NOISE = ImuNoise(1.7e-4, 2.0e-3, 1.9e-5, 3.0e-3)


def _truth_state(motion, t):
    return KeyframeState(t, motion.R(t), motion.p(t), motion.v(t), np.zeros(3), np.zeros(3))


def _window(K=6, dt=0.3, seed=0, pixel_noise=0.5, outliers=0.0, motion=None):
    """Graph at the truth: K keyframes, IMU factors, stereo observations, tight prior on x0."""
    motion = motion or scene.Motion()
    rng = np.random.default_rng(seed)
    times = 0.5 + dt * np.arange(K)
    imu = motion.imu(0.0, times[-1] + 0.1)
    states = [_truth_state(motion, t) for t in times]
    P = scene.landmarks(300, seed=seed, length=10.0)
    S, L, C, XY = [], [], [], []
    f = CALIB.cameras[0].intrinsics[0]
    for s, t in enumerate(times):
        ids, xy0, xy1 = scene.observe(CALIB, make_T(motion.R(t), motion.p(t)), P)
        for cam, xy in ((0, xy0), (1, xy1)):
            xy = xy + rng.normal(0, pixel_noise / f, xy.shape)
            if outliers:
                bad = rng.random(len(ids)) < outliers
                xy[bad] += rng.normal(0, 30.0 / f, (bad.sum(), 2))
            S += [s] * len(ids)
            L += ids.tolist()
            C += [cam] * len(ids)
            XY += list(xy)
    obs = Observations(np.array(S), np.array(L), np.array(C), np.array(XY))
    used = np.unique(obs.landmark)
    remap = -np.ones(len(P), int)
    remap[used] = np.arange(len(used))
    obs = Observations(obs.state, remap[obs.landmark], obs.cam, obs.xy)
    factors = []
    for k in range(K - 1):
        pre = Preintegration(np.zeros(3), np.zeros(3), NOISE)
        pre.integrate(*imu_segment(imu, times[k], times[k + 1]))
        factors.append((k, k + 1, pre))
    H = np.eye(15) * 1e6
    prior = Prior.from_information([0], [states[0]], H, np.zeros(15))
    rig = StereoRig.from_calibration(CALIB, 0.5)
    return Graph(list(range(K)), states, P[used], obs, factors, prior, rig), states


def _perturb(graph, seed=1, sigma=0.05):
    rng = np.random.default_rng(seed)
    states = [graph.states[0]] + [s.retract(rng.normal(0, sigma, 15) * np.r_[0.2 * np.ones(3), np.ones(6), 0.01 * np.ones(6)]) for s in graph.states[1:]]
    P = graph.landmarks + rng.normal(0, sigma, graph.landmarks.shape)
    return Graph(graph.keys, states, P, graph.obs, graph.imu, graph.prior, graph.rig)


def _pos_err(states, truth):
    return max(np.linalg.norm(s.p - t.p) for s, t in zip(states, truth))


def test_reprojection_jacobians_match_numeric():
    graph, _ = _window(K=3)
    R = np.array([s.R for s in graph.states])
    p = np.array([s.p for s in graph.states])
    obs = graph.obs.select(np.arange(len(graph.obs)) < 40)
    r0, _, Jx, Jl = reprojection(R, p, graph.landmarks, obs, graph.rig)
    eps = 1e-6
    for k in range(6):
        d = np.zeros(15)
        d[k] = eps
        Rp = np.array([s.retract(d).R for s in graph.states])
        pp = np.array([s.retract(d).p for s in graph.states])
        rp, _, _, _ = reprojection(Rp, pp, graph.landmarks, obs, graph.rig, jacobians=False)
        Rm = np.array([s.retract(-d).R for s in graph.states])
        pm = np.array([s.retract(-d).p for s in graph.states])
        rm, _, _, _ = reprojection(Rm, pm, graph.landmarks, obs, graph.rig, jacobians=False)
        assert np.allclose(Jx[:, :, k], (rp - rm) / (2 * eps), atol=1e-4 * np.abs(Jx).max())
    for k in range(3):
        P = graph.landmarks.copy()
        P[:, k] += eps
        rp, _, _, _ = reprojection(R, p, P, obs, graph.rig, jacobians=False)
        P[:, k] -= 2 * eps
        rm, _, _, _ = reprojection(R, p, P, obs, graph.rig, jacobians=False)
        assert np.allclose(Jl[:, :, k], (rp - rm) / (2 * eps), atol=1e-4 * np.abs(Jl).max())


def test_window_solve_recovers_truth_from_perturbed_guess():
    graph, truth = _window()
    start = _perturb(graph)
    assert _pos_err(start.states, truth) > 0.03
    result = solve(start, SolverOptions(max_iterations=15))
    assert result.cost_final < result.cost_initial
    assert _pos_err(result.states, truth) < 0.01  # m
    assert max(np.linalg.norm(s.v - t.v) for s, t in zip(result.states, truth)) < 0.02  # m/s


def test_huber_loss_resists_outliers():
    graph, truth = _window(outliers=0.1)
    result = solve(_perturb(graph), SolverOptions(max_iterations=15, huber=1.5))
    assert _pos_err(result.states, truth) < 0.02
    quad = solve(_perturb(graph), SolverOptions(max_iterations=15, huber=1e9))
    assert _pos_err(quad.states, truth) > _pos_err(result.states, truth)


def test_marginalisation_keeps_the_optimum():
    """Marginalising x0 at the optimum leaves the remaining states' optimum unchanged."""
    graph, truth = _window(K=5)
    opt = solve(_perturb(graph), SolverOptions(max_iterations=20, relative_tolerance=1e-12))
    full = Graph(graph.keys, opt.states, opt.landmarks, graph.obs, graph.imu, graph.prior, graph.rig)
    prior, gone = marginalize_oldest(full, huber=1e9)
    keep_obs = ~gone[graph.obs.landmark] & (graph.obs.state > 0)
    remap = -np.ones(len(gone), int)
    remap[~gone] = np.arange(np.count_nonzero(~gone))
    sub = graph.obs.select(keep_obs)
    obs = Observations(sub.state - 1, remap[sub.landmark], sub.cam, sub.xy)
    imu = [(i - 1, j - 1, pre) for i, j, pre in graph.imu if i > 0]
    reduced = Graph(graph.keys[1:], opt.states[1:], opt.landmarks[~gone], obs, imu, prior, graph.rig)
    again = solve(reduced, SolverOptions(max_iterations=5, huber=1e9))
    for a, b in zip(again.states, opt.states[1:]):
        assert np.linalg.norm(a.p - b.p) < 5e-4
    # and the prior carries information: the reduced Hessian is better conditioned with it
    lin_with = linearize(reduced, 1e9).A
    assert np.linalg.matrix_rank(lin_with) > np.linalg.matrix_rank(linearize(reduced, 1e9, use_prior=False).A)


def test_total_cost_is_zero_mean_chi_square_at_truth():
    graph, _ = _window(pixel_noise=0.5)
    cost = total_cost(graph, huber=1e9)
    n = 2 * len(graph.obs)
    assert 0.7 * n < cost < 1.3 * n
