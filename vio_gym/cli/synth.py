"""``vio-gym synth PRESET --out DIR``: write a synthetic tunnel sequence to a folder.

Layout of DIR (all times in seconds on the sequence clock)::

    cam0/000000.png ...   left images, mono8 PNG, one per frame index
    cam1/000000.png ...   right images
    frames.csv            index,t           frame index and timestamp
    imu.csv               t,wx,wy,wz,ax,ay,az   rad/s and m/s^2 in the IMU frame
    groundtruth.txt       TUM: t x y z qx qy qz qw, poses T_W_G at 200 Hz
    calibration.yaml      vio_gym calibration (Calibration.to_yaml), the true one
    sequence.yaml         id, preset, seed, duration, options and parameters
    .vio_gym_output       manifest: every file above with its SHA-256 (what --force may delete)

The folder is written under a temporary name and renamed into place when complete, so
DIR either does not exist or holds the whole sequence. An existing DIR is refused;
``--force`` replaces it only if it holds nothing but the files vio-gym wrote, unchanged
(the manifest's hashes: a file the user added or edited stops it, and stays), and never
the current folder, a parent of it or the home folder (:mod:`vio_gym.output_folder`). A
missing parent folder of DIR is created only inside the current folder.

``--layout cerberus`` writes instead a CERBERUS-faithful archive (one folder per robot:
split ROS 1 sensor bags with four Alphasense camera topics, the vendor calibration with a
rolled second camera, ground truth only at 10 Hz LiDAR times as ``gt_ros1.bag`` /
``gt_ros2.bag``, the ``CompSLAM``/``CompSLAM_post``/``M3RM`` trajectory folders; see
:mod:`vio_gym.data.cerberus_archive`). Defaults there: 8 s per robot at 360x270.
"""

from __future__ import annotations

import argparse

COMMAND = "synth"
HELP = "Write a synthetic subterranean sequence (images, IMU, ground truth, calibration) to a folder."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("preset", help="preset: tunnel, straight, winding or dark")
    parser.add_argument("--out", required=True, help="output folder (must not exist)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds (default 60; 8 per robot with --layout cerberus)")
    parser.add_argument("--layout", choices=("folder", "cerberus"), default="folder",
                        help="folder: images, CSV and TUM (default); cerberus: a CERBERUS-faithful archive")
    parser.add_argument("--robots", type=int, default=2, help="--layout cerberus: number of robots (default 2)")
    parser.add_argument("--calibration", default=None,
                        help="render the rig of this vio_gym calibration YAML instead of the preset's")
    parser.add_argument("--no-imu-noise", action="store_true", help="exact IMU (no white noise, no random walk)")
    parser.add_argument("--no-imu-bias", action="store_true", help="no constant IMU biases")
    parser.add_argument("--no-image-noise", action="store_true", help="noise-free images")
    parser.add_argument("--gt-frame", choices=("body", "offset"), default="body",
                        help="ground-truth frame G: the IMU frame, or an offset mount (T_B_G != I)")
    parser.add_argument("--param", "-p", action="append", default=[], metavar="KEY=VALUE",
                        help="override a preset parameter, e.g. -p light_power=0.5 (repeatable)")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing output folder that vio-gym synth wrote (never any other)")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress output")


