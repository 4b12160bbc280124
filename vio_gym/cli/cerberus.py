"""``vio-gym cerberus ...``: the CERBERUS catalog and its active-locomotion segments."""

from __future__ import annotations

import argparse

COMMAND = "cerberus"
HELP = "CERBERUS archive: cut active-locomotion segments by ground-truth speed, list seq0..seq7."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    seg = sub.add_parser("segments", help="cut active segments from ground truth and show the seq0..seq7 catalog")
    seg.add_argument("--archive", help="archive folder (default: $VIO_GYM_CERBERUS or the config file)")
    seg.add_argument("--ground-truth", "--gt", dest="gt", nargs="+",
                     help="cut these ground-truth files (TUM/CSV) instead of an archive")
    seg.add_argument("--min-speed", type=float, default=None, help="m/s (default 0.15)")
    seg.add_argument("--smooth", type=float, default=None, help="speed averaging window, s (default 2)")
    seg.add_argument("--max-gap", type=float, default=None, help="pauses bridged, s (default 5)")
    seg.add_argument("--min-duration", type=float, default=None, help="s (default 60)")
    seg.add_argument("--max-duration", type=float, default=None, help="s (default 240; 0: no cap)")
    seg.add_argument("--json", action="store_true", help="print JSON")
    lst = sub.add_parser("list", help="the archive's missions (sensor bags, ground truth, calibration) "
                                      "and the catalog's sequence names")
    lst.add_argument("--archive", help="archive folder (default: $VIO_GYM_CERBERUS or the config file)")
    lst.add_argument("--json", action="store_true", help="print JSON")


def _rule(args):
    from vio_gym.data.cerberus import SegmentRule
    from vio_gym.errors import check_number

    kw = {k: getattr(args, k) for k in ("min_speed", "smooth", "max_gap", "min_duration", "max_duration")
          if getattr(args, k) is not None}
    for k, v in kw.items():  # finite and not negative (0 is a valid bound: no gap, no cap)
        check_number(v, "--" + k.replace("_", "-"), low=0.0)
    if kw.get("max_duration") == 0:
        kw["max_duration"] = None
    return SegmentRule(**kw)


def run(args: argparse.Namespace) -> int:
    import json
    from dataclasses import asdict
    from pathlib import Path

    from vio_gym.data import cerberus

    if args.verb == "list":
        return _list(args)
    rule = _rule(args)
    out: dict = {"rule": asdict(rule), "segments": [], "catalog": []}
    if args.gt:
        from vio_gym.data.groundtruth import read_ground_truth

        by_robot = {}
        gts = {}
        for f in args.gt:
            name = Path(f).stem
            gts[name] = read_ground_truth(f)
            by_robot[name] = cerberus.cut_segments(gts[name], rule, robot=name)
            out["segments"].extend(s.to_dict() for s in by_robot[name])
        chosen = cerberus.select_sequences(by_robot)[: cerberus.N_SEQUENCES]
    else:
        root = cerberus.archive_root(args.archive)
        missions = cerberus.find_missions(root)
        out["missions"] = [m.to_dict() for m in missions]
        entries = cerberus.catalog(root, rule)
        chosen = [s for _m, s in entries]
        out["segments"] = [s.to_dict() for s in chosen]
        gts = None
    out["catalog"] = [{"name": f"cerberus/seq{i}"} | s.to_dict() for i, s in enumerate(chosen)]
    if not chosen:  # say why, and what to change
        if gts is None:
            from vio_gym.data.groundtruth import read_ground_truth

            gts = {m.robot: read_ground_truth(m.ground_truth) for m in missions}
        out["note"] = (f"no segment: {cerberus.shortfall(gts, rule)}; a shorter recording needs a "
                       "rule scaled to it (--min-duration, --smooth, --max-gap)")
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    r = rule
    print(f"rule: speed >= {r.min_speed} m/s (averaged over {r.smooth} s), pauses < {r.max_gap} s bridged, "
          f"length >= {r.min_duration} s, " + (f"capped at {r.max_duration} s" if r.max_duration else "no cap"))
    print(f"{'sequence':<16} {'robot':<16} {'t0':>16} {'t1':>16} {'dur s':>8} {'dist m':>8} {'v m/s':>6}")
    total = 0.0
    for c in out["catalog"]:
        total += c["duration"]
        print(f"{c['name']:<16} {c['robot']:<16} {c['t0']:>16.3f} {c['t1']:>16.3f} {c['duration']:>8.1f} "
              f"{c['distance']:>8.1f} {c['mean_speed']:>6.2f}")
    print(f"{len(out['catalog'])} sequences, {total / 60:.1f} min in total")
    if "note" in out:
        print(out["note"])
    return 0


def _list(args: argparse.Namespace) -> int:
    import json

    from vio_gym.data import cerberus
    from vio_gym.errors import SequenceError

    names = [f"cerberus/{n}" for n in cerberus.sequence_names()]
    try:
        root = cerberus.archive_root(args.archive)
    except SequenceError:
        if args.archive is not None:
            raise
        root = None  # not configured: the names only, as before
    missions = cerberus.find_missions(root) if root is not None else []
    if args.json:
        print(json.dumps({"archive": None if root is None else str(root),
                          "missions": [m.to_dict() for m in missions], "sequences": names}, indent=2))
        return 0
    if root is None:
        print("no CERBERUS archive configured (--archive, $VIO_GYM_CERBERUS or ~/.config/vio_gym/config.yaml)")
    else:
        print(f"archive {root}")

        def rel(p):
            return str(p.relative_to(root)) if root in p.parents else str(p)

        for m in missions:
            print(f"  {m.robot}")
            print(f"    sensor bags   {', '.join(rel(p) for p in m.bags)}")
            print(f"    ground truth  {rel(m.ground_truth)}")
            print(f"    calibration   {rel(m.calibration) if m.calibration else 'none found'}")
            if m.trajectories:
                print(f"    trajectories  {', '.join(rel(p) for p in m.trajectories)} (estimates: not read)")
            if m.other_bags:
                print(f"    other bags    {len(m.other_bags)} (point clouds, trajectory bags, other flavours)")
    if root is not None:  # names, not a promise: how many exist depends on the segment rule
        print("catalog names (which of them an archive yields: `vio-gym cerberus segments`):")
    for n in names:
        print(n)
    return 0
