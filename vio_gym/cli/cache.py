"""``vio-gym cache info|prune``: what the frame cache holds, and emptying it.

The frame cache (``$VIO_GYM_CACHE``, default ``~/.cache/vio_gym``) keeps decoded and
rendered frames so a sweep pays decoding once; ``$VIO_GYM_CACHE_MAX`` caps it (least
recently used entries evicted). ``prune`` removes entries (all of them by default, or
down to ``--max SIZE``); the ORB vocabulary kept in the same folder is not a frame entry
and stays.
"""

from __future__ import annotations

import argparse

COMMAND = "cache"
HELP = "show (info) or empty (prune) the frame cache"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    info = sub.add_parser("info", help="the cache folder, its cap and its entries (least recently used first)")
    info.add_argument("--json", action="store_true", help="print JSON")
    prune = sub.add_parser("prune", help="evict entries, least recently used first (default: all)")
    prune.add_argument("--max", default="0", metavar="SIZE",
                       help="keep at most SIZE (e.g. 500M, 2G; default 0: empty the cache)")


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"  # pragma: no cover


def run(args: argparse.Namespace) -> int:
    import json
    import time

    from vio_gym.data.frame_cache import (
        cache_entries,
        cache_max,
        cache_root,
        parse_size,
        prune_cache,
    )

    root = cache_root()
    if args.verb == "prune":
        limit = parse_size(args.max, field="--max")
        evicted = prune_cache(0 if limit is None else limit, root)
        freed = sum(e.used_bytes for e in evicted)
        left = sum(e.used_bytes for e in cache_entries(root))
        print(f"evicted {len(evicted)} entries ({_size(freed)}); {_size(left)} left in {root}")
        return 0
    cap = cache_max()
    entries = cache_entries(root, details=True)
    total = sum(e.used_bytes for e in entries)
    if args.json:
        print(json.dumps({"root": str(root), "max_bytes": cap, "used_bytes": total,
                          "entries": [e.to_dict() for e in entries]}, indent=1))
        return 0
    print(f"cache  {root}")
    print(f"cap    {'none' if cap is None else _size(cap)} (VIO_GYM_CACHE_MAX)")
    print(f"used   {_size(total)} in {len(entries)} entries")
    for e in entries:
        what = ", ".join(f"{k}={v}" for k, v in e.meta.items() if isinstance(v, (str, int, float)))[:60]
        print(f"  {e.namespace}/{e.key}  {_size(e.used_bytes):>10}  {e.filled}/{e.count} frames  "
              f"used {time.strftime('%Y-%m-%d %H:%M', time.localtime(e.last_used))}  {what}")
    return 0
