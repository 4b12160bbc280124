"""``vio-gym eval GT EST``: ATE (or RPE) of an estimate against ground truth, like evo_ape.

GT and EST are TUM, EuRoC CSV, KITTI or header-named CSV files (told from the content,
not the name; ``--format`` forces a layout, ``--time-unit`` the unit of the stamps) or a
bag topic ``BAG:TOPIC[:CHILD_FRAME]`` (the topic with or without its leading ``/``; a
bare ``BAG`` with one pose topic). KITTI poses carry no time: when either side is KITTI,
the poses pair by index (both must hold the same number); their rotation blocks are
scored as stored, as evo does (``--kitti-project`` projects them onto SO(3) first).
Repeated stamps are kept and associated as evo associates them.

Every bad option is one line and exit 2 before any file is read: numbers must be finite
(``--rpe inf`` has no window), counts whole and positive, and an option that would be
ignored (``--all-pairs`` or ``--delta-unit`` without ``--rpe``, ``--max-gap`` without
``--interpolate``, ``--max-diff`` with it) is refused rather than silently dropped.

The module imports nothing heavy: the verb runs on numpy alone (no scipy, gymnasium or
matplotlib unless ``--plot``), each file read once.
"""

from __future__ import annotations

import argparse
import math

COMMAND = "eval"
HELP = "ATE/RPE of an estimated trajectory against ground truth (evo_ape-compatible numbers)"

_TITLES = {
    "se3": "(with SE(3) Umeyama alignment)",
    "sim3": "(with Sim(3) Umeyama alignment)",
    "posyaw": "(with 4-DoF position + yaw alignment)",
    "none": "(not aligned)",
}


def _number(text: str, what: str, ok) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v) or not ok(v):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return v


def _finite(text: str) -> float:
    return _number(text, "a finite number (s)", lambda v: True)


def _non_negative(text: str) -> float:
    return _number(text, "a finite number >= 0", lambda v: v >= 0)


def _positive(text: str) -> float:
    return _number(text, "a finite number > 0", lambda v: v > 0)


def _count(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return v


_DEFAULTS = {"max_diff": 0.01, "max_gap": 1.0, "delta_unit": "m"}


def _check_options(args: argparse.Namespace) -> None:
    """Options that depend on another one; fills their defaults (None = not given)."""
    from vio_gym.errors import VioGymError

    if args.rpe is None:
        for flag, given in (("--all-pairs", args.all_pairs), ("--delta-unit", args.delta_unit)):
            if given:
                raise VioGymError("needs --rpe DELTA: without it the absolute pose error is "
                                  "computed and this option would be ignored", field=flag)
    if args.rpe is not None and (args.delta_unit or "m") == "frames" and args.rpe != int(args.rpe):
        raise VioGymError(f"a window in frames is a whole number, got {args.rpe:g}", field="--rpe")
    if args.interpolate and args.max_diff is not None:
        raise VioGymError("would be ignored with --interpolate, which pairs every estimate "
                          "stamp inside a ground-truth gap of at most --max-gap", field="--max-diff")
    if not args.interpolate and args.max_gap is not None:
        raise VioGymError("needs --interpolate: without it poses pair by stamps within "
                          "--max-diff and this option would be ignored", field="--max-gap")
    for k, v in _DEFAULTS.items():
        if getattr(args, k) is None:
            setattr(args, k, v)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("gt", metavar="GT", help="ground-truth trajectory file or BAG:TOPIC")
    parser.add_argument("est", metavar="EST", help="estimated trajectory file or BAG:TOPIC")
    parser.add_argument("--align", choices=("se3", "sim3", "posyaw", "none"), default="se3",
                        help="alignment of the estimate (default: se3)")
    parser.add_argument("--n-align", type=_count, default=None, metavar="N",
                        help="fit the alignment on the first N pairs only")
    parser.add_argument("--max-diff", type=_non_negative, default=None, metavar="S",
                        help="largest time difference of an associated pair (s, default 0.01)")
    parser.add_argument("--offset", type=_finite, default=0.0, metavar="S",
                        help="time offset added to the estimate's stamps (s)")
    parser.add_argument("--interpolate", action="store_true",
                        help="interpolate the ground truth at the estimate's stamps")
    parser.add_argument("--max-gap", type=_non_negative, default=None, metavar="S",
                        help="with --interpolate: never bridge GT gaps longer than this "
                        "(s, default 1)")
    formats = ("auto", "tum", "euroc", "kitti", "bag")
    parser.add_argument("--format", choices=formats, default="auto",
                        help="layout of both files: tum 't x y z qx qy qz qw', euroc "
                        "'t x y z qw qx qy qz', kitti (default: told from the content)")
    parser.add_argument("--gt-format", choices=formats, default=None,
                        help="layout of GT (overrides --format)")
    parser.add_argument("--est-format", choices=formats, default=None,
                        help="layout of EST (overrides --format)")
    parser.add_argument("--time-unit", choices=("s", "ns"), default=None,
                        help="unit of the stamps of both files (default: told from header/values)")
    parser.add_argument("--kitti-project", action="store_true",
                        help="project KITTI rotation blocks onto SO(3) before scoring (evo does not)")
    parser.add_argument("--relation", choices=("trans", "rot", "both"), default="trans",
                        help="translation (m), rotation (deg) or both (default: trans)")
    parser.add_argument("--rpe", type=_positive, default=None, metavar="DELTA",
                        help="relative pose error over windows of DELTA instead of ATE")
    parser.add_argument("--delta-unit", choices=("m", "frames", "s"), default=None,
                        help="with --rpe: unit of the RPE window (default: m)")
    parser.add_argument("--all-pairs", action="store_true", help="with --rpe: use all pairs")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--plot", metavar="FILE", default=None,
                        help="save a figure (trajectories and error over time) to FILE")
    parser.add_argument("--overwrite", action="store_true",
                        help="let --plot replace a file vio-gym cannot prove it wrote")


