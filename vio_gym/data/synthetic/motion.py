"""Legged-robot motion through the drift, and the IMU it measures, derived analytically.

The body pose is defined by six quintic splines of time (knots every 10 ms): position
``x, y, z`` and ZYX Euler angles ``yaw, pitch, roll`` (``R_WB = Rz(yaw) Ry(pitch) Rx(roll)``).
The splines *are* the ground truth, so their exact derivatives give the IMU: angular rate
in the body frame from the Euler-angle rates, and specific force ``R_WB^T (a_W - g_W)``.

What the splines follow: the drift's centreline, smoothed at the bends, with a slow
lateral offset; a walking speed in ``[speed_min, speed_max]`` varying smoothly; a gait
whose frequency grows with speed (``gait_freq_min`` at the slowest, ``gait_freq_max`` at
the fastest) producing a vertical bob at the gait frequency, and a lateral sway and roll
at half of it (once per stride), pitch at the gait frequency, and a small yaw wobble.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline
from scipy.ndimage import gaussian_filter1d

from vio_gym.data.synthetic.presets import SynthParams
from vio_gym.data.synthetic.tunnel import Tunnel
from vio_gym.geometry import GRAVITY_W, make_T

_KNOT_DT = 0.01


def _smooth_noise(rng: np.random.Generator, x: np.ndarray, periods: tuple[float, float], n: int = 4) -> np.ndarray:
    """Smooth zero-mean signal in [-1, 1]: a sum of ``n`` sinusoids with random periods."""
    p = rng.uniform(periods[0], periods[1], size=n)
    ph = rng.uniform(0.0, 2.0 * np.pi, size=n)
    c = rng.uniform(0.5, 1.0, size=n)
    out = np.zeros_like(x)
    for k in range(n):
        out += c[k] * np.sin(2.0 * np.pi * x / p[k] + ph[k])
    return out / c.sum()


def _euler_matrix(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    R = np.empty(yaw.shape + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


@dataclass(frozen=True, eq=False)
class Motion:
    """The body trajectory as splines of time; evaluate with :meth:`pose`, :meth:`imu`."""

    pos: tuple[BSpline, BSpline, BSpline]
    euler: tuple[BSpline, BSpline, BSpline]  # yaw, pitch, roll
    t_end: float

    def _eval(self, t: np.ndarray, nu: int):
        t = np.asarray(t, dtype=np.float64)
        p = np.stack([s(t, nu) for s in self.pos], axis=-1)
        e = [s(t, nu) for s in self.euler]
        return p, e

    def rotation(self, t: np.ndarray) -> np.ndarray:
        (yaw, pitch, roll) = self._eval(t, 0)[1]
        return _euler_matrix(yaw, pitch, roll)

    def pose(self, t: np.ndarray) -> np.ndarray:
        """T_W_B at times ``t`` ((N,4,4), or (4,4) for a scalar)."""
        p, (yaw, pitch, roll) = self._eval(t, 0)
        return make_T(_euler_matrix(yaw, pitch, roll), p)

    def velocity(self, t: np.ndarray) -> np.ndarray:
        """World-frame velocity of the body origin (m/s)."""
        return self._eval(t, 1)[0]

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        return self._eval(t, 2)[0]

    def angular_velocity(self, t: np.ndarray) -> np.ndarray:
        """Body-frame angular rate (rad/s) from the ZYX Euler-angle rates."""
        _, (_, pitch, roll) = self._eval(t, 0)
        _, (dyaw, dpitch, droll) = self._eval(t, 1)
        cp, sp = np.cos(pitch), np.sin(pitch)
        cr, sr = np.cos(roll), np.sin(roll)
        wx = droll - dyaw * sp
        wy = dpitch * cr + dyaw * cp * sr
        wz = -dpitch * sr + dyaw * cp * cr
        return np.stack([wx, wy, wz], axis=-1)

    def imu(self, t: np.ndarray, gravity: np.ndarray = GRAVITY_W) -> np.ndarray:
        """Exact (noise-free, bias-free) IMU rows ``[t, w, a]`` at times ``t``."""
        t = np.asarray(t, dtype=np.float64)
        R = self.rotation(t)
        f_W = self.acceleration(t) - np.asarray(gravity)
        f_B = np.einsum("nji,nj->ni", R, f_W)
        return np.column_stack([t, self.angular_velocity(t), f_B])


def generate_motion(params: SynthParams, tunnel: Tunnel, rng: np.random.Generator,
                    horizon: float, s_start: float) -> Motion:
    """Body motion over ``[0, horizon]`` starting ``s_start`` m into the drift."""
    p = params
    t_end = horizon + 2.0
    tk = np.arange(0.0, t_end + 3 * _KNOT_DT, _KNOT_DT)
    # dense time grid for integrals (speed -> arc length, frequency -> gait phase)
    fine = 10
    tf = np.arange(0.0, tk[-1] + 1e-9, _KNOT_DT / fine)
    v_mid = 0.5 * (p.speed_min + p.speed_max)
    v_amp = 0.5 * (p.speed_max - p.speed_min)
    speed = v_mid + v_amp * _smooth_noise(rng, tf, (6.0, 25.0))
    walk = np.ones_like(tf)
    if p.standstill > 0:
        x = np.clip((tf - p.standstill) / 1.5, 0.0, 1.0)
        walk = x * x * x * (10 - 15 * x + 6 * x * x)  # smootherstep
    speed = speed * walk
    dtf = tf[1] - tf[0]
    s = s_start + np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * dtf)])
    freq = p.gait_freq_min + (p.gait_freq_max - p.gait_freq_min) * np.clip(
        (speed - p.speed_min) / max(p.speed_max - p.speed_min, 1e-9), 0.0, 1.0)
    phase = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.concatenate(
        [[0.0], np.cumsum(0.5 * (freq[1:] + freq[:-1]) * dtf)])
    # path: smoothed centreline + lateral offset, as smooth functions of arc length
    ds = 0.05
    sc, xy = tunnel.centerline(ds)
    sigma = 1.6 / ds
    xs = gaussian_filter1d(xy[:, 0], sigma, mode="nearest")
    ys = gaussian_filter1d(xy[:, 1], sigma, mode="nearest")
    hx = np.gradient(xs, ds)
    hy = np.gradient(ys, ds)
    head = np.unwrap(np.arctan2(hy, hx))
    off = p.lateral_offset * _smooth_noise(rng, sc, (12.0, 40.0), n=3)
    px_s = xs - np.sin(head) * off
    py_s = ys + np.cos(head) * off
    sp_x = make_interp_spline(sc, px_s, k=5)
    sp_y = make_interp_spline(sc, py_s, k=5)
    sp_h = make_interp_spline(sc, gaussian_filter1d(head, 0.4 / ds, mode="nearest"), k=5)
    sel = slice(None, None, fine)
    s_k = s[sel][: len(tk)]
    ph_k = phase[sel][: len(tk)]
    walk_k = np.clip(speed[sel][: len(tk)] / max(p.speed_min, 1e-9), 0.0, 1.0)
    heading = sp_h(s_k)
    sway = p.sway_amplitude * walk_k * np.sin(0.5 * ph_k + 0.7)
    x = sp_x(s_k) - np.sin(heading) * sway
    y = sp_y(s_k) + np.cos(heading) * sway
    z = p.body_height + p.bob_amplitude * walk_k * np.sin(ph_k)
    deg = np.pi / 180.0
    yaw = heading + p.yaw_amplitude_deg * deg * walk_k * np.sin(0.5 * ph_k + 2.1)
    pitch = p.pitch_amplitude_deg * deg * walk_k * np.sin(ph_k + 1.1) \
        + 0.6 * deg * walk_k * _smooth_noise(rng, tk, (4.0, 12.0), n=2)
    roll = p.roll_amplitude_deg * deg * walk_k * np.sin(0.5 * ph_k + 0.4) \
        + 0.5 * deg * walk_k * _smooth_noise(rng, tk, (4.0, 12.0), n=2)
    pos = tuple(make_interp_spline(tk, c, k=5) for c in (x, y, z))
    euler = tuple(make_interp_spline(tk, c, k=5) for c in (yaw, pitch, roll))
    return Motion(pos, euler, float(t_end))  # type: ignore[arg-type]
