"""``vio-gym export SEQUENCE OUT``: write any sequence as an EuRoC folder or a ROS 1 / ROS 2 bag.

OUT must not exist (nothing is ever overwritten); a missing parent folder of OUT is made
only inside the current folder (:func:`vio_gym.output_folder.check_parent`).
"""

from __future__ import annotations

import argparse

COMMAND = "export"
HELP = "Write a sequence (synthetic/tunnel, bag:PATH, euroc:PATH, cerberus/seqK) as EuRoC or a ROS bag."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("sequence", help="sequence id or scheme path")
    parser.add_argument("out", help="output folder (euroc, ros2) or .bag file (ros1); must not exist")
    parser.add_argument("--format", choices=("euroc", "ros1", "ros2"), default="euroc")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="ROS 2 storage")
    parser.add_argument("--images", choices=("raw", "png", "jpeg"), default="raw", help="bag image messages")
    parser.add_argument("--compression", choices=("lz4", "bz2"), default=None, help="ROS 1 chunk compression")
    parser.add_argument("--topics", default="cerberus", help="topic preset (cerberus, euroc)")
    parser.add_argument("--option", "-o", action="append", default=[], metavar="KEY=VALUE",
                        help="sequence option (YAML value), e.g. -o duration=10")


def run(args: argparse.Namespace) -> int:
    from vio_gym.data import open_sequence
    from vio_gym.data.export import export_bag, export_euroc
    from vio_gym.errors import SequenceError
    from vio_gym.output_folder import check_parent
    from vio_gym.yaml_input import parse_key_values

    check_parent(args.out, option="OUT", error=SequenceError)
    opts = parse_key_values(args.option, field="--option", error=SequenceError)
    seq = open_sequence(args.sequence, **opts)
    try:
        if args.format == "euroc":
            out = export_euroc(seq, args.out)
        else:
            out = export_bag(seq, args.out, ros_version=1 if args.format == "ros1" else 2, storage=args.storage,
                             image_format=args.images, compression=args.compression, topics=args.topics)
    finally:
        seq.close()
    print(f"wrote {out} ({len(seq)} frames, {seq.imu.shape[0]} IMU samples)")
    return 0
