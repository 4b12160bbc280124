"""A rolled second camera (the Alphasense Core's mounting) against the unrolled rig.

cam1's image turned by 180 deg and its calibration transformed to match
(``tests/rolled_rig.py``: a different rig, not a belief error), on 20 s of the default
synthetic tunnel (seed 0) and, when ``../shared/data`` has it, on the real EuRoC corpus.

- ``msckf`` and ``sliding_window`` are deterministic, but over 20 s of tunnel they are
  chaotic at the level of rounding: the unrolled reference is the mean online ATE of
  three runs that are the same rig to numerical precision (cam1's believed extrinsic as
  is and turned by +-1e-9 rad), as in ``tests/test_reference_estimators_robustness.py``.
- ``orbslam3`` is not deterministic (its threads race): ``--orbslam3-runs`` runs of each
  rig, final (saved) trajectory scored. Before running it, the bench checks what
  ORB-SLAM3 is told on the rolled rig against the unrolled one: its settings text and
  camera 2's image after the adapter's derotation (``tests/test_orbslam3_adapter.py``
  checks the same through the worker, frame by frame).

Usage: ``.venv/bin/python bench/bench_rolled.py [--orbslam3-runs 5] [--dry-run]``; writes
the ``rolled`` section of ``bench/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))
from rolled_rig import NudgedCam1, RolledCam1, rolled_calibration, turn_image  # noqa: E402
from sections import bench_arguments, publish, table  # noqa: E402

from vio_gym.env import VioEnv  # noqa: E402
from vio_gym.estimators import make_estimator  # noqa: E402
from vio_gym.run.episode import run_episode  # noqa: E402

TUNNEL = {"seed": 0, "duration": 20.0}
EUROC = HERE.parent.parent / "shared" / "data" / "euroc_v1_01_micro"
REFERENCE = ("msckf", "sliding_window")


def run(source: str, options: dict | None, wrap, name: str, **config) -> dict:
    env = VioEnv(source, sequence_options=options) if options is not None else VioEnv(source)
    env = wrap(env) if wrap is not None else env
    est = make_estimator(name, **config)
    c = time.process_time()
    res = run_episode(env, est, seed=0)
    m = res.metrics
    return {"ate": m["ate_rmse"], "final_ate": m.get("final_ate_rmse"), "frames_ok": m["frames_ok"],
            "frames": m["frames"], "failed": bool(res.failed), "cpu": time.process_time() - c}


def orbslam3_inputs_identical() -> tuple[bool, bool]:
    """(settings text equal, camera 2's derotated image equal bit for bit)."""
    from vio_gym_adapters.orbslam3.settings import (
        derotated_camera,
        orbslam3_calibration,
        settings_text,
    )

    env = VioEnv("synthetic/tunnel", sequence_options={"seed": 0, "duration": 2.0})
    obs, info = env.reset(seed=0)
    cal = info["calibration"]
    rolled = rolled_calibration(cal)
    same_settings = settings_text(cal, fps=20) == settings_text(orbslam3_calibration(rolled), fps=20)
    derot = derotated_camera(rolled)
    same_image = derot is not None and np.array_equal(derot.warp(turn_image(obs["cam1"])), obs["cam1"])
    env.close()
    return same_settings, same_image


def fmt_mm(x: float | None) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{1e3 * x:.1f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--orbslam3-runs", type=int, default=5)
    ap.add_argument("--estimators", nargs="+", default=[*REFERENCE, "orbslam3"])
    bench_arguments(ap)
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    env = VioEnv("synthetic/tunnel", sequence_options=TUNNEL)
    seq = env.unwrapped.sequence
    for i in range(len(seq)):  # render into the frame cache first
        seq.images(i)
    path = seq.ground_truth.path_length()
    env.close()

    rows, verdicts = [], []
    for name in [n for n in args.estimators if n in REFERENCE]:
        ref = [run("synthetic/tunnel", TUNNEL, lambda e, eps=eps: NudgedCam1(e, eps), name) for eps in (0.0, 1e-9, -1e-9)]
        rol = run("synthetic/tunnel", TUNNEL, RolledCam1, name)
        mean = float(np.mean([r["ate"] for r in ref]))
        ratio = rol["ate"] / mean
        verdicts.append(ratio)
        rows.append([name, "tunnel 20 s (online ATE)", " / ".join(fmt_mm(r["ate"]) for r in ref), fmt_mm(mean),
                     fmt_mm(rol["ate"]), f"{ratio:.2f}x", f"{rol['frames_ok']} / {rol['frames']}"])
        if EUROC.is_dir():
            src = f"euroc:{EUROC}"
            plain = run(src, None, None, name)
            rolled = run(src, None, RolledCam1, name)
            ratio = rolled["ate"] / plain["ate"]
            verdicts.append(ratio)
            rows.append([name, "real EuRoC V1_01 micro (online ATE)", fmt_mm(plain["ate"]), fmt_mm(plain["ate"]),
                         fmt_mm(rolled["ate"]), f"{ratio:.2f}x", f"{rolled['frames_ok']} / {rolled['frames']}"])

    orb_text = ""
    if "orbslam3" in args.estimators:
        from vio_gym.vocabulary import resolve_vocabulary

        voc = str(resolve_vocabulary(None))
        same_settings, same_image = orbslam3_inputs_identical()
        plain = [run("synthetic/tunnel", TUNNEL, None, "orbslam3", vocabulary=voc) for _ in range(args.orbslam3_runs)]
        rolled = [run("synthetic/tunnel", TUNNEL, RolledCam1, "orbslam3", vocabulary=voc)
                  for _ in range(args.orbslam3_runs)]
        a = np.array([r["final_ate"] for r in plain], float)
        b = np.array([r["final_ate"] for r in rolled], float)
        ratio = float(np.nanmean(b) / np.nanmean(a))
        verdicts.append(ratio)
        rows.append(["orbslam3", f"tunnel 20 s (final ATE), {args.orbslam3_runs} runs each",
                     " / ".join(fmt_mm(x) for x in a), fmt_mm(float(np.nanmean(a))),
                     " / ".join(fmt_mm(x) for x in b) + f" (mean {fmt_mm(float(np.nanmean(b)))})",
                     f"{ratio:.2f}x", f"{sum(not r['failed'] for r in rolled)} of {len(rolled)} ok"])
        spread = float(np.nanmax(np.concatenate([a, b])) / np.nanmin(np.concatenate([a, b])))
        orb_text = f"""
What ORB-SLAM3 is told on the rolled rig, against the unrolled one: settings file text
**{"identical" if same_settings else "different"}**, camera 2's image after the adapter's
derotation **{"identical bit for bit" if same_image else "different"}** (the tunnel's
cameras share intrinsics, so the derotation is an exact 180 deg turn back). Its two sets
of runs are therefore runs of the same input; their spread (largest / smallest final ATE
over all {2 * args.orbslam3_runs} runs: {spread:.1f}x) is ORB-SLAM3's own (thread races),
and the rolled/unrolled ratio of the means is the comparison that means anything.
"""

    worst = max(verdicts) if verdicts else float("nan")
    body = f"""## A rolled second camera (`bench/bench_rolled.py`)

cam1 mounted upside down (image turned 180 deg, calibration transformed to match) against
the unrolled rig. Tunnel: default preset, seed 0, 20 s ({path:.1f} m), frames rendered
before the runs. Reference estimators: the unrolled ATE is the mean of three runs of the
same rig to numerical precision (cam1's extrinsic as is and turned by +-1e-9 rad: over 20 s
they are chaotic at that level). Load average {load0:.1f} at the start.

{table(["estimator", "sequence", "unrolled (mm)", "unrolled mean (mm)", "rolled (mm)", "rolled / unrolled", "rolled frames OK"], rows)}
{orb_text}
Target: rolled within 1.2x of unrolled for every row: **{"met" if worst <= 1.2 else "not met"}** (highest {worst:.2f}x).
"""
    publish("rolled", body, args, script=__file__, estimators=list(args.estimators))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
