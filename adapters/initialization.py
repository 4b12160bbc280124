"""Visual-inertial initialisation shared by the reference estimators.

From the first second or so of data the initialiser finds the gravity direction, the gyro
bias and the velocity of the body, in a world frame W whose z axis is up (gravity
``GRAVITY_W`` along -z), whose origin is the body position at the first frame of the
window and whose yaw is that of the first body frame (yaw is unobservable).

Two ways, tried in this order on every frame:

- **static**: over the last ``window`` seconds the IMU is still (accelerometer and gyro
  spread below thresholds) and the image is still (median feature motion below
  ``static_max_flow`` px): gravity is the mean specific force, the gyro bias its mean
  rate, the velocity zero. (OpenVINS ``StaticInitializer``.)
- **moving** (stereo): linear visual-inertial alignment with the gyro rotations
  (Kaiser, Martinelli et al. 2017, the closed form behind OpenVINS's dynamic
  initialiser): camera centres are linear in the velocity and gravity of the first body
  frame given the integrals of :mod:`vio_gym.imu`; every feature seen in three or more
  frames (and at least once by both cameras, whose known baseline sets the metric scale)
  adds the ray constraint ``[b]x (L - c_k) = 0``; landmarks are eliminated by Schur
  complement and the 6x6 system solved; then ``|g|`` is fixed to ``GRAVITY_MAGNITUDE``.
  Gyro and accelerometer biases start at zero (the filter estimates them). A window whose
  free gravity norm is off by more than ``max_gravity_error`` is refused and the
  initialiser tries again one frame later.

All calibration values (``T_B_C``, ``T_C0_C1``, ``time_offset``) come from the
Calibration given, so belief perturbations reach the initialisation too.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from vio_gym.calibration import Calibration
from vio_gym.geometry import GRAVITY_MAGNITUDE, GRAVITY_W, make_T, skew, so3_exp
from vio_gym.imu import ImuState, integrate_states


@dataclass(frozen=True)
class InitializerConfig:
    """Initialiser settings.

    Args:
        window: seconds of data used [s].
        static_accel_std: max spread (norm of per-axis std) of the specific force for a
            standstill [m/s^2].
        static_gyro_std: max spread of the angular rate for a standstill [rad/s].
        static_max_flow: max median feature motion over the window for a standstill [px].
        min_frames: frames needed in the window for a moving initialisation.
        min_points: features (seen in >= 3 frames, once in stereo) needed.
        max_gravity_error: max relative error of the unconstrained gravity norm.
        refine_iterations: Gauss-Newton steps on the reprojection error after the
            linear solution.
        moving: allow the moving initialisation (else wait for a standstill).
    """

    window: float = 1.0
    static_accel_std: float = 0.15
    static_gyro_std: float = 0.02
    static_max_flow: float = 0.5
    min_frames: int = 10
    min_points: int = 15
    max_gravity_error: float = 0.05
    refine_iterations: int = 3
    moving: bool = True


@dataclass(frozen=True, eq=False)
class InitialState:
    """The body state at frame time ``t`` (camera clock) in the initialiser's world frame."""

    t: float
    R_W_B: np.ndarray
    p_W_B: np.ndarray
    v_W_B: np.ndarray
    bias_gyro: np.ndarray
    bias_accel: np.ndarray
    static: bool

    @property
    def T_W_B(self) -> np.ndarray:
        return make_T(self.R_W_B, self.p_W_B)


def gravity_aligned_rotation(g_B: np.ndarray) -> np.ndarray:
    """The rotation R_W_B of least angle that maps the gravity seen in B onto GRAVITY_W."""
    a = np.asarray(g_B, float) / np.linalg.norm(g_B)
    b = GRAVITY_W / GRAVITY_MAGNITUDE
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.dot(a, b))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    return so3_exp(axis / s * np.arctan2(s, c))


