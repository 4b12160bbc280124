"""Specification of the IMU preintegration (Forster et al.): increments, bias Jacobians,
factor Jacobians, covariance."""

from __future__ import annotations

import numpy as np
import pytest
from vio_gym_adapters.sliding_window.preintegration import ImuNoise, Preintegration, imu_segment

from vio_gym.geometry import GRAVITY_W, right_jacobian_so3, skew, so3_exp, so3_log

ZERO3 = np.zeros(3)
NOISE = ImuNoise(gyro_noise=1.7e-4, accel_noise=2.0e-3, gyro_walk=1.9e-5, accel_walk=3.0e-3)


def _pose(t: float):
    R = so3_exp(np.array([0.3 * np.sin(t), 0.2 * t, 0.1 * np.cos(2 * t)]))
    p = np.array([np.sin(t), np.cos(0.7 * t), 0.3 * t * t])
    return R, p


def _vel(t: float) -> np.ndarray:
    return np.array([np.cos(t), -0.7 * np.sin(0.7 * t), 0.6 * t])


def _acc_world(t: float) -> np.ndarray:
    return np.array([-np.sin(t), -0.49 * np.cos(0.7 * t), 0.6])


def _imu(t0: float, t1: float, rate: float = 1000.0, bg=ZERO3, ba=ZERO3) -> np.ndarray:
    ts = np.arange(t0, t1 + 0.5 / rate, 1.0 / rate)
    rows = []
    h = 1e-5
    for t in ts:
        R, _ = _pose(t)
        w = so3_log(_pose(t - h)[0].T @ _pose(t + h)[0]) / (2 * h)
        a = R.T @ (_acc_world(t) - GRAVITY_W)
        rows.append(np.concatenate([[t], w + bg, a + ba]))
    return np.array(rows)


def _state(t: float, bg=ZERO3, ba=ZERO3):
    R, p = _pose(t)
    return (R, p, _vel(t), np.array(bg, float), np.array(ba, float))


def _preintegrate(imu, t0, t1, bg=ZERO3, ba=ZERO3) -> Preintegration:
    pre = Preintegration(bg, ba, NOISE)
    pre.integrate(*imu_segment(imu, t0, t1))
    return pre


def test_increments_match_true_relative_motion():
    imu = _imu(0.0, 1.0)
    pre = _preintegrate(imu, 0.2, 0.7)
    xi, xj = _state(0.2), _state(0.7)
    r = pre.residual(xi, xj)
    assert pre.dt == pytest.approx(0.5)
    assert np.linalg.norm(r[:3]) < 1e-5  # rad
    assert np.linalg.norm(r[3:9]) < 1e-4  # m, m/s
    R_j, p_j, v_j = pre.predict(*xi)
    assert np.allclose(p_j, xj[1], atol=1e-4)
    assert np.allclose(v_j, xj[2], atol=1e-4)


def test_bias_jacobians_match_reintegration():
    imu = _imu(0.0, 1.0)
    pre = _preintegrate(imu, 0.1, 0.6)
    rng = np.random.default_rng(0)
    for _ in range(3):
        dbg = rng.normal(0, 2e-3, 3)
        dba = rng.normal(0, 2e-2, 3)
        exact = _preintegrate(imu, 0.1, 0.6, bg=dbg, ba=dba)
        dR, dv, dp = pre.corrected(dbg, dba)
        zero_R = so3_log(dR.T @ exact.dR)
        # first-order correction: errors are second order in the bias change
        assert np.linalg.norm(zero_R) < 1e-6
        assert np.linalg.norm(dv - exact.dv) < 1e-5
        assert np.linalg.norm(dp - exact.dp) < 1e-5
        # and the uncorrected increments are clearly worse (the test can fail)
        assert np.linalg.norm(pre.dv - exact.dv) > 10 * np.linalg.norm(dv - exact.dv)


def test_bias_jacobians_by_finite_differences():
    imu = _imu(0.0, 1.0)
    pre = _preintegrate(imu, 0.0, 0.8)
    eps = 1e-6
    for k in range(3):
        e = np.zeros(3)
        e[k] = eps
        plus = _preintegrate(imu, 0.0, 0.8, bg=e)
        minus = _preintegrate(imu, 0.0, 0.8, bg=-e)
        dR_num = so3_log(minus.dR.T @ plus.dR) / (2 * eps)
        assert np.allclose(pre.J_R_bg[:, k], dR_num, atol=1e-5)
        assert np.allclose(pre.J_v_bg[:, k], (plus.dv - minus.dv) / (2 * eps), atol=1e-5)
        assert np.allclose(pre.J_p_bg[:, k], (plus.dp - minus.dp) / (2 * eps), atol=1e-5)
        plus = _preintegrate(imu, 0.0, 0.8, ba=e)
        minus = _preintegrate(imu, 0.0, 0.8, ba=-e)
        assert np.allclose(pre.J_v_ba[:, k], (plus.dv - minus.dv) / (2 * eps), atol=1e-6)
        assert np.allclose(pre.J_p_ba[:, k], (plus.dp - minus.dp) / (2 * eps), atol=1e-6)