def run(args: argparse.Namespace) -> int:
    import shutil
    import sys
    import tempfile
    from pathlib import Path

    import cv2
    import numpy as np
    import yaml

    from vio_gym.data.synthetic import open_sequence, sequence_names
    from vio_gym.errors import SequenceError, check_number
    from vio_gym.output_folder import (
        check_parent,
        check_replaceable,
        replace_folder,
        write_manifest,
    )
    from vio_gym.yaml_input import parse_key_values

    if args.preset not in sequence_names():
        raise SequenceError(
            f"unknown synthetic preset {args.preset!r}; known: {', '.join(sequence_names())}",
            field="preset")
    check_number(args.duration, "--duration", error=SequenceError, low=0.0, low_open=True, optional=True)
    if args.seed < 0:
        raise SequenceError(f"must be >= 0, got {args.seed}", field="--seed")
    out = Path(args.out)
    replace = check_replaceable(out, force=args.force, error=SequenceError)
    check_parent(out, option="--out", error=SequenceError)
    if args.layout == "cerberus":
        return _cerberus(args, out, replace)
    if args.duration is None:
        args.duration = 60.0
    seq = open_sequence(
        args.preset, seed=args.seed, duration=args.duration,
        imu_noise=not args.no_imu_noise, imu_bias=not args.no_imu_bias,
        image_noise=not args.no_image_noise, gt_frame=args.gt_frame,
        calibration=args.calibration, **parse_key_values(args.param, field="--param", error=SequenceError))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        for cam in ("cam0", "cam1"):
            (tmp / cam).mkdir()
        n = len(seq)
        for i in range(n):
            left, right = seq.images(i)
            for cam, img in (("cam0", left), ("cam1", right)):
                ok, buf = cv2.imencode(".png", img)
                if not ok:  # pragma: no cover - OpenCV failure
                    raise SequenceError(f"PNG encoding failed for frame {i}", field=cam)
                (tmp / cam / f"{i:06d}.png").write_bytes(buf.tobytes())
            if not args.quiet and (i % 100 == 0 or i == n - 1):
                print(f"\rframes {i + 1}/{n}", end="", file=sys.stderr, flush=True)
        if not args.quiet:
            print(file=sys.stderr)
        ft = seq.frame_times
        np.savetxt(tmp / "frames.csv", np.column_stack([np.arange(n), ft]),
                   fmt=["%d", "%.9f"], delimiter=",", header="index,t", comments="")
        np.savetxt(tmp / "imu.csv", seq.imu, fmt="%.9f", delimiter=",",
                   header="t,wx,wy,wz,ax,ay,az", comments="")
        seq.ground_truth.to_tum(tmp / "groundtruth.txt")
        seq.calibration.to_yaml(tmp / "calibration.yaml")
        desc = seq.describe()
        desc["params"] = seq.params.to_dict()
        (tmp / "sequence.yaml").write_text(yaml.safe_dump(desc, sort_keys=False), encoding="utf-8")
        write_manifest(tmp, "synth")
        if replace:
            replace_folder(tmp, out, error=SequenceError)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        seq.close()
    if not args.quiet:
        print(f"wrote {seq.id} ({n} frames, {seq.duration:.2f} s) to {out}")
    return 0


def _cerberus(args: argparse.Namespace, out, replace: bool) -> int:
    import shutil
    import sys

    from vio_gym.data.cerberus_archive import ArchiveSpec, print_progress, write_cerberus_archive
    from vio_gym.errors import SequenceError
    from vio_gym.output_folder import replace_folder, write_manifest
    from vio_gym.yaml_input import parse_key_values

    params = parse_key_values(args.param, field="--param", error=SequenceError)
    unknown = sorted(set(params) - {"width", "height", "standstill", "lidar_rate", "lidar_offset", "splits"})
    if unknown:
        raise SequenceError(f"not a parameter of --layout cerberus: {unknown}; known: width, height, "
                            "standstill, lidar_rate, lidar_offset, splits", field="--param")
    if args.robots < 1 or args.robots > 8:
        raise SequenceError(f"must be 1..8, got {args.robots}", field="--robots")
    spec = ArchiveSpec(robots=tuple(f"anymal_{k + 1}" for k in range(args.robots)),
                       duration=8.0 if args.duration is None else args.duration, preset=args.preset,
                       seed=args.seed, **params)
    progress = None if args.quiet else print_progress
    if replace:  # --force on a folder vio-gym wrote: the archive is written beside, then swapped in
        tmp = out.with_name(f".{out.name}.replaced")
        if tmp.exists() or tmp.is_symlink():
            raise SequenceError("is in the way of the replacement archive (a folder left by an interrupted "
                                "--force?); remove it yourself", file=tmp)
        try:
            write_cerberus_archive(tmp, spec, progress=progress)
            write_manifest(tmp, "synth")
            replace_folder(tmp, out, error=SequenceError)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)  # the new archive we made beside, never out
            raise
    else:
        write_cerberus_archive(out, spec, progress=progress)
        write_manifest(out, "synth")
    if not args.quiet:
        print(file=sys.stderr)
        print(f"wrote a CERBERUS-layout archive ({args.robots} robots, {spec.duration:g} s each) to {out}")
    return 0
