"""Per-step cost of an estimate: ``Estimate(T)`` + ``to_action()`` for one 4x4 pose.

Run: ``.venv/bin/python bench/bench_geometry.py [--repeat 7] [--number 2000] [--dry-run]``; writes the
``geometry`` section of ``bench/RESULTS.md``.

Baseline (measured in the same run): the numpy / scipy formulation the fast paths replaced
-- ``np.allclose`` rigidity test and ``Rotation.from_matrix(...).as_quat()``. Variants are
interleaved; each reports the best of ``--repeat`` timings of ``--number`` calls, so
preemption on a loaded machine does not decide the comparison.
"""

from __future__ import annotations

import argparse
import os
import sys
import timeit
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _geometry_reference import is_rigid_numpy, quaternion_scipy  # noqa: E402
from sections import bench_arguments, publish, table  # noqa: E402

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
    bench_arguments(ap)
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    T = make_T(Rotation.from_rotvec([0.3, -0.2, 0.9]).as_matrix(), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(step_now(T), step_baseline(T), atol=1e-14)
    cases = {
        "`is_rigid(T, 1e-4)`": (lambda: is_rigid_numpy(T, 1e-4), lambda: is_rigid(T, 1e-4)),
        "quaternion of `T`": (lambda: quaternion_scipy(T), lambda: pq_from_T(T)),
        "`Estimate(T)` + `to_action()`": (lambda: step_baseline(T), lambda: step_now(T)),
    }
    best = {(k, i): float("inf") for k in cases for i in (0, 1)}
    for _ in range(args.repeat):
        for name, fns in cases.items():
            for i, fn in enumerate(fns):
                best[name, i] = min(best[name, i], timeit.timeit(fn, number=args.number) / args.number * 1e6)
    rows = [[name, f"{best[name, 0]:.1f} us", f"{best[name, 1]:.1f} us", f"{best[name, 0] / best[name, 1]:.0f}x"]
            for name in cases]
    body = f"""## Per-step estimate cost (`bench/bench_geometry.py`)

`Estimate(T)` + `to_action()` for one 4x4 pose (what every environment step with an OK
estimate pays), against the numpy/scipy formulation it replaced, measured in the same run
(`np.allclose` rigidity test, `Rotation.from_matrix(...).as_quat()`); variants
interleaved, best of {args.repeat} x {args.number} calls (load average {load0:.1f} at the
start). The fast paths are plain-float code for a single 4x4 in `vio_gym/geometry.py`;
`tests/test_core_types.py` compares both with the old formulation.

{table(["", "baseline", "now", "speed-up"], rows)}
"""
    publish("geometry", body, args, script=__file__, synthetic=False)


if __name__ == "__main__":
    main()
