"""Per-step cost of an estimate: ``Estimate(T)`` + ``to_action()`` for one 4x4 pose.

Run: ``/work/venv/bin/python bench/bench_geometry.py [--repeat 7] [--number 2000]``

Baseline (measured in the same run): the numpy / scipy formulation the fast paths replaced
-- ``np.allclose`` rigidity test and ``Rotation.from_matrix(...).as_quat()``. Variants are
interleaved; each reports the best of ``--repeat`` timings of ``--number`` calls, so
preemption on a loaded machine does not decide the comparison.
"""

from __future__ import annotations

import argparse
import timeit

import numpy as np
from scipy.spatial.transform import Rotation

from vio_gym.estimator import Estimate
from vio_gym.geometry import is_rigid, make_T, pq_from_T


def is_rigid_numpy(T: np.ndarray, tol: float) -> bool:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    return bool(
        np.allclose(R.T @ R, np.eye(3), atol=tol)
        and abs(np.linalg.det(R) - 1.0) < tol
        and np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=tol)
    )


def pq_scipy(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    return T[:3, 3].copy(), -q if q[3] < 0 else q


def step_baseline(T: np.ndarray) -> np.ndarray:
    """What Estimate(T).to_action() cost before: copy, allclose test, scipy quaternion."""
    A = np.array(T, dtype=np.float64)
    assert is_rigid_numpy(A, 1e-4)
    p, q = pq_scipy(A)
    return np.concatenate([p, q])


def step_now(T: np.ndarray) -> np.ndarray:
    return Estimate(T).to_action()["pose"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--number", type=int, default=2000)
    args = ap.parse_args()
    T = make_T(Rotation.from_rotvec([0.3, -0.2, 0.9]).as_matrix(), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(step_now(T), step_baseline(T), atol=1e-14)
    cases = {
        "is_rigid: np.allclose (baseline)": lambda: is_rigid_numpy(T, 1e-4),
        "is_rigid: plain floats": lambda: is_rigid(T, 1e-4),
        "quaternion: scipy (baseline)": lambda: pq_scipy(T),
        "quaternion: pq_from_T fast path": lambda: pq_from_T(T),
        "Estimate + to_action: before (baseline)": lambda: step_baseline(T),
        "Estimate + to_action: now": lambda: step_now(T),
    }
    best = {k: float("inf") for k in cases}
    for _ in range(args.repeat):
        for name, fn in cases.items():
            best[name] = min(best[name], timeit.timeit(fn, number=args.number) / args.number * 1e6)
    names = list(cases)
    for i in range(0, len(names), 2):
        base, new = names[i], names[i + 1]
        print(f"{base:45s} {best[base]:8.2f} us")
        print(f"{new:45s} {best[new]:8.2f} us   ({best[base] / best[new]:.1f}x faster)")


if __name__ == "__main__":
    main()