def _retract(x, d):
    R, p, v, bg, ba = x
    return (R @ so3_exp(d[0:3]), p + d[3:6], v + d[6:9], bg + d[9:12], ba + d[12:15])


def test_factor_jacobians_match_numeric():
    imu = _imu(0.0, 1.0)
    pre = _preintegrate(imu, 0.3, 0.9, bg=np.array([1e-3, -2e-3, 5e-4]), ba=np.array([0.02, 0.0, -0.01]))
    rng = np.random.default_rng(1)
    xi = _retract(_state(0.3), rng.normal(0, 0.05, 15))
    xj = _retract(_state(0.9), rng.normal(0, 0.05, 15))
    r0, Ji, Jj = pre.residual_and_jacobians(xi, xj)
    eps = 1e-6
    for which, J in ((0, Ji), (1, Jj)):
        num = np.zeros((15, 15))
        for k in range(15):
            d = np.zeros(15)
            d[k] = eps
            if which == 0:
                rp, rm = pre.residual(_retract(xi, d), xj), pre.residual(_retract(xi, -d), xj)
            else:
                rp, rm = pre.residual(xi, _retract(xj, d)), pre.residual(xi, _retract(xj, -d))
            num[:, k] = (rp - rm) / (2 * eps)
        assert np.allclose(J, num, atol=1e-5), np.abs(J - num).max()


def test_covariance_matches_monte_carlo():
    """The propagated 9x9 covariance agrees with the spread of noisy re-integrations."""
    rate = 200.0
    imu = _imu(0.0, 0.5, rate=rate)
    pre = _preintegrate(imu, 0.0, 0.5)
    rng = np.random.default_rng(2)
    errs = []
    for _ in range(200):
        noisy = imu.copy()
        noisy[:, 1:4] += rng.normal(0, NOISE.gyro_noise * np.sqrt(rate), (len(imu), 3))
        noisy[:, 4:7] += rng.normal(0, NOISE.accel_noise * np.sqrt(rate), (len(imu), 3))
        # zero-order pieces: one noisy sample per piece, as the covariance model assumes
        dt = np.full(len(imu) - 1, 1.0 / rate)
        p = Preintegration(np.zeros(3), np.zeros(3), NOISE)
        p.integrate(dt, noisy[1:, 1:4], noisy[1:, 4:7])
        q = Preintegration(np.zeros(3), np.zeros(3), NOISE)
        q.integrate(dt, imu[1:, 1:4], imu[1:, 4:7])
        errs.append(np.concatenate([so3_log(q.dR.T @ p.dR), p.dv - q.dv, p.dp - q.dp]))
    emp = np.cov(np.array(errs).T)
    for block in (slice(0, 3), slice(3, 6), slice(6, 9)):
        ratio = np.trace(emp[block, block]) / np.trace(pre.cov[block, block])
        assert 0.7 < ratio < 1.4, ratio


def test_single_vector_so3_maps_equal_scipy():
    # preintegration runs on vio_gym.geometry's single-vector fast paths: they must equal
    # scipy's Rotation (the batched path) everywhere, near 0 and near pi included
    from scipy.spatial.transform import Rotation

    from vio_gym.geometry import right_jacobian_inv_so3

    rng = np.random.default_rng(3)
    phis = [np.zeros(3), np.array([1e-9, 0, 0]), np.array([0.3, -1.2, 0.5]), np.array([0, 0, 3.1]),
            np.array([0, 3.1405, 0])]
    phis += list(rng.normal(0, 1.0, (20, 3)))
    for phi in phis:
        R_ref = Rotation.from_rotvec(phi).as_matrix()
        assert np.allclose(so3_exp(phi), R_ref, atol=1e-12)
        assert np.allclose(so3_exp(so3_log(R_ref)), R_ref, atol=1e-9)
        assert np.allclose(so3_log(R_ref), Rotation.from_matrix(R_ref).as_rotvec(), atol=1e-9)
        assert np.allclose(right_jacobian_inv_so3(phi) @ right_jacobian_so3(phi), np.eye(3), atol=1e-9)
        assert np.allclose(skew(phi), skew(phi[None])[0])
    # right Jacobian against its definition: exp(phi + d) ~ exp(phi) exp(J_r d)
    phi, d = np.array([0.4, -0.7, 1.1]), 1e-6 * np.array([1.0, -2.0, 0.5])
    lhs = so3_exp(phi + d)
    rhs = so3_exp(phi) @ so3_exp(right_jacobian_so3(phi) @ d)
    assert np.allclose(lhs, rhs, atol=1e-11)


def test_merged_equals_direct_integration():
    imu = _imu(0.0, 1.0)
    a = _preintegrate(imu, 0.0, 0.4)
    b = _preintegrate(imu, 0.4, 0.9)
    ab = a.merged(b)
    direct = _preintegrate(imu, 0.0, 0.9)
    assert ab.dt == pytest.approx(direct.dt)
    assert np.allclose(ab.dp, direct.dp, atol=1e-9)
    assert np.allclose(ab.cov, direct.cov, atol=1e-12)


