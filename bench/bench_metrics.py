"""Benchmark: association + SE(3) alignment + translation and rotation ATE, vio_gym vs evo.

A 20,000-pose ground truth and a noisy, time-jittered estimate in another frame (18,000
poses after dropouts). Both libraries start from the same in-memory arrays (stamps,
positions, quaternions) and build their own trajectory objects inside the timed region;
a second row starts from TUM files on disk. Each timing is the best of ``--repeat`` runs.
The numbers of both are compared (they must agree to 1e-9 relative).

Run: ``.venv/bin/python bench/bench_metrics.py [--n 20000] [--repeat 5] [--dry-run]``; writes the
``metrics`` section of ``bench/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _metrics_trajectories import perturbed_estimate, smooth_trajectory  # noqa: E402
from sections import bench_arguments, publish, table  # noqa: E402

from vio_gym.metrics import ate  # noqa: E402
from vio_gym.trajectory import Trajectory  # noqa: E402
from vio_gym.trajectory_formats import read_tum  # noqa: E402


def best_of(fn, repeat: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def ours_from_arrays(arrs):
    (tg, pg, qg), (te, pe, qe) = arrs
    gt = Trajectory.from_pq(tg, pg, qg)
    est = Trajectory.from_pq(te, pe, qe)
    r = ate(gt, est, align="se3")
    return r.trans.rmse, r.rot.rmse, r.n_pairs


def evo_compute(ref, est):
    from evo.core import metrics, sync

    ref_s, est_s = sync.associate_trajectories(ref, est, max_diff=0.01)
    est_s = copy.deepcopy(est_s)
    est_s.align(ref_s, correct_scale=False)
    out = []
    for rel in (metrics.PoseRelation.translation_part, metrics.PoseRelation.rotation_angle_deg):
        ape = metrics.APE(rel)
        ape.process_data((ref_s, est_s))
        out.append(ape.get_statistic(metrics.StatisticsType.rmse))
    return out[0], out[1], ref_s.num_poses


def evo_from_arrays(arrs):
    from evo.core.trajectory import PoseTrajectory3D

    (tg, pg, qg), (te, pe, qe) = arrs
    ref = PoseTrajectory3D(positions_xyz=pg, orientations_quat_wxyz=qg[:, [3, 0, 1, 2]],
                           timestamps=tg)
    est = PoseTrajectory3D(positions_xyz=pe, orientations_quat_wxyz=qe[:, [3, 0, 1, 2]],
                           timestamps=te)
    return evo_compute(ref, est)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=5)
    bench_arguments(ap)
    args = ap.parse_args()

    import evo
    from evo.tools import file_interface

    load0 = os.getloadavg()[0]
    gt = smooth_trajectory(args.n, rate=200.0, seed=0, jitter=0.1)
    est = perturbed_estimate(gt, 0, time_jitter=0.002)
    arrs = ((np.array(gt.t), gt.positions, gt.quaternions),
            (np.array(est.t), est.positions, est.quaternions))

    t_ours, r_ours = best_of(lambda: ours_from_arrays(arrs), args.repeat)
    t_evo, r_evo = best_of(lambda: evo_from_arrays(arrs), max(1, args.repeat // 2))
    for a, b, name in zip(r_ours, r_evo, ("trans rmse", "rot rmse", "pairs")):
        rel = abs(a - b) / max(abs(b), 1e-300)
        assert rel < 1e-9, f"{name}: ours {a!r} evo {b!r}"

    from vio_gym.metrics import associate, fit_alignment
    from vio_gym.metrics.ate import rotation_errors_deg

    t_as, (i_r, i_e) = best_of(lambda: associate(gt.t, est.t), args.repeat)
    pe, pr = est.T[i_e, :3, 3], gt.T[i_r, :3, 3]
    t_al, al = best_of(lambda: fit_alignment(pe, pr, "se3"), args.repeat)
    Ta = al.apply(est.T[i_e])
    t_rot, _ = best_of(lambda: rotation_errors_deg(Ta[:, :3, :3], gt.T[i_r, :3, :3]), args.repeat)

    with tempfile.TemporaryDirectory() as d:
        fg, fe = Path(d) / "gt.txt", Path(d) / "est.txt"
        gt.to_tum(fg)
        est.to_tum(fe)

        def ours_files():
            r = ate(read_tum(fg), read_tum(fe), align="se3")
            return r.trans.rmse, r.rot.rmse, r.n_pairs

        def evo_files():
            return evo_compute(file_interface.read_tum_trajectory_file(str(fg)),
                               file_interface.read_tum_trajectory_file(str(fe)))

        tf_ours, rf_ours = best_of(ours_files, args.repeat)
        tf_evo, rf_evo = best_of(evo_files, max(1, args.repeat // 2))
        assert abs(rf_ours[0] - rf_evo[0]) <= 1e-9 * rf_evo[0]

    rows = [["in-memory arrays", f"{t_ours * 1e3:.1f} ms", f"{t_evo * 1e3:,.0f} ms", f"{t_evo / t_ours:.0f}x"],
            ["TUM files", f"{tf_ours * 1e3:.1f} ms", f"{tf_evo * 1e3:,.0f} ms", f"{tf_evo / tf_ours:.0f}x"]]
    speedup = min(t_evo / t_ours, tf_evo / tf_ours)
    body = f"""## Metrics (`bench/bench_metrics.py`)

Association (max_diff 0.01 s) + SE(3) Umeyama alignment + translation and rotation ATE
(all statistics) on a {len(gt):,}-pose ground truth at 200 Hz against a noisy,
time-jittered estimate in another world frame ({len(est):,} poses after dropouts),
vio_gym vs evo {evo.__version__} in the same process; best of {args.repeat} (vio_gym) /
{max(1, args.repeat // 2)} (evo) runs, wall time (load average {load0:.1f} at the start).
Both start from the same arrays (stamps, positions, quaternions) and build their own
trajectory objects inside the timed region; the second row starts from the two TUM files.
The script asserts that both give the same RMSEs and pair count to 1e-9 relative (here
{r_ours[0]:.6f} m, {r_ours[1]:.6f} deg, {r_ours[2]:,} pairs).

{table(["input -> ATE (trans + rot)", "vio_gym", "evo", "speed-up"], rows)}

vio_gym stages: association {t_as * 1e3:.1f} ms, SE(3) fit {t_al * 1e3:.2f} ms, rotation
errors {t_rot * 1e3:.1f} ms; the rest is building the trajectories (quaternion -> matrix).
Target >= 20x: **{"met" if speedup >= 20 else "not met"}** ({speedup:.0f}x at worst).
"""
    publish("metrics", body, args, script=__file__, synthetic=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
