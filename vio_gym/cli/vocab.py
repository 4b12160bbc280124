"""``vio-gym vocab build|path``: the DBoW2 ORB vocabulary ORB-SLAM3 needs."""

from __future__ import annotations

import argparse

COMMAND = "vocab"
HELP = "build (and cache) the ORB vocabulary for ORB-SLAM3, or print where it is"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="verb", required=True)
    b = sub.add_parser("build", help="train a DBoW2 vocabulary from synthetic-tunnel frames (+ your sequences)")
    b.add_argument("--sequence", action="append", default=None, metavar="ID",
                   help="training sequence id (repeatable; default: synthetic/tunnel and synthetic/winding),"
                        " e.g. euroc:/data/MH_01 or bag:/data/run.bag")
    b.add_argument("--add-sequence", action="append", default=[], metavar="ID",
                   help="a sequence of yours added to the default synthetic ones (repeatable)")
    b.add_argument("--frames", type=int, default=60, help="frames per sequence (default 60)")
    b.add_argument("--seed", type=int, action="append", default=None,
                   help="synthetic seed(s) (default 101: not the evaluation seed 0)")
    b.add_argument("--duration", type=float, default=60.0, help="synthetic sequence duration (s)")
    b.add_argument("-k", type=int, default=10, help="branching factor (default 10)")
    b.add_argument("-L", "--levels", type=int, default=5, help="depth (default 5; ORB-SLAM3 prefers >= 5)")
    b.add_argument("--both-cameras", action="store_true", help="train on cam1 too")
    b.add_argument("-o", "--out", default=None, help="write here instead of the cache")
    p = sub.add_parser("path", help="print the cached default vocabulary's path (exit 2 if not built)")
    p.add_argument("-k", type=int, default=10)
    p.add_argument("-L", "--levels", type=int, default=5)


def run(args: argparse.Namespace) -> int:
    from vio_gym_adapters.orbslam3.vocabulary import (
        VocabularySource,
        build_vocabulary,
        default_vocabulary_path,
        resolve_vocabulary,
    )

    if args.verb == "path":
        print(resolve_vocabulary(build=False, k=args.k, levels=args.levels))
        return 0
    from vio_gym.errors import VioGymError, check_number

    for flag, value, low in (("--frames", args.frames, 1), ("-k", args.k, 2), ("--levels", args.levels, 1)):
        if value < low:
            raise VioGymError(f"must be >= {low}, got {value}", field=flag)
    check_number(args.duration, "--duration", low=0.0, low_open=True)
    for seed in args.seed or ():
        if seed < 0:
            raise VioGymError(f"must be >= 0, got {seed}", field="--seed")
    default = VocabularySource()
    sequences = tuple(args.sequence) if args.sequence else default.sequences
    source = VocabularySource(
        sequences=sequences + tuple(args.add_sequence),
        sequence_options=(("duration", args.duration),),
        seeds=tuple(args.seed) if args.seed else default.seeds,
        frames_per_sequence=args.frames,
        both_cameras=args.both_cameras,
    )
    cached = default_vocabulary_path(source, k=args.k, levels=args.levels)
    if args.out is None and cached.is_file():
        print(f"cached: {cached}")
        return 0
    path = build_vocabulary(source, k=args.k, levels=args.levels, out=args.out, progress=print)
    print(path)
    return 0