def _sequential(pre: Preintegration, dt: np.ndarray, gyro: np.ndarray, accel: np.ndarray) -> dict:
    """The recursion sample by sample (the textbook form the batched ``integrate`` rewrites
    as running sums): mid-interval attitude for the specific force."""
    dR, dv, dp, cov = pre.dR.copy(), pre.dv.copy(), pre.dp.copy(), pre.cov.copy()
    J_R_bg, J_v_bg, J_v_ba = pre.J_R_bg.copy(), pre.J_v_bg.copy(), pre.J_v_ba.copy()
    J_p_bg, J_p_ba = pre.J_p_bg.copy(), pre.J_p_ba.copy()
    ng2, na2 = pre.noise.gyro_noise**2, pre.noise.accel_noise**2
    for h, w, f in zip(dt, gyro - pre.bg, accel - pre.ba):
        dR_k, Jr = so3_exp(w * h), right_jacobian_so3(w * h)
        half, Jr_half = so3_exp(0.5 * w * h), right_jacobian_so3(0.5 * w * h)
        R_mid = dR @ half
        Ra = R_mid @ skew(f)
        J_mid = half.T @ J_R_bg - Jr_half * (0.5 * h)
        J_p_ba = J_p_ba + J_v_ba * h - 0.5 * R_mid * h * h
        J_p_bg = J_p_bg + J_v_bg * h - 0.5 * Ra @ J_mid * h * h
        J_v_ba = J_v_ba - R_mid * h
        J_v_bg = J_v_bg - Ra @ J_mid * h
        J_R_bg = dR_k.T @ J_R_bg - Jr * h
        A = np.eye(9)
        A[0:3, 0:3], A[3:6, 0:3], A[6:9, 0:3], A[6:9, 3:6] = dR_k.T, -Ra * h, -0.5 * Ra * h * h, np.eye(3) * h
        Bg, Ba = np.zeros((9, 3)), np.zeros((9, 3))
        Bg[0:3], Ba[3:6], Ba[6:9] = Jr * h, R_mid * h, 0.5 * R_mid * h * h
        cov = A @ cov @ A.T + (ng2 / h) * Bg @ Bg.T + (na2 / h) * Ba @ Ba.T
        dp = dp + dv * h + 0.5 * R_mid @ f * h * h
        dv = dv + R_mid @ f * h
        dR = dR @ dR_k
    return {"dR": dR, "dv": dv, "dp": dp, "cov": cov, "J_R_bg": J_R_bg, "J_v_bg": J_v_bg,
            "J_v_ba": J_v_ba, "J_p_bg": J_p_bg, "J_p_ba": J_p_ba}


def test_batched_integration_equals_the_sequential_recursion():
    # integrated in three pieces (as frame by frame), about nonzero biases
    imu = _imu(0.0, 0.5, rate=200.0)
    bg, ba = np.array([0.01, -0.02, 0.005]), np.array([0.1, 0.05, -0.2])
    dt, gyro, accel = imu_segment(imu, 0.0, 0.5)
    pre = Preintegration(bg, ba, NOISE)
    ref = Preintegration(bg, ba, NOISE)
    for part in (slice(0, 7), slice(7, 8), slice(8, None)):
        expected = _sequential(pre, dt[part], gyro[part], accel[part])
        pre.integrate(dt[part], gyro[part], accel[part])
        for name, value in expected.items():
            np.testing.assert_allclose(getattr(pre, name), value, rtol=1e-12, atol=1e-15, err_msg=name)
    ref.integrate(dt, gyro, accel)
    np.testing.assert_allclose(ref.cov, pre.cov, rtol=1e-12, atol=1e-20)
    assert ref.dt == pytest.approx(pre.dt, abs=1e-15)


def test_batched_factor_residuals_equal_one_by_one():
    from vio_gym_adapters.sliding_window.preintegration import batch_residuals_and_jacobians

    imu = _imu(0.0, 1.0, rate=200.0)
    bg = np.array([0.002, -0.001, 0.003])
    pres = [_preintegrate(imu, t, t + 0.25, bg=bg) for t in (0.0, 0.25, 0.5)]
    xi = [_state(t, bg=bg + 1e-3, ba=[0.01, 0.0, -0.02]) for t in (0.0, 0.25, 0.5)]
    xj = [_state(t + 0.25, bg=bg, ba=ZERO3) for t in (0.0, 0.25, 0.5)]
    r, Ji, Jj = batch_residuals_and_jacobians(pres, xi, xj)
    for f, pre in enumerate(pres):
        r1, Ji1, Jj1 = pre.residual_and_jacobians(xi[f], xj[f])
        np.testing.assert_allclose(r[f], r1, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(Ji[f], Ji1, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(Jj[f], Jj1, rtol=1e-10, atol=1e-13)
