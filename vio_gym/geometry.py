"""Rigid-body geometry: the one place for pose, rotation and quaternion conventions.

Conventions (fixed project-wide):
- ``T_a_b`` is a 4x4 float64 matrix mapping points from frame b to frame a
  (``x_a = T_a_b @ x_b``).
- Quaternions are in scipy / TUM order ``qx qy qz qw``.
- The world frame W has gravity along -z.

Batches of quaternions -> matrices, matrices -> quaternions and rotation logs/angles are
computed here in numpy with scipy's own formulas and order of operations (bit-identical
to ``scipy.spatial.transform.Rotation``, tested), so reading and scoring a trajectory
never imports scipy (``import scipy.spatial`` costs more than all of ``vio-gym eval``);
scipy is imported only where it is still used (batches of ``so3_exp``, edge cases).
"""

from __future__ import annotations

import math
import sys

import numpy as np

#: Gravity magnitude used everywhere (m/s^2), the value of EuRoC, OpenVINS and ORB-SLAM3.
GRAVITY_MAGNITUDE = 9.81
#: Gravity vector in the world frame W (m/s^2).
GRAVITY_W = np.array([0.0, 0.0, -GRAVITY_MAGNITUDE])


def _Rotation():
    from scipy.spatial.transform import Rotation

    return Rotation


def _is_scipy_rotation(R) -> bool:
    transform = sys.modules.get("scipy.spatial.transform")  # not imported: R is none
    return transform is not None and isinstance(R, transform.Rotation)


