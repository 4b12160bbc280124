"""Per-step cost of an estimate: ``Estimate(T)`` + ``to_action()`` for one 4x4 pose.

Run: ``.venv/bin/python bench/bench_geometry.py [--repeat 7] [--number 2000]``

Baseline (measured in the same run): the numpy / scipy formulation the fast paths replaced
-- ``np.allclose`` rigidity test and ``Rotation.from_matrix(...).as_quat()``. Variants are
interleaved; each reports the best of ``--repeat`` timings of ``--number`` calls, so
preemption on a loaded machine does not decide the comparison.
"""

from __future__ import annotations

import argparse
import sys
import timeit
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _geometry_reference import is_rigid_numpy, quaternion_scipy  # noqa: E402

from vio_gym.estimator import Estimate  # noqa: E402
from vio_gym.geometry import is_rigid, make_T, pq_from_T  # noqa: E402


def step_baseline(T: np.ndarray) -> np.ndarray:
    """What Estimate(T).to_action() cost before: copy, allclose test, scipy quaternion."""
    A = np.array(T, dtype=np.float64)
    assert is_rigid_numpy(A, 1e-4)
    return np.concatenate([A[:3, 3], quaternion_scipy(A)])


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
        "quaternion: scipy (baseline)": lambda: quaternion_scipy(T),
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
