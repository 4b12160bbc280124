"""The malformed-input fuzz: mutations of every bundled scenario through ``vio-gym sweep``
and bad command lines across the verbs, each judged as refused in one line (exit 2,
naming the file or flag, nothing written) or accepted and valid.

Mutations (``tests/scenario_fuzz.py``): each key of each bundled scenario (made runnable
here: archive sequences -> 2 s of the synthetic tunnel, estimators not built dropped)
and of the level table they use is dropped, retyped, made falsy, huge (1e300, 2**63,
10**400), negative, tiny, NaN or infinite, nested 1200 deep, swapped for a list or a
mapping, written twice; plus whole-file breakage. A deterministic selection takes every
(file, kind) before any twice. Each goes through ``sweep --dry-run`` and, when refused,
``sweep --out`` (no folder may appear); an accepted one must give runs a sweep can
store (JSON without NaN, SQLite integers, a timeout a wait can take, >= 10 frames) and
must not be what the key's absence gives when its value is a falsy one of another type.

The command lines: every typed option of every verb with NaN, infinities, text, empty,
and 2**63 where a seed or a count is stored, and bad positionals (missing, wrong kind of
file). ``--before COMMIT`` runs the same fuzz on the code of an older commit too (its
tree from ``git archive``; the oracle stays this one).

Run: ``python bench/bench_fuzz.py [--mutations 600] [--before f90e6b9] [--dry-run]``
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))
from sections import ROOT, bench_arguments, publish, table  # noqa: E402

#: the commit before the validation of issue 26 part 4a
BEFORE = "f90e6b9"


def fuzz(n: int, seed: int, cli_too: bool = True) -> dict:
    """Run both fuzzes (the scenarios only unless ``cli_too``) with the ``vio_gym`` this
    process imports; every outcome as JSON."""
    import scenario_fuzz as F

    t0 = time.process_time()
    mutations = F.all_mutations()
    chosen = F.select(mutations, n, seed)
    work = Path(tempfile.mkdtemp(prefix="vio_gym_fuzz_"))
    os.environ.setdefault("VIO_GYM_CACHE", str(work / "vio_gym_cache"))
    scen = []
    for m in chosen:
        o = F.judge(m, work / "m")
        scen.append({"base": m.base + (" (level table)" if m.on_levels else ""),
                     "kind": m.kind.split("=")[0], "id": m.id, "verdict": o.verdict, "detail": o.detail})
    t1 = time.process_time()
    cli: list[dict] = []
    for argv, needle in F.cli_cases() if cli_too else ():
        folder = F.cli_folder(work / "cli") if not cli else work / "cli"
        verdict, line = F.judge_cli(argv, needle, folder)
        cli.append({"verb": verb_of(argv), "argv": argv, "verdict": verdict, "line": line})
    return {"available": len(mutations), "scenario": scen, "cli": cli,
            "cpu_scenario": t1 - t0, "cpu_cli": time.process_time() - t1}


def verb_of(argv: list[str]) -> str:
    """``search worst``, ``sweep``: the verb words of a command line."""
    if argv[0] in ("cerberus", "search", "vocab", "cache") and len(argv) > 1:
        return f"{argv[0]} {argv[1]}"
    return argv[0]


def fuzz_at(commit: str, n: int, seed: int) -> dict:
    """:func:`fuzz` of the scenarios on the code of ``commit`` (its vio_gym and adapters
    first on the path; the command lines are left out: an old ``search --seeds 2**63``
    would run for ever), in a process limited to 8 GB of memory."""
    tree = Path(tempfile.mkdtemp(prefix="vio_gym_fuzz_tree_"))
    archive = subprocess.run(["git", "archive", commit], cwd=ROOT, capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    out = tree / "fuzz.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tree), str(tree / "adapters")])}
    subprocess.run([sys.executable, __file__, "--worker", str(out), "--mutations", str(n), "--seed", str(seed)],
                   env=env, check=True, cwd=tree)
    return {**json.loads(out.read_text()), "commit": commit}


BAD = ("traceback", "not-one-line", "unnamed-file", "unnamed", "wrote-output", "accepted-but-invalid")


def summary_rows(result: dict) -> dict[str, int]:
    s = collections.Counter(r["verdict"] for r in result["scenario"])
    c = collections.Counter(r["verdict"] for r in result["cli"])
    return {"scenario": s, "cli": c}


def body(now: dict, before: dict | None, n: int, seed: int) -> str:
    import scenario_fuzz as F

    lines = ["## Malformed input: scenario mutations and bad command lines (`bench/bench_fuzz.py`)", ""]
    lines.append(
        f"{len(now['scenario'])} of the {now['available']} mutations of the {len(F.bundled())} bundled scenarios "
        f"and their level table (selection seed {seed}: every file and kind before any twice), each through "
        f"`vio-gym sweep --dry-run` and, when refused, `vio-gym sweep --out` (no folder may appear); "
        f"{len(now['cli'])} bad command lines over {len({r['verb'] for r in now['cli']})} verbs. "
        f"CPU in this process: {now['cpu_scenario']:.0f} s (scenarios), {now['cpu_cli']:.0f} s (command lines).")
    lines.append("")
    verdicts = ["refused", "accepted", *BAD]

    def count(result: dict, part: str, v: str) -> int:
        return sum(1 for x in result[part] if x["verdict"] == v)

    header = ["verdict", "scenario mutations", "command lines"]
    if before:
        header = ["verdict", "scenario mutations", f"the same mutations at {before['commit']}", "command lines"]
    rows = []
    for v in verdicts:
        row = [v, count(now, "scenario", v)] + ([count(before, "scenario", v)] if before else []) + [
            count(now, "cli", v)]
        if sum(row[1:]):
            rows.append(row)
    lines += [table(header, rows), ""]
    lines.append("`accepted-but-invalid`: accepted, then something a sweep does later breaks (a spec with NaN, an "
                 "integer SQLite cannot store, a timeout no wait can take, fewer than 10 frames), or a falsy value "
                 "of another type (`0`, `false`, `\"\"`, `[]` for a mapping) gave the runs of the key's absence.")
    lines.append("")
    by_kind: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for r in now["scenario"]:
        by_kind[r["kind"]][r["verdict"] if r["verdict"] in ("refused", "accepted") else "defect"] += 1
    rows = [[k, c["refused"], c["accepted"], c["defect"]] for k, c in sorted(by_kind.items())]
    lines += ["Scenario mutations by kind (now):", "", table(["kind", "refused", "accepted", "defect"], rows), ""]
    by_verb: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for r in now["cli"]:
        by_verb[r["verb"]][r["verdict"] if r["verdict"] in ("refused", "accepted") else "defect"] += 1
    rows = [[f"`{k}`", c["refused"], c["accepted"], c["defect"]] for k, c in sorted(by_verb.items())]
    lines += ["Command lines by verb (now):", "", table(["verb", "refused", "accepted", "defect"], rows), ""]
    odd = [r for r in now["scenario"] if r["verdict"] in BAD] + [r for r in now["cli"] if r["verdict"] != "refused"]
    if odd:
        lines += ["Not refused now (each a finding):", ""]
        for r in odd[:40]:
            what = r.get("id") or " ".join(r["argv"])
            lines.append(f"- {r['verdict']}: `{what}`: {(r.get('detail') or r.get('line') or '')[:160]}")
        lines.append("")
    if before:
        bad = [r for r in before["scenario"] if r["verdict"] in BAD]
        kinds = collections.Counter(f"{r['verdict']} ({r['kind']})" for r in bad)
        lines += [f"At {before['commit']} the same scenario mutations gave {len(bad)} defects: "
                  + ", ".join(f"{k} {v}" for k, v in kinds.most_common(12)) + ".", ""]
        for r in bad[:12]:
            lines.append(f"- {r['verdict']}: `{r['id']}`: {r['detail'][:140]}")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--mutations", type=int, default=600)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--before", default=BEFORE, help="also fuzz the code of this commit ('' for none)")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    bench_arguments(ap)
    args = ap.parse_args()
    if args.worker:  # an older commit's code: bounded, since it may try to allocate anything
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (8 << 30, 8 << 30))
        sys.path[:0] = os.environ["PYTHONPATH"].split(os.pathsep)  # before ROOT, which sections put first
        import vio_gym

        tree = Path(os.environ["PYTHONPATH"].split(os.pathsep)[0])
        assert Path(vio_gym.__file__).resolve().is_relative_to(tree.resolve()), vio_gym.__file__
        Path(args.worker).write_text(json.dumps(fuzz(args.mutations, args.seed, cli_too=False)))
        return
    now = fuzz(args.mutations, args.seed)
    before = fuzz_at(args.before, args.mutations, args.seed) if args.before else None
    publish("fuzz", body(now, before, args.mutations, args.seed), args, script=__file__, synthetic=False)


if __name__ == "__main__":
    main()