def _norm_rows(q: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis, summed left to right (scipy's normalisation)."""
    acc = q[..., 0] * q[..., 0]
    for k in range(1, q.shape[-1]):
        acc = acc + q[..., k] * q[..., k]
    return np.sqrt(acc)


def _matrices_of_quats(q: np.ndarray) -> np.ndarray:
    """``Rotation.from_quat(q).as_matrix()`` for finite, non-zero ``qx qy qz qw`` (..., 4)."""
    q = q / _norm_rows(q)[..., None]
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    M = np.empty(q.shape[:-1] + (3, 3))
    M[..., 0, 0] = x2 - y2 - z2 + w2
    M[..., 0, 1] = 2 * (xy - zw)
    M[..., 0, 2] = 2 * (xz + yw)
    M[..., 1, 0] = 2 * (xy + zw)
    M[..., 1, 1] = -x2 + y2 - z2 + w2
    M[..., 1, 2] = 2 * (yz - xw)
    M[..., 2, 0] = 2 * (xz - yw)
    M[..., 2, 1] = 2 * (yz + xw)
    M[..., 2, 2] = -x2 - y2 + z2 + w2
    return M


def _quats_of_matrices(R: np.ndarray) -> np.ndarray | None:
    """``Rotation.from_matrix(R).as_quat()`` (..., 4), or None to leave it to scipy.

    scipy's steps: matrices not orthogonal to 1e-12 are replaced by the nearest rotation
    (SVD), then the largest of the diagonal and the trace picks the formula. Non-finite
    matrices and non-positive determinants (which scipy refuses) return None. Determinant
    and Gram matrix are written out element by element (numpy's batched 3x3 ``det`` and
    ``@`` cost more than the rest); a determinant too small for its sign to be certain
    that way is taken from ``np.linalg.det``, as scipy takes it.
    """
    shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    if not np.isfinite(R).all():
        return None
    r00, r01, r02 = R[:, 0, 0], R[:, 0, 1], R[:, 0, 2]
    r10, r11, r12 = R[:, 1, 0], R[:, 1, 1], R[:, 1, 2]
    r20, r21, r22 = R[:, 2, 0], R[:, 2, 1], R[:, 2, 2]
    det = r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20) + r02 * (r10 * r21 - r11 * r20)
    scale = np.max(np.abs(R), axis=(1, 2)) if R.size else np.zeros(0)
    unsure = np.abs(det) <= 1e-6 * scale**3
    if np.any(det[~unsure] <= 0) or (unsure.any() and np.any(np.linalg.det(R[unsure]) <= 0)):
        return None
    tol = 1e-12
    diag = tol + 1e-5  # allclose-style: atol + rtol * |1|
    ortho = (
        (np.abs(r00 * r00 + r01 * r01 + r02 * r02 - 1) <= diag)
        & (np.abs(r10 * r10 + r11 * r11 + r12 * r12 - 1) <= diag)
        & (np.abs(r20 * r20 + r21 * r21 + r22 * r22 - 1) <= diag)
        & (np.abs(r00 * r10 + r01 * r11 + r02 * r12) <= tol)
        & (np.abs(r00 * r20 + r01 * r21 + r02 * r22) <= tol)
        & (np.abs(r10 * r20 + r11 * r21 + r12 * r22) <= tol)
    )
    if not ortho.all():
        R = R.copy()
        U, _, Vt = np.linalg.svd(R[~ortho], full_matrices=False)
        R[~ortho] = U @ Vt
        r00, r01, r02 = R[:, 0, 0], R[:, 0, 1], R[:, 0, 2]
        r10, r11, r12 = R[:, 1, 0], R[:, 1, 1], R[:, 1, 2]
        r20, r21, r22 = R[:, 2, 0], R[:, 2, 1], R[:, 2, 2]
    tr = r00 + r11 + r22
    choice = np.argmax(np.stack([r00, r11, r22, tr], axis=-1), axis=-1)
    q = np.empty((R.shape[0], 4))
    for k in range(4):
        m = choice == k
        if not m.any():
            continue
        a00, a01, a02, a10, a11, a12, a20, a21, a22, t = (
            v[m] for v in (r00, r01, r02, r10, r11, r12, r20, r21, r22, tr))
        if k == 0:
            rows = (1 - t + 2 * a00, a10 + a01, a20 + a02, a21 - a12)
        elif k == 1:
            rows = (a10 + a01, 1 - t + 2 * a11, a21 + a12, a02 - a20)
        elif k == 2:
            rows = (a20 + a02, a21 + a12, 1 - t + 2 * a22, a10 - a01)
        else:
            rows = (a21 - a12, a02 - a20, a10 - a01, 1 + t)
        q[m] = np.stack(rows, axis=-1)
    return (q / _norm_rows(q)[:, None]).reshape(shape + (4,))


def _rotvecs_of_quats(q: np.ndarray) -> np.ndarray:
    """``Rotation.from_quat(q).as_rotvec()`` of unit quaternions (..., 4); the angle by
    ``math.atan2``/``math.sin`` element by element (numpy's SIMD versions differ from the
    C library's in the last bit, scipy uses the C library's)."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    flip = w < 0
    if np.any(w == 0):  # scipy's canonical sign: the first non-zero of w, x, y, z positive
        flip = flip | ((w == 0) & ((x < 0) | ((x == 0) & ((y < 0) | ((y == 0) & (z < 0))))))
    q = np.where(flip[..., None], -q, q)
    ax = _norm_rows(q[..., :3])
    n = ax.size
    angle = 2 * np.fromiter(map(math.atan2, ax.ravel().tolist(), q[..., 3].ravel().tolist()),
                            np.float64, n).reshape(ax.shape)
    small = angle <= 1e-3
    a2 = angle**2
    half_sin = np.fromiter(map(math.sin, (angle / 2.0).ravel().tolist()), np.float64, n)
    div_sin = half_sin.reshape(ax.shape) + small  # scipy's guard against 0 / 0
    scale = np.where(small, 2 + a2 / 12 + 7 * a2**2 / 2880, angle / div_sin)
    return scale[..., None] * q[..., :3]


def make_T(R, p: np.ndarray) -> np.ndarray:
    """Homogeneous transform(s) from rotation(s) and translation(s).

    Accepts a single rotation (3x3 or scipy ``Rotation``) and a 3-vector, or batches
    (N,3,3) / (N,3).
    """
    if _is_scipy_rotation(R):
        R = R.as_matrix()
    R = np.asarray(R, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    batch = R.shape[:-2]
    T = np.zeros(batch + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transform(s) (4x4 or N x 4x4), exact for orthonormal rotations."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    p = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, p)
    out[..., 3, 3] = 1.0
    return out


def T_from_pq(p: np.ndarray, q_xyzw: np.ndarray) -> np.ndarray:
    """Transform(s) from position(s) and quaternion(s) ``qx qy qz qw`` (normalised here)."""
    q = np.asarray(q_xyzw, dtype=np.float64)
    p_arr = np.asarray(p, dtype=np.float64)
    if q.shape == (4,) and p_arr.shape == (3,):
        # one pose: the same (Hamilton, scalar-last) formula without scipy's per-call cost
        x, y, z, w = q.tolist()
        n = (x * x + y * y + z * z + w * w) ** 0.5
        if 0.0 < n < float("inf"):  # else scipy below decides (zero / NaN quaternions)
            x, y, z, w = x / n, y / n, z / n, w / n
            a, b, c = p_arr.tolist()
            return np.array((
                (1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w), a),
                (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w), b),
                (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y), c),
                (0.0, 0.0, 0.0, 1.0),
            ))
    if q.ndim >= 2 and q.shape[-1] == 4 and np.isfinite(q).all():
        if q.size == 0 or np.all(_norm_rows(q) > 0):
            return make_T(_matrices_of_quats(q), p)
    return make_T(_Rotation().from_quat(q).as_matrix(), p)  # scipy's errors for the rest


def T_from_jpl(q_GtoI: np.ndarray, p_IinG: np.ndarray) -> np.ndarray:
    """Body pose ``T_G_I`` from a JPL quaternion ``q_GtoI`` ``[x y z w]`` and ``p_IinG`` (m).

    OpenVINS stores the IMU orientation as the JPL quaternion of the rotation from its
    global frame G to the IMU frame I. JPL's rotation matrix of a quaternion is the
    transpose of Hamilton's (``R_jpl(q) = R_hamilton(q)^T``), so ``R_GtoI = R_hamilton(q)^T``
    and the same four numbers read as a Hamilton quaternion are ``R_ItoG``: the body-to-world
    rotation of ``T_W_B`` (W = G, B = I). This is the one place that reading is made.
    """
    return T_from_pq(p_IinG, q_GtoI)


def pq_from_T(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position(s) and quaternion(s) ``qx qy qz qw`` (with qw >= 0) of transform(s)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape == (4, 4):
        q1 = _quat_of_orthonormal(T)
        if q1 is not None:
            return T[:3, 3].copy(), q1
    q = _quats_of_matrices(T[..., :3, :3]) if T.ndim >= 3 else None
    if q is None:
        q = _Rotation().from_matrix(T[..., :3, :3]).as_quat()
    q = np.where(q[..., 3:4] < 0, -q, q)
    return T[..., :3, 3].copy(), q


def _quat_of_orthonormal(T: np.ndarray) -> np.ndarray | None:
    """``qx qy qz qw`` (qw >= 0) of one 4x4's rotation, or None to leave it to scipy.

    The per-call cost of scipy dominates for a single pose (one per environment step).
    This is scipy's own branch for rotations orthonormal to 1e-12 (largest of the
    diagonal and the trace picks the formula); anything else -- a rotation scipy would
    first project by SVD, a reflection, NaN -- returns None so scipy decides.
    """
    (a, b, c, _), (d, e, f, _), (g, h, i, _), _ = T.tolist()
    gram = (
        a * a + b * b + c * c - 1.0, d * d + e * e + f * f - 1.0, g * g + h * h + i * i - 1.0,
        a * d + b * e + c * f, a * g + b * h + c * i, d * g + e * h + f * i,
    )
    if not all(abs(x) <= 1e-12 for x in gram):  # also False for NaN
        return None
    if a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) <= 0.0:
        return None
    trace = a + e + i
    best = max(a, e, i, trace)
    if best == a:
        q = (1.0 - trace + 2.0 * a, d + b, g + c, h - f)
    elif best == e:
        q = (d + b, 1.0 - trace + 2.0 * e, h + f, c - g)
    elif best == i:
        q = (g + c, h + f, 1.0 - trace + 2.0 * i, d - b)
    else:
        q = (h - f, c - g, d - b, 1.0 + trace)
    n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) ** 0.5
    s = -1.0 / n if q[3] < 0.0 else 1.0 / n
    return np.array((q[0] * s, q[1] * s, q[2] * s, q[3] * s))


def skew(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix [v]x of 3-vector(s), so that skew(a) @ b == cross(a, b)."""
    v = np.asarray(v, dtype=np.float64)
    if v.shape == (3,):  # the estimators' inner loops: skip the batched construction
        x, y, z = float(v[0]), float(v[1]), float(v[2])
        return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1] = -v[..., 2]
    S[..., 0, 2] = v[..., 1]
    S[..., 1, 0] = v[..., 2]
    S[..., 1, 2] = -v[..., 0]
    S[..., 2, 0] = -v[..., 1]
    S[..., 2, 1] = v[..., 0]
    return S


