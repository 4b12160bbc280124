"""Benchmark: association + SE(3) alignment + translation and rotation ATE, vio_gym vs evo.

A 20,000-pose ground truth and a noisy, time-jittered estimate in another frame (18,000
poses after dropouts). Both libraries start from the same in-memory arrays (stamps,
positions, quaternions) and build their own trajectory objects inside the timed region;
a second row starts from TUM files on disk. Each timing is the best of ``--repeat`` runs.
The numbers of both are compared (they must agree to 1e-9 relative).

Then the command line as a CI job calls it: whole processes, ``vio-gym eval GT EST``
against ``evo_ape tum GT EST -a`` on the same two TUM files (translation, and rotation
with ``--relation rot`` / ``-r angle_deg``), interleaved round by round so a slow spell of
the shared machine falls on both, median of ``--procs`` rounds; wall time and the
process's own CPU time (user + system, from ``wait4``: what load on the machine does not
inflate). The RMSE each prints is checked against the other. The CLI's start-up is timed
the same way: ``vio-gym --version``, against the interpreter's floor (``python -c pass``)
and ``import numpy`` (which ``vio-gym eval`` cannot avoid).

Run: ``.venv/bin/python bench/bench_metrics.py [--n 20000] [--repeat 5] [--procs 11] [--dry-run]``;
writes the ``metrics`` section of ``bench/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import re
import resource
import shutil
import statistics
import subprocess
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


def _command(name: str) -> str:
    """A console script of this interpreter's environment (``vio-gym``, ``evo_ape``)."""
    here = Path(sys.executable).parent / name
    if here.exists():
        return str(here)
    found = shutil.which(name)
    if found is None:
        raise SystemExit(f"bench_metrics: {name} not found (pip install -e .[test])")
    return found


