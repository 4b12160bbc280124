"""THE mean-state IMU integrator of vio_gym (dead reckoning, estimators and tests use it).

State: orientation ``R_WB`` (body = IMU frame B to world W), position ``p`` = p_WB and
velocity ``v`` (world frame, m/s). IMU rows are ``[t, wx, wy, wz, ax, ay, az]``: angular
rate (rad/s) and specific force (m/s^2) in B. The kinematics integrated are

    dR/dt = R [w - b_g]x,   dv/dt = R (a - b_a) + g_W,   dp/dt = v,

with ``g_W = GRAVITY_W`` (gravity along -z) unless another gravity vector is given.

Between two samples the measured signal is reconstructed by a cubic through the four
nearest samples (a chord-linear segment where a neighbour is missing, at the ends of the
rows given), and each interval is integrated with a 4th-order scheme that stays exactly on
SO(3): the rotation over half and whole intervals is a 4th-order Magnus (commutator-free)
step built from the interpolated rates, and velocity and position are integrated by
Simpson's rule over ``R(t) a(t)``. ``method="midpoint"`` and ``method="euler"`` give the
cheap classic schemes (what most estimators run per sample), for comparison.

Example:
    >>> import numpy as np
    >>> from vio_gym.imu import ImuState, integrate
    >>> rows = np.array([[0.0, 0, 0, 0, 0, 0, 9.81], [1.0, 0, 0, 0, 0, 0, 9.81]])
    >>> s = integrate(ImuState(t=0.0, R=np.eye(3), p=np.zeros(3), v=np.zeros(3)), rows)
    >>> bool(np.allclose(s.p, 0.0)), s.t
    (True, 1.0)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vio_gym.errors import VioGymError
from vio_gym.geometry import GRAVITY_W, make_T, so3_exp
from vio_gym.trajectory import Trajectory

METHODS = ("rk4", "midpoint", "euler")


@dataclass(frozen=True, eq=False)
class ImuState:
    """Mean IMU state at time ``t``: ``R`` = R_WB (3x3), ``p`` = p_WB (3,), ``v`` (3,) in W."""

    t: float
    R: np.ndarray
    p: np.ndarray
    v: np.ndarray

    @property
    def T(self) -> np.ndarray:
        """Pose T_W_B (4x4)."""
        return make_T(self.R, self.p)

    @classmethod
    def from_pose(cls, t: float, T_W_B: np.ndarray, v: np.ndarray) -> ImuState:
        T_W_B = np.asarray(T_W_B, dtype=np.float64)
        return cls(float(t), T_W_B[:3, :3].copy(), T_W_B[:3, 3].copy(), np.asarray(v, float).copy())


def _check_rows(imu: np.ndarray) -> np.ndarray:
    imu = np.asarray(imu, dtype=np.float64)
    if imu.ndim != 2 or imu.shape[1] != 7:
        raise VioGymError(f"IMU rows must be (N,7) [t, w, a], got shape {imu.shape}", field="imu")
    if not np.all(np.isfinite(imu)):
        raise VioGymError("IMU rows contain NaN or inf", field="imu")
    if imu.shape[0] > 1 and not np.all(np.diff(imu[:, 0]) > 0):
        raise VioGymError("IMU timestamps must increase strictly", field="imu")
    return imu


def _interp_weights(x: np.ndarray, has_prev: np.ndarray, has_next: np.ndarray):
    """Weights of samples k-1, k, k+1, k+2 for a value at fraction x of interval k.

    Catmull-Rom-like cubic (Lagrange on uniform-ish samples) where both neighbours exist,
    otherwise quadratic on the available side, otherwise linear.
    """
    x = np.asarray(x, dtype=np.float64)
    full = has_prev & has_next
    w = np.zeros(has_prev.shape + (4,))
    # cubic Lagrange through nodes -1, 0, 1, 2 at x
    lag = np.array(
        [
            -x * (x - 1) * (x - 2) / 6.0,
            (x + 1) * (x - 1) * (x - 2) / 2.0,
            -(x + 1) * x * (x - 2) / 2.0,
            (x + 1) * x * (x - 1) / 6.0,
        ]
    )
    # quadratic through 0, 1, 2 (no previous sample)
    qn = np.array([0.0, (x - 1) * (x - 2) / 2.0, -x * (x - 2), x * (x - 1) / 2.0])
    # quadratic through -1, 0, 1 (no next sample)
    qp = np.array([x * (x - 1) / 2.0, -(x + 1) * (x - 1), (x + 1) * x / 2.0, 0.0])
    lin = np.array([0.0, 1.0 - x, x, 0.0])
    w[full] = lag
    w[~has_prev & has_next] = qn
    w[has_prev & ~has_next] = qp
    w[~has_prev & ~has_next] = lin
    return w


def _signal_at(sig: np.ndarray, x: float, has_prev, has_next) -> np.ndarray:
    """Interpolated signal (K,3) inside each of the K intervals at fraction x.

    ``sig`` is the padded (K+3, 3) array: rows i..i+3 are samples k-1..k+2 of interval i.
    """
    w = _interp_weights(x, has_prev, has_next)  # (K,4)
    K = w.shape[0]
    return (
        w[:, 0:1] * sig[0:K]
        + w[:, 1:2] * sig[1 : K + 1]
        + w[:, 2:3] * sig[2 : K + 2]
        + w[:, 3:4] * sig[3 : K + 3]
    )


def integrate_states(
    state: ImuState,
    imu: np.ndarray,
    *,
    gravity: np.ndarray = GRAVITY_W,
    bias_gyro: np.ndarray | None = None,
    bias_accel: np.ndarray | None = None,
    method: str = "rk4",
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Integrate from ``state`` through all IMU rows; return the state at every row.

    The first row must be at ``state.t`` (or later: the gap up to it is integrated with the
    first sample held constant). Returns ``(t (N,), R (N,3,3), p (N,3), v (N,3))`` with the
    state at each row's time (row 0 at max(state.t, t0)).

    Integrating frame by frame: start each chunk with a row at the state's time (the last
    row of the previous chunk, or one interpolated there) -- or call :func:`integrate` with
    the whole stream and ``t_end``, which interpolates rows at both ends for you.
    """
    if method not in METHODS:
        raise VioGymError(f"unknown integration method {method!r}; expected one of {METHODS}", field="method")
    imu = _check_rows(imu)
    if imu.shape[0] == 0:
        return (np.array([state.t]), state.R[None].copy(), state.p[None].copy(), state.v[None].copy())
    g = np.asarray(gravity, dtype=np.float64)
    bg = np.zeros(3) if bias_gyro is None else np.asarray(bias_gyro, dtype=np.float64)
    ba = np.zeros(3) if bias_accel is None else np.asarray(bias_accel, dtype=np.float64)
    if imu[0, 0] < state.t - 1e-12:
        raise VioGymError(
            f"first IMU row at t={imu[0, 0]:.9f} precedes the state at t={state.t:.9f}", field="imu"
        )
    R = np.array(state.R, dtype=np.float64)
    p = np.array(state.p, dtype=np.float64)
    v = np.array(state.v, dtype=np.float64)
    if imu[0, 0] > state.t:  # hold the first sample over the leading gap
        imu = np.vstack([np.concatenate([[state.t], imu[0, 1:]]), imu])
        lead = 1
    else:
        lead = 0
    t = imu[:, 0]
    w = imu[:, 1:4] - bg
    a = imu[:, 4:7] - ba
    n = t.shape[0]
    K = n - 1
    Rs = np.empty((n, 3, 3))
    ps = np.empty((n, 3))
    vs = np.empty((n, 3))
    Rs[0], ps[0], vs[0] = R, p, v
    if K == 0:
        return t[lead:].copy(), Rs[lead:], ps[lead:], vs[lead:]
    h = np.diff(t)

    if method == "rk4":
        # Local rotation increments are independent of the state: compute them vectorised.
        ratio_prev = np.ones(K, dtype=bool)
        ratio_prev[0] = False
        ratio_next = np.ones(K, dtype=bool)
        ratio_next[-1] = False
        # Only use a neighbour if its spacing is close to the interval's (uniform-ish rate).
        hp = np.concatenate([[np.nan], h[:-1]])
        hn = np.concatenate([h[1:], [np.nan]])
        has_prev = ratio_prev & (np.abs(hp - h) <= 0.25 * h)
        has_next = ratio_next & (np.abs(hn - h) <= 0.25 * h)
        wpad = np.vstack([w[:1], w, w[-1:]])
        apad = np.vstack([a[:1], a, a[-1:]])
        wq1 = _signal_at(wpad, 0.25, has_prev, has_next)
        wm = _signal_at(wpad, 0.5, has_prev, has_next)
        wq3 = _signal_at(wpad, 0.75, has_prev, has_next)
        am = _signal_at(apad, 0.5, has_prev, has_next)
        w0, w1 = w[:-1], w[1:]
        hh = h[:, None]
        # Half and full interval rotation vectors (4th-order Magnus with a Simpson quadrature
        # of the rate and the leading commutator term).
        om_half = hh / 12.0 * (w0 + 4.0 * wq1 + wm) + (hh / 2.0) ** 2 / 12.0 * np.cross(w0, wm)
        om_half2 = hh / 12.0 * (wm + 4.0 * wq3 + w1) + (hh / 2.0) ** 2 / 12.0 * np.cross(wm, w1)
        dR_half = so3_exp(om_half)
        dR_half2 = so3_exp(om_half2)
        a0, a1 = a[:-1], a[1:]
        for k in range(K):
            hk = h[k]
            Rm = R @ dR_half[k]
            R1 = Rm @ dR_half2[k]
            f0 = R @ a0[k]
            fm = Rm @ am[k]
            f1 = R1 @ a1[k]
            dv = hk / 6.0 * (f0 + 4.0 * fm + f1)
            dp = hk * hk / 6.0 * (f0 + 2.0 * fm)
            p = p + v * hk + 0.5 * g * hk * hk + dp
            v = v + g * hk + dv
            R = R1
            Rs[k + 1], ps[k + 1], vs[k + 1] = R, p, v
    else:
        if method == "midpoint":
            om = 0.5 * (w[:-1] + w[1:]) * h[:, None]
        else:
            om = w[:-1] * h[:, None]
        dR = so3_exp(om)
        for k in range(K):
            hk = h[k]
            if method == "midpoint":
                R1 = R @ dR[k]
                acc = 0.5 * (R @ a[k] + R1 @ a[k + 1]) + g
            else:
                R1 = R @ dR[k]
                acc = R @ a[k] + g
            p = p + v * hk + 0.5 * acc * hk * hk
            v = v + acc * hk
            R = R1
            Rs[k + 1], ps[k + 1], vs[k + 1] = R, p, v
    return t[lead:].copy(), Rs[lead:], ps[lead:], vs[lead:]