def _norm3(v: np.ndarray) -> float:
    return math.sqrt(float(v[0]) ** 2 + float(v[1]) ** 2 + float(v[2]) ** 2)


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix (or matrices) exp([phi]x) of rotation vector(s) phi (rad).

    One vector goes through Rodrigues' formula directly (scipy's Rotation costs ~50 us a
    call, which preintegration and IMU factors pay thousands of times a second); batches
    go through scipy. Both agree to 1e-12.
    """
    phi = np.asarray(phi, dtype=np.float64)
    if phi.shape != (3,):
        return _Rotation().from_rotvec(phi).as_matrix()
    theta = _norm3(phi)
    K = skew(phi)
    if theta < 1e-8:
        return np.eye(3) + K + 0.5 * (K @ K)
    return np.eye(3) + (math.sin(theta) / theta) * K + ((1.0 - math.cos(theta)) / theta**2) * (K @ K)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector(s) log(R) (rad) of rotation matrix (matrices) R.

    One matrix uses the trace/antisymmetric-part formula (scipy near pi, where that formula
    loses precision); batches go through scipy.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        q = _quats_of_matrices(R) if R.ndim >= 3 and R.shape[-2:] == (3, 3) else None
        if q is not None:
            return _rotvecs_of_quats(q)
        return _Rotation().from_matrix(R).as_rotvec()
    c = min(1.0, max(-1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if c > 1.0 - 1e-10:
        return 0.5 * w
    theta = math.acos(c)
    if theta > math.pi - 1e-3:
        return _Rotation().from_matrix(R).as_rotvec()
    return (0.5 * theta / math.sin(theta)) * w


def right_jacobian_so3(phi: np.ndarray) -> np.ndarray:
    """Right Jacobian J_r(phi) of SO(3) for one rotation vector (3,)."""
    phi = np.asarray(phi, dtype=np.float64)
    theta = _norm3(phi)
    K = skew(phi)
    if theta < 1e-7:
        return np.eye(3) - 0.5 * K + (K @ K) / 6.0
    return (
        np.eye(3)
        - ((1.0 - math.cos(theta)) / theta**2) * K
        + ((theta - math.sin(theta)) / theta**3) * (K @ K)
    )


def right_jacobian_inv_so3(phi: np.ndarray) -> np.ndarray:
    """Inverse of the right Jacobian of SO(3) for one rotation vector (3,)."""
    phi = np.asarray(phi, dtype=np.float64)
    theta = _norm3(phi)
    K = skew(phi)
    if theta < 1e-7:
        return np.eye(3) + 0.5 * K + (K @ K) / 12.0
    # 1/theta^2 - (1 + cos) / (2 theta sin), written with cot(theta/2) to stay finite
    coef = 1.0 / theta**2 - 0.5 / (theta * math.tan(0.5 * theta))
    return np.eye(3) + 0.5 * K + coef * (K @ K)


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation(s) closest to 3x3 matrix (matrices) M in Frobenius norm (SVD, det +1).

    For re-orthonormalising rotations printed with few digits or computed in float32.
    """
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=np.float64))
    D = np.ones(U.shape[:-1])
    D[..., 2] = np.sign(np.linalg.det(U @ Vt))
    return (U * D[..., None, :]) @ Vt


