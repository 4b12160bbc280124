"""geometry's numpy batches of rotations are scipy's, bit for bit (issue 26: eval without scipy).

``vio-gym eval`` reads quaternions into matrices and scores rotation angles without
importing scipy (whose import costs more than the whole evaluation); the numbers must not
move by one bit: every comparison here is ``array_equal`` against ``Rotation``.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vio_gym.geometry import T_from_pq, make_T, pq_from_T, rotation_angle, so3_log

N = 20000


def _unit(rng, n):
    u = rng.normal(size=(n, 3))
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def matrices(kind: str) -> np.ndarray:
    rng = np.random.default_rng(abs(hash(kind)) % 2**32)
    R = Rotation.random(N, random_state=7).as_matrix()
    if kind == "random":
        return R
    if kind == "small":
        return Rotation.from_rotvec(rng.normal(0, 0.01, (N, 3))).as_matrix()
    if kind == "tiny":  # scipy's small-angle series (angle <= 1e-3)
        return Rotation.from_rotvec(rng.normal(0, 1e-4, (N, 3))).as_matrix()
    if kind == "near_pi":
        return Rotation.from_rotvec(_unit(rng, N) * (np.pi - rng.uniform(0, 1e-4, (N, 1)))).as_matrix()
    if kind == "kitti_6_digits":  # not orthonormal: scipy projects by SVD first
        return np.round(R, 6)
    if kind == "orthogonality_threshold":  # around scipy's 1e-12 test, both sides
        return R + rng.choice([-1, 1], R.shape) * rng.uniform(1e-13, 1e-11, R.shape)
    if kind == "near_singular":  # determinant too small for the written-out formula's sign
        out = R[:50].copy()
        out[:, :, 2] *= rng.uniform(1e-12, 1e-7, (50, 1))
        return out
    if kind == "axes":  # ties of the diagonal and the trace, exact 0 and pi
        out = [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1]),
               Rotation.from_rotvec([0, 0, np.pi / 2]).as_matrix(),
               Rotation.from_rotvec([np.pi, 0, 0]).as_matrix()]
        return np.array(out)
    raise AssertionError(kind)


KINDS = ["random", "small", "tiny", "near_pi", "kitti_6_digits", "orthogonality_threshold",
         "near_singular", "axes"]


@pytest.mark.parametrize("kind", KINDS)
def test_rotation_logs_and_angles_are_scipys_bit_for_bit(kind):
    R = matrices(kind)
    ref = Rotation.from_matrix(R).as_rotvec()
    assert np.array_equal(so3_log(R), ref)
    assert np.array_equal(rotation_angle(R), np.linalg.norm(ref, axis=-1))


@pytest.mark.parametrize("kind", KINDS)
def test_quaternions_of_transforms_are_scipys_bit_for_bit(kind):
    R = matrices(kind)
    T = make_T(R, np.zeros((len(R), 3)))
    q = Rotation.from_matrix(R).as_quat()
    q = np.where(q[:, 3:4] < 0, -q, q)
    p, q_ours = pq_from_T(T)
    assert np.array_equal(q_ours, q)


def test_matrices_of_quaternions_are_scipys_bit_for_bit():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(N, 4)) * rng.uniform(1e-3, 1e3, (N, 1))  # not normalised
    q[:4] = [[0, 0, 0, 1], [1, 0, 0, 0], [0, 0, 0, -1], [0.5, 0.5, 0.5, 0.5]]
    T = T_from_pq(rng.normal(size=(N, 3)), q)
    assert np.array_equal(T[:, :3, :3], Rotation.from_quat(q).as_matrix())
    q3 = q.reshape(4, -1, 4)  # any leading shape, as scipy takes it
    assert np.array_equal(T_from_pq(np.zeros((4, N // 4, 3)), q3)[..., :3, :3],
                          Rotation.from_quat(q3.reshape(-1, 4)).as_matrix().reshape(4, -1, 3, 3))


def test_what_scipy_refuses_is_still_refused_by_scipy():
    with pytest.raises(ValueError, match="zero norm"):
        T_from_pq(np.zeros((2, 3)), np.array([[0, 0, 0, 1.0], [0, 0, 0, 0]]))
    with pytest.raises(ValueError, match="determinant"):
        so3_log(np.array([np.eye(3), -np.eye(3)]))
    with pytest.raises(ValueError, match="determinant"):  # a sign the formula cannot tell
        so3_log(np.array([np.eye(3), np.diag([1.0, 1.0, -1e-10])]))
    nan = np.array([[0, 0, 0, 1.0], [np.nan, 0, 0, 1.0]])
    with pytest.raises(ValueError):  # what scipy says of a NaN quaternion
        Rotation.from_quat(nan)
    with pytest.raises(ValueError):
        T_from_pq(np.zeros((2, 3)), nan)
    assert make_T(Rotation.identity(), np.zeros(3)).shape == (4, 4)  # a scipy Rotation still goes


def test_reading_and_scoring_a_trajectory_imports_no_scipy(tmp_path):
    rng = np.random.default_rng(0)
    t = 1000 + np.arange(500) / 20
    q = Rotation.from_rotvec(rng.normal(0, 0.3, (500, 3))).as_quat()
    rows = np.column_stack([t, rng.normal(size=(500, 3)).cumsum(0), q])
    np.savetxt(tmp_path / "gt.txt", rows, fmt="%.9f")
    rows[:, 1:4] += rng.normal(0, 0.01, (500, 3))
    np.savetxt(tmp_path / "est.txt", rows, fmt="%.9f")
    code = f"""
import sys
from vio_gym.metrics import ate
from vio_gym.trajectory_formats import read_trajectory
r = ate(read_trajectory({str(tmp_path / 'gt.txt')!r}), read_trajectory({str(tmp_path / 'est.txt')!r}))
assert r.n_pairs == 500 and r.rot.rmse < 0.1, r  # the fit turns it a little
print(sorted(m for m in sys.modules if m.split(".")[0] in ("scipy", "gymnasium", "matplotlib")))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