class Initializer:
    """Collects IMU rows and tracked frames until it can initialise (see module docstring)."""

    def __init__(self, calibration: Calibration, config: InitializerConfig | None = None) -> None:
        self.calibration = calibration
        self.config = config or InitializerConfig()
        self._T_B_C0 = np.array(calibration.cameras[0].T_B_C)
        self._T_C0_C1 = np.array(calibration.T_C0_C1) if calibration.stereo else None
        self._offset = float(calibration.time_offset)
        self._imu: list[np.ndarray] = []
        self._frames: deque = deque()

    def reset(self) -> None:
        self._imu.clear()
        self._frames.clear()

    def add_imu(self, rows: np.ndarray) -> None:
        rows = np.asarray(rows, dtype=np.float64)
        if rows.size:
            self._imu.append(rows.copy())

    def _imu_rows(self) -> np.ndarray:
        if not self._imu:
            return np.zeros((0, 7))
        rows = np.vstack(self._imu)
        self._imu = [rows]
        return rows

    def add_frame(self, t: float, features) -> InitialState | None:
        """Add a tracked frame at camera time ``t``; returns a state once initialised."""
        c = self.config
        self._frames.append((float(t), features))
        while self._frames and self._frames[0][0] < t - c.window - 1e-6:
            self._frames.popleft()
        imu = self._imu_rows()
        # drop IMU rows older than the window (keep a little margin for interpolation)
        keep = imu[:, 0] > t + self._offset - c.window - 0.5
        self._imu = [imu[keep]]
        imu = imu[keep]
        if len(self._frames) < 2 or self._frames[-1][0] - self._frames[0][0] < c.window - 1e-3:
            return None
        t0 = self._frames[0][0] + self._offset
        win = imu[(imu[:, 0] >= t0 - 1e-9) & (imu[:, 0] <= t + self._offset + 1e-9)]
        if win.shape[0] < 10:
            return None
        state = self._try_static(t, win)
        if state is None and c.moving:
            state = self._try_moving(t, imu)
        return state

    # -- standstill ------------------------------------------------------------------
    def _image_still(self) -> bool:
        (_, first), (_, last) = self._frames[0], self._frames[-1]
        if first is None or last is None or len(first) == 0 or len(last) == 0:
            return True  # nothing to contradict the IMU
        _, i0, i1 = np.intersect1d(first.ids, last.ids, return_indices=True)
        if len(i0) < 5:
            return False
        flow = np.linalg.norm(last.uv0[i1] - first.uv0[i0], axis=1)
        return bool(np.median(flow) < self.config.static_max_flow)

    def _try_static(self, t: float, win: np.ndarray) -> InitialState | None:
        c = self.config
        gyro, acc = win[:, 1:4], win[:, 4:7]
        if np.linalg.norm(acc.std(axis=0)) > c.static_accel_std:
            return None
        if np.linalg.norm(gyro.std(axis=0)) > c.static_gyro_std:
            return None
        if not self._image_still():
            return None
        # at rest the accelerometer measures -g in B: f = R_W_B^T (0 - g_W)
        R_W_B = gravity_aligned_rotation(-acc.mean(axis=0))
        return InitialState(
            t=t, R_W_B=R_W_B, p_W_B=np.zeros(3), v_W_B=np.zeros(3),
            bias_gyro=gyro.mean(axis=0), bias_accel=np.zeros(3), static=True,
        )

    # -- moving, stereo ----------------------------------------------------------------
    def _try_moving(self, t: float, imu: np.ndarray) -> InitialState | None:
        """Linear visual-inertial alignment with known rotations (Kaiser et al. 2017).

        With the gyro-integrated rotations ``R_k`` (first body frame B0) and the integrals
        ``alpha_k`` of the rotated specific force, the camera centres are linear in the
        unknown velocity ``v0`` and gravity ``g0``: ``c_k = v0 dt + g0 dt^2/2 + alpha_k +
        R_k p_BC``. A landmark ``L`` seen along the unit bearing ``b`` satisfies
        ``[b]x (L - c_k) = 0``; stereo bearings (known baseline) fix the scale. Landmarks
        are eliminated per feature (Schur complement) and the 6x6 system is solved.
        """
        c = self.config
        frames = list(self._frames)
        if len(frames) < c.min_frames:
            return None
        tk = np.array([f[0] for f in frames]) + self._offset
        rows = imu[(imu[:, 0] > tk[0] + 1e-9) & (imu[:, 0] < tk[-1] - 1e-9)]
        if rows.shape[0] < 5:
            return None
        chunk = np.vstack([_row_at(imu, tk[0]), rows, _row_at(imu, tk[-1])])
        start = ImuState(tk[0], np.eye(3), np.zeros(3), np.zeros(3))
        ts, Rs, ps, vs = integrate_states(start, chunk, gravity=np.zeros(3))
        idx = np.clip(np.searchsorted(ts, tk - 1e-9), 0, len(ts) - 1)
        R_k, alpha_k = Rs[idx], ps[idx]
        dt = tk - tk[0]
        cams = [(np.array(cam.T_B_C[:3, :3]), np.array(cam.T_B_C[:3, 3]))
                for cam in self.calibration.cameras[:2]]
        # observations per feature id: (frame k, camera, xy)
        obs: dict[int, list[tuple[int, int, np.ndarray]]] = {}
        for k, (_, f) in enumerate(frames):
            if f is None:
                continue
            for j, fid in enumerate(f.ids.tolist()):
                lst = obs.setdefault(fid, [])
                lst.append((k, 0, f.xy0[j]))
                if f.stereo[j]:
                    lst.append((k, 1, f.xy1[j]))
        tracks = [lst for lst in obs.values()
                  if len({o[0] for o in lst}) >= 3 and any(o[1] == 1 for o in lst)]
        if len(tracks) < c.min_points:
            return None
        # per track: camera rotation M = (R_k R_BC)^T, offset R_k p_BC, dt, measurement
        prepared = []
        for lst in tracks:
            k = np.array([o[0] for o in lst])
            cam = np.array([o[1] for o in lst])
            z = np.array([o[2] for o in lst])
            R_WC = np.einsum("kij,kjl->kil", R_k[k], np.array([cams[q][0] for q in cam]))
            off = alpha_k[k] + np.einsum("kij,kj->ki", R_k[k], np.array([cams[q][1] for q in cam]))
            prepared.append((R_WC, off, dt[k], z))
        # 1) linear: [b]x (L - c_k) = 0, landmarks eliminated
        out = self._solve_alignment(prepared, None)
        if out is None:
            return None
        sol, S, sv = out
        # 2) Gauss-Newton on the reprojection error: the linear form weights rays by depth
        #    and is biased by bearing noise (errors in variables)
        for _ in range(c.refine_iterations):
            out = self._solve_alignment(prepared, sol)
            if out is None:
                return None
            sol, S, sv = out
        g0 = sol[3:]
        if abs(np.linalg.norm(g0) / GRAVITY_MAGNITUDE - 1.0) > c.max_gravity_error:
            self._frames.popleft()
            return None
        g0 = g0 / np.linalg.norm(g0) * GRAVITY_MAGNITUDE
        v0 = np.linalg.solve(S[:3, :3], sv[:3] - S[:3, 3:] @ g0)
        R_W_B0 = gravity_aligned_rotation(g0)
        v_end = v0 + g0 * dt[-1] + vs[-1]
        p_end = v0 * dt[-1] + 0.5 * g0 * dt[-1] ** 2 + ps[-1]
        return InitialState(
            t=t, R_W_B=_orthonormal(R_W_B0 @ Rs[-1]), p_W_B=R_W_B0 @ p_end, v_W_B=R_W_B0 @ v_end,
            bias_gyro=np.zeros(3), bias_accel=np.zeros(3), static=False,
        )


    @staticmethod
    def _solve_alignment(prepared, theta):
        """One solve for theta = (v0, g0) with the landmarks eliminated (Schur complement);
        returns ``(theta, S, sv)`` with ``S theta = sv`` the reduced normal equations.

        ``theta`` None: the linear ray-constraint system. Else one Gauss-Newton step of the
        normalised reprojection error around ``theta`` (landmarks re-triangulated first).
        """
        S = np.zeros((6, 6))
        sv = np.zeros(6)
        used = 0
        for R_WC, off, d, z in prepared:
            D = np.zeros((len(d), 3, 6))
            D[:, :, :3] = np.eye(3) * d[:, None, None]
            D[:, :, 3:] = np.eye(3) * 0.5 * (d**2)[:, None, None]
            b = np.einsum("kij,kj->ki", R_WC, np.column_stack([z, np.ones(len(z))]))
            Bx = skew(b / np.linalg.norm(b, axis=1, keepdims=True))
            A = Bx.reshape(-1, 3)
            B = -(Bx @ D).reshape(-1, 6)
            y = np.einsum("kij,kj->ki", Bx, off).reshape(-1)
            AtA = A.T @ A
            if np.linalg.cond(AtA) > 1e8:
                continue
            if theta is not None:
                # landmark from the rays at the current theta, then linearise the projection
                L = np.linalg.solve(AtA, A.T @ (y - B @ theta))
                c_k = off + np.einsum("kij,j->ki", D, theta)
                P = np.einsum("kji,kj->ki", R_WC, L - c_k)  # in each camera
                if np.any(P[:, 2] < 0.1):
                    continue
                Zc = P[:, 2]
                Jpi = np.zeros((len(d), 2, 3))
                Jpi[:, 0, 0] = Jpi[:, 1, 1] = 1.0 / Zc
                Jpi[:, 0, 2] = -P[:, 0] / Zc**2
                Jpi[:, 1, 2] = -P[:, 1] / Zc**2
                JL = Jpi @ np.swapaxes(R_WC, 1, 2)  # d e / d L
                A = JL.reshape(-1, 3)
                B = -(JL @ D).reshape(-1, 6)
                e = (P[:, :2] / Zc[:, None] - z).reshape(-1)
                # solve for the update: A dL + B dtheta = -e; return theta + dtheta
                # (written so that S theta_new = sv, theta_new = theta + dtheta)
                y = -e + B @ theta
                AtA = A.T @ A
                if np.linalg.cond(AtA) > 1e10:
                    continue
                W = np.linalg.solve(AtA, A.T)
                S += B.T @ B - B.T @ A @ (W @ B)
                sv += B.T @ y - B.T @ A @ (W @ y)
            else:
                W = np.linalg.solve(AtA, A.T)
                S += B.T @ B - B.T @ A @ (W @ B)
                sv += B.T @ y - B.T @ A @ (W @ y)
            used += 1
        if used < 6:
            return None
        try:
            return np.linalg.solve(S, sv), S, sv
        except np.linalg.LinAlgError:
            return None


def _row_at(imu: np.ndarray, t: float) -> np.ndarray:
    """An IMU row at time ``t`` by linear interpolation (held at the ends)."""
    row = np.array([t] + [np.interp(t, imu[:, 0], imu[:, j]) for j in range(1, 7)])
    return row[None]


def _orthonormal(R: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(R)
    return u @ vt