def is_rigid(T: np.ndarray, tol: float = 1e-6) -> bool:
    """True if T is a finite 4x4 rigid transform: orthonormal R with det +1, last row 0 0 0 1."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        return False
    # The same test as np.allclose (atol=tol, rtol=1e-5) on plain floats: one 4x4 is
    # checked every environment step, where numpy's per-call overhead dominated.
    (a, b, c, _), (d, e, f, _), (g, h, i, _), last = rows = T.tolist()
    if not all(math.isfinite(x) for row in rows for x in row):
        return False
    diag = tol + 1e-5  # allclose's atol + rtol * |1|
    return (
        abs(a * a + d * d + g * g - 1.0) <= diag
        and abs(b * b + e * e + h * h - 1.0) <= diag
        and abs(c * c + f * f + i * i - 1.0) <= diag
        and abs(a * b + d * e + g * h) <= tol
        and abs(a * c + d * f + g * i) <= tol
        and abs(b * c + e * f + h * i) <= tol
        and abs(a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) - 1.0) < tol
        and abs(last[0]) <= tol and abs(last[1]) <= tol and abs(last[2]) <= tol
        and abs(last[3] - 1.0) <= diag
    )


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle(s) in rad of rotation matrix (matrices), robust near 0 and pi."""
    return np.linalg.norm(so3_log(R), axis=-1)
