"""``vio-gym repair OUT [--verify]``: check a results folder, and make it consistent.

What a results folder holds is checked against what its records say: each record's own
SHA-256 (an edited metric, status or spec), the type of every field readers use, the
file names it gives (plain files of its run folder: no ``..``, no absolute path, no
symbolic link), the size and SHA-256 of each of its trajectory files, and the index's
agreement with the records.
"""

from __future__ import annotations

import argparse

COMMAND = "repair"
HELP = "check a results folder (records, their SHA-256, trajectories, index) and repair it; --verify only checks"

EPILOG = """\
without --verify (takes the folder's writer lock, like a sweep):
  - a record that cannot be read or trusted, and a record whose trajectory files are
    missing or damaged, is moved to OUT/corrupt/ with its files: its run is re-queued
    (the next 'vio-gym sweep' runs it again); nothing a record names is deleted;
  - the index is rewritten from the records that check out;
  - temporary files of interrupted writes and trajectory files no record names (a run
    killed before its record) are removed; a user's own files are never touched.

exit codes:
  0  the folder is clean (nothing found, nothing changed)
  1  problems found: with --verify listed, nothing changed; without it listed and fixed
  2  bad input: OUT is not a results folder, holds a symbolic link where its own folders
     belong, or another sweep is writing it (one line says why; nothing is changed)
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EPILOG
    parser.add_argument("out", help="results folder written by 'vio-gym sweep'")
    parser.add_argument("--verify", action="store_true",
                        help="only check: list every problem, change nothing (exit 1 if any)")


def run(args: argparse.Namespace) -> int:
    from vio_gym.sweep.store import ResultStore

    with ResultStore(args.out) as reader:  # refuses a folder that is not a results folder
        root = reader.root
    if args.verify:
        with ResultStore(root) as store:
            found = store.verify()
        for line in found.problems:
            print(f"problem: {line}")
        note = (f"; {found.unsealed} records of an older version carry no SHA-256 of their own (their "
                "metrics cannot be checked)") if found.unsealed else ""
        print(f"verify: {found.checked} records, {found.verified} check out, {len(found.problems)} problems"
              f"{note} -> {root}")
        return 1 if found.problems else 0
    store = ResultStore(root, create=True)
    with store, store.lock():
        done = store.repair(verify=True)
    for line in done.messages():
        print(f"repair: {line}")
    removed = done.temporary + done.orphans
    print(f"repair: {len(done.requeued) + len(done.set_aside)} runs re-queued, {done.indexed} index rows "
          f"written, {done.unindexed} dropped, {removed} leftover files of interrupted runs removed -> {root}")
    return 1 if done.changed else 0
