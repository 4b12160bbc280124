"""``vio-gym cache info|prune``: what the frame cache holds, and emptying it.

The frame cache (``$VIO_GYM_CACHE``, default ``~/.cache/vio_gym``) keeps decoded and
rendered frames so a sweep pays decoding once; ``$VIO_GYM_CACHE_MAX`` caps it (least
recently used entries evicted). ``prune`` removes entries (all of them by default, or
down to ``--max SIZE``); the ORB vocabulary kept in the same folder is not a frame entry
and stays. Only what vio_gym can prove it wrote is deleted
(:mod:`vio_gym.data.frame_cache`): ``prune`` in a folder vio_gym did not make its cache
deletes nothing (exit 2), and an entry holding a file that is not its own is kept (``info``
marks it "kept").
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
        ROOT_MARKER,
        cache_entries,
        cache_max,
        cache_root,
        cache_root_owned,
        claim_cache_root,
        default_cache_root,
        parse_size,
        prune_cache,
    )
    from vio_gym.errors import StoreError

    root = cache_root()
    if root.is_dir() and root == default_cache_root():
        claim_cache_root(root)  # the default folder is vio-gym's by its name
    owned_root = cache_root_owned(root)
    if args.verb == "prune":
        limit = parse_size(args.max, field="--max")
        if not root.is_dir():
            print(f"evicted 0 entries (0 B); {root} does not exist")
            return 0
        if not owned_root:
            raise StoreError(f"is not a folder vio-gym made for its cache (no {ROOT_MARKER} of its own): prune "
                             "deletes nothing here (check VIO_GYM_CACHE)", file=root)
        evicted = prune_cache(0 if limit is None else limit, root)
        freed = sum(e.used_bytes for e in evicted)
        entries = cache_entries(root, details=True)
        left = sum(e.used_bytes for e in entries)
        kept = [e for e in entries if not e.owned]
        note = (f" ({len(kept)} entries kept: they hold files vio-gym cannot prove it wrote)" if kept else "")
        print(f"evicted {len(evicted)} entries ({_size(freed)}); {_size(left)} left in {root}{note}")
        return 0
    cap = cache_max()
    entries = cache_entries(root, details=True)
    total = sum(e.used_bytes for e in entries)
    if args.json:
        print(json.dumps({"root": str(root), "owned": owned_root, "max_bytes": cap, "used_bytes": total,
                          "entries": [e.to_dict() for e in entries]}, indent=1))
        return 0
    print(f"cache  {root}" + ("" if owned_root or not root.exists() else
                              "  (not a folder vio-gym made for its cache: nothing in it is deleted)"))
    print(f"cap    {'none' if cap is None else _size(cap)} (VIO_GYM_CACHE_MAX)")
    print(f"used   {_size(total)} in {len(entries)} entries")
    for e in entries:
        what = ", ".join(f"{k}={v}" for k, v in e.meta.items() if isinstance(v, (str, int, float)))[:60]
        print(f"  {e.namespace}/{e.key}  {_size(e.used_bytes):>10}  {e.filled}/{e.count} frames  "
              f"used {time.strftime('%Y-%m-%d %H:%M', time.localtime(e.last_used))}  {what}"
              + ("" if e.owned else "  kept: not provably vio-gym's"))
    return 0