def _load(spec: str, fmt: str, time_unit: str | None, project: bool):
    """(trajectory, whether it is KITTI), the file read once."""
    import numpy as np

    from vio_gym.trajectory_formats import detect_layout, read_trajectory

    tr = read_trajectory(spec, fmt, time_unit=time_unit, project_rotations=project)
    if fmt != "auto":
        return tr, fmt == "kitti"
    # KITTI poses are stamped 0, 1, 2, ...: only then can it be KITTI, and only then is
    # the file's layout looked at a second time
    maybe = tr.ns is None and np.array_equal(tr.t, np.arange(len(tr), dtype=np.float64))
    return tr, maybe and detect_layout(spec, fmt, time_unit=time_unit).format == "kitti"


def _pair_by_index(gt, est, gt_spec, est_spec):
    import numpy as np

    from vio_gym.errors import TrajectoryError
    from vio_gym.trajectory import Trajectory

    if len(gt) != len(est):
        raise TrajectoryError(
            f"KITTI poses pair by index, but {gt_spec} has {len(gt)} poses and {est_spec} "
            f"{len(est)}", file=est_spec)
    idx = np.arange(len(gt), dtype=np.float64)
    return Trajectory(idx, gt.T), Trajectory(idx, est.T)


def _plot_format(path) -> str:
    return str(path).rsplit(".", 1)[-1].lower() if "." in str(path) else "png"


def _check_plot_format(path) -> None:
    """Refuse an image type matplotlib cannot write before any work is done."""
    from matplotlib.backend_bases import FigureCanvasBase

    from vio_gym.errors import VioGymError

    known = FigureCanvasBase.get_supported_filetypes()
    if _plot_format(path) not in known:
        raise VioGymError(f"cannot write a {_plot_format(path)!r} figure; use one of "
                          f"{', '.join(sorted(known))}", file=path, field="--plot")


def _plot(path, result, title: str) -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vio_gym.atomic import atomic_write

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.5))
    ax0.plot(result.p_ref[:, 0], result.p_ref[:, 1], "k-", lw=1.2, label="ground truth")
    ax0.plot(result.p_est[:, 0], result.p_est[:, 1], "C1-", lw=1.0, label="estimate (aligned)")
    ax0.set_xlabel("x [m]")
    ax0.set_ylabel("y [m]")
    ax0.set_aspect("equal", adjustable="datalim")
    ax0.legend(loc="best")
    ax1.plot(result.t - result.t[0], result.errors, "C0-", lw=1.0)
    ax1.axhline(result.trans.rmse, color="C3", ls="--", lw=1, label=f"rmse {result.trans.rmse:.4f} m")
    ax1.set_xlabel("t [s]")
    ax1.set_ylabel("translation error [m]")
    ax1.legend(loc="best")
    fig.suptitle(title)
    fig.tight_layout()
    fmt = _plot_format(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=120)
    plt.close(fig)
    atomic_write(path, buf.getvalue())


def run(args: argparse.Namespace) -> int:
    from vio_gym.errors import TrajectoryError
    from vio_gym.metrics import ate, rpe

    _check_options(args)
    if args.plot:
        _check_plot_format(args.plot)
    from vio_gym.output_folder import guard_output_files

    # a missing folder is made only inside the current one; a user's file is not replaced
    outputs = guard_output_files(args, "plot", command="eval")
    gt, gt_kitti = _load(args.gt, args.gt_format or args.format, args.time_unit, args.kitti_project)
    est, est_kitti = _load(args.est, args.est_format or args.format, args.time_unit, args.kitti_project)
    max_diff, offset = args.max_diff, args.offset
    if gt_kitti or est_kitti:
        gt, est = _pair_by_index(gt, est, args.gt, args.est)
        max_diff, offset = 0.0, 0.0
    kw = dict(align=args.align, max_diff=max_diff, offset=offset, n_align=args.n_align,
              interpolate=args.interpolate, max_gap=args.max_gap)
    try:
        if args.rpe is not None:
            res = rpe(gt, est, delta=args.rpe, delta_unit=args.delta_unit,
                      all_pairs=args.all_pairs, **kw)
            name = f"RPE for delta = {args.rpe:g} ({args.delta_unit})"
        else:
            res = ate(gt, est, **kw)
            name = "APE"
    except TrajectoryError as exc:
        if exc.file is None:
            raise TrajectoryError(exc.message, file=f"{args.gt} vs {args.est}",
                                  field=exc.field) from None
        raise
    if args.json:
        import json

        print(json.dumps(res.to_dict(), indent=2))
    else:
        sections = {"trans": ("translation part (m)", res.trans),
                    "rot": ("rotation angle in degrees (deg)", res.rot)}
        keys = ("trans", "rot") if args.relation == "both" else (args.relation,)
        blocks = []
        for k in keys:
            label, stats = sections[k]
            blocks.append(f"{name} w.r.t. {label}\n{_TITLES[args.align]}\n\n{stats.format()}")
        print("\n\n".join(blocks))
        print(f"\n     pairs\t{res.n_pairs}")
    if args.plot:
        if args.rpe is not None:
            ares = ate(gt, est, **kw)
        else:
            ares = res
        with outputs:
            _plot(args.plot, ares, f"{args.est} vs {args.gt} — ATE rmse {ares.trans.rmse:.4f} m")
    return 0