def integrate(
    state: ImuState,
    imu: np.ndarray,
    *,
    t_end: float | None = None,
    gravity: np.ndarray = GRAVITY_W,
    bias_gyro: np.ndarray | None = None,
    bias_accel: np.ndarray | None = None,
    method: str = "rk4",
) -> ImuState:
    """Integrate from ``state`` through the IMU rows, to ``t_end`` (default: the last row).

    Samples at ``state.t`` and ``t_end`` are interpolated linearly from the rows around
    them when no row falls exactly there; if ``t_end`` lies past the last row, the last
    sample is held constant up to it.
    """
    imu = _check_rows(imu)
    if t_end is None:
        if imu.shape[0] == 0:
            return state
        t_end = float(imu[-1, 0])
    if t_end < state.t:
        raise VioGymError(f"t_end={t_end} precedes the state time {state.t}", field="t_end")
    sel = imu[(imu[:, 0] > state.t) & (imu[:, 0] <= t_end)]
    # rows at or before the start: the latest one (or the first row) sets the start sample
    before = imu[imu[:, 0] <= state.t]
    rows = [sel]
    if before.shape[0] and before[-1, 0] == state.t:
        rows.insert(0, before[-1:])
    elif before.shape[0]:
        # interpolate a sample at state.t between the last row before and the next one
        after = imu[imu[:, 0] > state.t]
        if after.shape[0]:
            x = (state.t - before[-1, 0]) / (after[0, 0] - before[-1, 0])
            row = before[-1] + x * (after[0] - before[-1])
        else:
            row = before[-1].copy()
        row[0] = state.t
        rows.insert(0, row[None])
    if sel.shape[0] and sel[-1, 0] < t_end:
        after = imu[imu[:, 0] > t_end]
        if after.shape[0]:
            x = (t_end - sel[-1, 0]) / (after[0, 0] - sel[-1, 0])
            row = sel[-1] + x * (after[0] - sel[-1])
        else:
            row = sel[-1].copy()
        row[0] = t_end
        rows.append(row[None])
    elif not sel.shape[0] and t_end > state.t:
        src = rows[0][0] if rows and rows[0].shape[0] else (imu[0] if imu.shape[0] else None)
        if src is None:
            raise VioGymError("no IMU rows to integrate", field="imu")
        row = src.copy()
        row[0] = t_end
        rows.append(row[None])
    chunk = np.vstack([r for r in rows if r.shape[0]]) if any(r.shape[0] for r in rows) else imu[:0]
    t, R, p, v = integrate_states(
        state, chunk, gravity=gravity, bias_gyro=bias_gyro, bias_accel=bias_accel, method=method
    )
    return ImuState(float(t[-1]), R[-1], p[-1], v[-1])


def dead_reckon(
    state: ImuState,
    imu: np.ndarray,
    *,
    gravity: np.ndarray = GRAVITY_W,
    bias_gyro: np.ndarray | None = None,
    bias_accel: np.ndarray | None = None,
    method: str = "rk4",
) -> Trajectory:
    """The body trajectory T_W_B obtained by integrating all rows from ``state``."""
    t, R, p, _ = integrate_states(
        state, imu, gravity=gravity, bias_gyro=bias_gyro, bias_accel=bias_accel, method=method
    )
    return Trajectory(t, make_T(R, p))
