"""``vio-gym inspect BAG``: topics, types, counts, rates, and a proposed topic map."""

from __future__ import annotations

import argparse

COMMAND = "inspect"
HELP = "List a ROS bag's topics (type, count, rate, image size) and propose a topic map."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", nargs="+", help="bag file(s), folder of split .bag files, glob, ROS 2 folder or .mcap")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


#: messages of a topic read for its rate (a burst or a gap at the start cannot fool a median)
RATE_SAMPLE = 400


def _stamp_ns(msg, record_ns: int) -> int:
    header = getattr(msg, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return int(record_ns)  # messages without a header (TF): their record time
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def rate_of(stamps_ns: list[int]) -> float | None:
    """Messages per second from message stamps: one over the median positive step."""
    import numpy as np

    steps = np.diff(np.asarray(stamps_ns, dtype=np.int64))
    steps = steps[steps > 0]
    if steps.size == 0:
        return None
    return round(1e9 / float(np.median(steps)), 2)


def inspect_bag(paths_spec) -> dict:
    """Summary of a bag: ``{"paths", "duration", "topics": [...], "proposed": map|None, "notes"}``.

    Rates come from the ``header.stamp`` of each topic's first :data:`RATE_SAMPLE` messages
    (record times for messages without a header), the same way for ROS 1, ROS 2 sqlite3
    and MCAP; image topics also give their size and encoding, 16-bit ones the bit depth
    their first frame shows (``bits``: 12-bit data in ``mono16`` says ``12-bit``).
    """
    from vio_gym.data.rosbag.messages import IMAGE_TYPES, decode_image, image_peak, mono16_depth
    from vio_gym.data.rosbag.reader import describe_paths, open_reader, resolve_paths
    from vio_gym.data.rosbag.topics import PRESETS, propose_topic_map
    from vio_gym.errors import BagError, VioGymError

    paths = resolve_paths(paths_spec[0] if len(paths_spec) == 1 else paths_spec)
    where = describe_paths(paths)
    reader = open_reader(paths)
    try:
        duration = max(reader.duration / 1e9, 1e-9) if reader.message_count else 0.0
        rows = []
        for name, info in sorted(reader.topics.items()):
            row = {"topic": name, "type": info.msgtype, "count": info.msgcount, "rate_hz": None}
            stamps: list[int] = []
            try:
                for conn, rec, raw in reader.messages(connections=info.connections):
                    msg = reader.deserialize(raw, conn.msgtype)
                    stamps.append(_stamp_ns(msg, rec))
                    if not stamps[1:] and info.msgtype in IMAGE_TYPES:
                        if info.msgtype == "sensor_msgs/msg/Image":
                            row["encoding"] = str(msg.encoding)
                        else:
                            row["format"] = str(msg.format)
                        try:
                            img = decode_image(msg, conn.msgtype, topic=name, file=where)
                            row["size"] = f"{img.shape[1]}x{img.shape[0]}"
                            peak = image_peak(msg, conn.msgtype, topic=name, file=where)
                            if peak is not None:  # 16-bit data: the depth its first frame shows
                                row["bits"] = f"{mono16_depth(peak)[0]}-bit (first frame's largest value {peak})"
                        except VioGymError as exc:
                            row["problem"] = exc.message
                    if len(stamps) >= RATE_SAMPLE:
                        break
            except VioGymError:
                raise
            except Exception as exc:
                raise BagError(f"cannot read messages ({exc}); is the file truncated?", file=where, field=name) from None
            row["rate_hz"] = rate_of(stamps)
            rows.append(row)
        types = {r["topic"]: r["type"] for r in rows}
        proposed, notes = propose_topic_map(types)
        presets = [k for k, tm in PRESETS.items() if all(
            t in types or f"{t}/compressed" in types for t in (tm.cam0, tm.cam1, tm.imu) if t)]
        return {"paths": [str(p) for p in paths], "duration": round(duration, 3),
                "messages": reader.message_count, "topics": rows,
                "proposed": proposed.to_dict() if proposed else None,
                "matching_presets": presets, "notes": notes}
    finally:
        reader.close()


def run(args: argparse.Namespace) -> int:
    import json

    import yaml

    rep = inspect_bag(args.bag)
    if args.json:
        print(json.dumps(rep, indent=2))
        return 0
    print(f"bag: {', '.join(rep['paths'])}")
    print(f"duration: {rep['duration']:.3f} s, {rep['messages']} messages")
    w = max([len(r["topic"]) for r in rep["topics"]] + [5])
    print(f"{'topic':<{w}}  {'type':<36} {'count':>8} {'rate Hz':>9}  details")
    for r in rep["topics"]:
        det = " ".join(str(r[k]) for k in ("size", "encoding", "bits", "format", "problem") if k in r)
        rate = "" if r["rate_hz"] is None else f"{r['rate_hz']:.2f}"
        print(f"{r['topic']:<{w}}  {(r['type'] or '?').replace('/msg/', '/'):<36} {r['count']:>8} {rate:>9}  {det}")
    if rep["matching_presets"]:
        print(f"\nmatching presets: {', '.join(rep['matching_presets'])}")
    if rep["proposed"]:
        print("\nproposed topic map (pass as topics= or put under 'topics:' in a sidecar):")
        print(yaml.safe_dump({"topics": rep["proposed"]}, sort_keys=False).rstrip())
    else:
        print("\nno topic map could be proposed")
    for n in rep["notes"]:
        print(f"note: {n}")
    return 0