def run_process(argv: list[str], env: dict) -> tuple[float, str]:
    """(wall s, stdout) of one run of ``argv``, waited for (so its CPU time is counted in
    ``RUSAGE_CHILDREN``)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    out, err = proc.communicate()
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"bench_metrics: {' '.join(argv)} failed: {err.decode()[-500:]}")
    return wall, out.decode()


def timed_rounds(commands: dict[str, list[str]], rounds: int, env: dict) -> dict[str, dict]:
    """Each command once per round, in the same order, ``rounds`` times: wall and CPU
    medians (CPU from the RUSAGE_CHILDREN difference around each run) and the last stdout."""
    walls: dict[str, list[float]] = {k: [] for k in commands}
    cpus: dict[str, list[float]] = {k: [] for k in commands}
    outs: dict[str, str] = {}
    stage_runs: list[list[float]] = []
    for _ in range(rounds):
        for key, argv in commands.items():
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            wall, out = run_process(argv, env)
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            walls[key].append(wall)
            cpus[key].append((r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime))
            outs[key] = out
            if key == "stages":
                stage_runs.append(json.loads(out))
    return {k: {"wall": statistics.median(walls[k]), "cpu": statistics.median(cpus[k]),
                "wall_min": min(walls[k]), "cpu_min": min(cpus[k]), "out": outs[k],
                "all_out": stage_runs if k == "stages" else []}
            for k in commands}


#: One ``vio-gym eval``'s work stage by stage in a fresh process (CPU ms each, as JSON).
STAGES = """
import json, sys, time
c = [time.process_time()]
import vio_gym.cli as cli
cli.build_parser(["eval", "GT", "EST"])
c.append(time.process_time())
import numpy
c.append(time.process_time())
import vio_gym.metrics, vio_gym.trajectory_formats as tf
c.append(time.process_time())
gt, est = tf.read_trajectory(sys.argv[1]), tf.read_trajectory(sys.argv[2])
c.append(time.process_time())
r = vio_gym.metrics.ate(gt, est)
c.append(time.process_time())
print(json.dumps([1e3 * (b - a) for a, b in zip(c, c[1:])]))
"""
STAGE_NAMES = ("`import vio_gym.cli` + the eval parser", "`import numpy`",
               "`import vio_gym.metrics, vio_gym.trajectory_formats`",
               "reading the two TUM files", "association + SE(3) fit + ATE statistics")


def printed_rmse(text: str) -> float:
    m = re.search(r"^\s*rmse\t([-\d.e+]+)$", text, re.M)
    if m is None:
        raise SystemExit(f"bench_metrics: no rmse line in:\n{text}")
    return float(m.group(1))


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
    ap.add_argument("--procs", type=int, default=11, help="rounds of whole-process runs (median)")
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

        # whole processes, as a CI job runs them; evo writes its settings into HOME
        home = Path(d) / "home"
        home.mkdir()
        # As installed (pip writes bytecode), every module's bytecode cached: here in a
        # private prefix, not the working tree; the first round of each command fills it.
        # Then as this shell runs them if it disables bytecode (PYTHONDONTWRITEBYTECODE
        # with the editable tree: each start compiles every vio_gym module it imports).
        cached = dict(os.environ, HOME=str(home), MPLBACKEND="Agg",
                      PYTHONPYCACHEPREFIX=str(Path(d) / "pycache"))
        cached.pop("PYTHONDONTWRITEBYTECODE", None)
        uncached = dict(os.environ, HOME=str(home), MPLBACKEND="Agg")
        no_bytecode = bool(os.environ.get("PYTHONDONTWRITEBYTECODE"))
        vg, evo_ape = _command("vio-gym"), _command("evo_ape")
        files = [str(fg), str(fe)]
        commands = {
            "ours trans": [vg, "eval", *files],
            "evo trans": [evo_ape, "tum", *files, "-a"],
            "ours rot": [vg, "eval", *files, "--relation", "rot"],
            "evo rot": [evo_ape, "tum", *files, "-a", "-r", "angle_deg"],
            "version": [vg, "--version"],
            "python": [sys.executable, "-c", "pass"],
            "numpy": [sys.executable, "-c", "import numpy"],
            "stages": [sys.executable, "-c", STAGES, *files],
        }
        for argv in commands.values():  # evo initialises HOME; the bytecode is written
            run_process(argv, cached)
        load_p = os.getloadavg()[0]
        proc = timed_rounds(commands, args.procs, cached)
        proc_nb = None
        if no_bytecode:
            proc_nb = timed_rounds({k: commands[k] for k in ("ours trans", "evo trans", "ours rot",
                                                             "evo rot", "version")},
                                   max(3, args.procs // 2), uncached)
        for rel in ("trans", "rot"):
            a, b = printed_rmse(proc[f"ours {rel}"]["out"]), printed_rmse(proc[f"evo {rel}"]["out"])
            assert a == b, f"{rel}: vio-gym eval printed rmse {a}, evo_ape {b}"
        rmse_printed = {rel: printed_rmse(proc[f"ours {rel}"]["out"]) for rel in ("trans", "rot")}
        stages = [statistics.median(v) for v in zip(*proc["stages"]["all_out"])]

    rows = [["in-memory arrays", f"{t_ours * 1e3:.1f} ms", f"{t_evo * 1e3:,.0f} ms", f"{t_evo / t_ours:.0f}x"],
            ["TUM files", f"{tf_ours * 1e3:.1f} ms", f"{tf_evo * 1e3:,.0f} ms", f"{tf_evo / tf_ours:.0f}x"]]
    speedup = min(t_evo / t_ours, tf_evo / tf_ours)

    def ms(x: float) -> str:
        return f"{x * 1e3:,.0f} ms"

    def proc_rows(p: dict, how: str) -> list[list[str]]:
        out = []
        for rel, label in (("trans", "translation (`-a` / default)"),
                           ("rot", "rotation (`-r angle_deg` / `--relation rot`)")):
            o, e = p[f"ours {rel}"], p[f"evo {rel}"]
            out.append([f"{label}, {how}", ms(o["wall"]), ms(e["wall"]), f"{e['wall'] / o['wall']:.1f}x",
                        ms(o["cpu"]), ms(e["cpu"]), f"{e['cpu'] / o['cpu']:.1f}x"])
        return out

    prow = proc_rows(proc, "bytecode cached")
    nb_note = ""
    if proc_nb is not None:
        prow += proc_rows(proc_nb, "no bytecode")
        nb_note = (f" The \"no bytecode\" rows ({max(3, args.procs // 2)} rounds) are this "
                   "shell's setting (`PYTHONDONTWRITEBYTECODE=1`, the editable tree holding "
                   "no `.pyc`): each start compiles every vio_gym module it imports, while "
                   "numpy's and evo's come compiled from their wheels; `vio-gym --version` "
                   f"so: {ms(proc_nb['version']['cpu'])} CPU.")
    cpu_x = min(proc[f"evo {r}"]["cpu"] / proc[f"ours {r}"]["cpu"] for r in ("trans", "rot"))
    wall_x = min(proc[f"evo {r}"]["wall"] / proc[f"ours {r}"]["wall"] for r in ("trans", "rot"))
    srow = [[name, ms(proc[key]["wall"]), ms(proc[key]["cpu"])] for key, name in (
        ("version", "`vio-gym --version`"), ("python", "`python -c pass` (the interpreter's floor)"),
        ("numpy", "`python -c 'import numpy'` (eval's floor)"),
        ("ours trans", "`vio-gym eval GT EST` (for scale)"))]
    floor = proc["numpy"]["cpu"]
    strow = [[name, f"{v:.0f} ms"] for name, v in zip(STAGE_NAMES, stages)]
    strow.append(["(interpreter start-up, `python -c pass`)", ms(proc["python"]["cpu"])])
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

### The command line, whole processes (issue 26)

`vio-gym eval GT EST` against `evo_ape tum GT EST -a` on the same two TUM files
({len(gt):,} and {len(est):,} poses), each a fresh process as a CI job starts it;
median of {args.procs} interleaved rounds (load average {load_p:.1f} at the start, 2 cores
shared with other work: the CPU columns -- the process's own user + system time -- are
what a quiet machine's wall time would be), every module's bytecode cached as an
installed package has it.{nb_note} Both print the same rmse
({rmse_printed["trans"]:.6f} m, {rmse_printed["rot"]:.6f} deg; checked).

{table(["ATE of 20k poses, whole process", "vio-gym wall", "evo_ape wall", "wall speed-up",
        "vio-gym CPU", "evo_ape CPU", "CPU speed-up"], prow)}

Start-up of the command (same rounds):

{table(["process", "wall", "CPU"], srow, align="lrr")}

`import vio_gym` imports neither gymnasium nor numpy (the gymnasium ids are registered
when gymnasium is imported), a verb imports only its own module, and `eval` reads and
scores on numpy alone (no scipy: geometry's batches of rotations are numpy, bit-identical
to scipy's). What is left of `vio-gym eval` above numpy's import
({ms(floor)} CPU) is {ms(proc["ours trans"]["cpu"] - floor)} CPU. Where one eval process's
CPU goes (same rounds, median; the first call of each pays its warm-up -- the ATE's
`np.median` imports `numpy.ma`):

{table(["stage", "CPU"], strow)}

The interpreter and numpy's import alone are {ms(floor)} of the
{ms(proc["ours trans"]["cpu"])} (CPU) of a translation run: at 5x evo_ape's
{ms(proc["evo trans"]["cpu"])} the whole process may take {ms(proc["evo trans"]["cpu"] / 5)}.
Target >= 5x (whole process, both relations): **{"met" if cpu_x >= 5 else "not met"}**
({cpu_x:.1f}x CPU, {wall_x:.1f}x wall at worst).
"""
    publish("metrics", body, args, script=__file__, synthetic=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
