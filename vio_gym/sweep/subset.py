"""The run filter: a stated subset of a scenario's runs (``vio-gym sweep --only --fraction``).

``only`` keeps the runs that match every key given (several values of one key: any of
them); the keys:

``estimator``
    an estimator's label or name (wildcards: ``orb*``);
``sequence``
    a sequence id (wildcards: ``synthetic/*``);
``protocol``
    a protocol's name, or ``baseline`` (the unperturbed runs alone); the baseline runs
    of the estimators, sequences and seeds kept always stay: they are every protocol's
    reference;
``parameter``
    a parameter of an ``oat`` protocol or a label of a ``list`` one (a protocol with
    neither is left out);
``seed``
    a seed;
``axis``
    ``NAME=VALUE``: the cells of a ``grid`` protocol whose axis NAME has a level
    matching VALUE (wildcards; ``axis=rate=90 --only axis=dynamics=20`` is one cell:
    values of one axis are any of them, different axes all of them); a protocol without
    the axis is left out.

``fraction`` F (0 < F <= 1) then keeps about F of the runs of every protocol,
deterministically (the same scenario and filter give the same runs) and stratified:
every parameter and level of an ``oat``, every level of every axis of a ``grid`` (not
every cell: a 10 x 9 grid keeps at least 10 cells) and every run of a ``list`` keeps at
least one run, the rest spread over the points in turn, and the runs kept are spread
evenly over the sequences, estimators and seeds (:func:`thin`),
and a global design keeps its first blocks (Morris trajectories, Sobol' base samples: a
smaller design of the same kind; :mod:`vio_gym.sweep.protocols.morris`). The baseline
runs are all kept.

The cut scenario's summary says which filter made it (``subset``), so a results folder
knows it holds a subset.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import hashlib
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

from vio_gym.errors import VioGymError
from vio_gym.sweep.spec import FrozenDict, canonical_json, freeze, thaw

if TYPE_CHECKING:
    from vio_gym.sweep.scenario import Scenario

#: The keys of ``--only KEY=VALUE``.
ONLY_KEYS = ("estimator", "sequence", "protocol", "parameter", "seed", "axis")


def parse_only(items: Iterable[str] | None, *, field: str = "--only") -> dict[str, tuple[str, ...]]:
    """``["estimator=msckf", "protocol=oat", "estimator=openvins"]`` as
    ``{key: (values, ...)}``; a malformed item or an unknown key raises VioGymError."""
    out: dict[str, list[str]] = {}
    for item in items or ():
        key, sep, value = str(item).partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not value:
            raise VioGymError(f"must be KEY=VALUE ({', '.join(ONLY_KEYS)}), got {item!r}", field=field)
        if key not in ONLY_KEYS:
            raise VioGymError(f"unknown key {key!r} in {item!r}; the keys: {', '.join(ONLY_KEYS)}", field=field)
        if value not in out.setdefault(key, []):
            out[key].append(value)
    return {k: tuple(v) for k, v in out.items()}


def check_fraction(value: Any, *, field: str = "--fraction") -> float:
    """``value`` as a fraction in (0, 1]."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise VioGymError(f"must be a number in (0, 1], got {value!r}", field=field)
    if not 0.0 < float(value) <= 1.0:
        raise VioGymError(f"must be in (0, 1] (the share of each protocol point's runs kept), got {value:g}",
                          field=field)
    return float(value)


def select(scenario: Scenario, only: Mapping[str, Sequence[Any]] | None = None,
           fraction: float | None = None) -> Scenario:
    """``scenario`` cut by ``only`` and ``fraction`` (see the module doc); with neither,
    the scenario itself. A value that matches nothing raises VioGymError naming ``--only``."""
    only = {k: tuple(str(v) for v in vs) for k, vs in (only or {}).items() if vs}
    for k in only:
        if k not in ONLY_KEYS:
            raise VioGymError(f"unknown key {k!r}; the keys: {', '.join(ONLY_KEYS)}", field="--only")
    if fraction is not None:
        fraction = check_fraction(fraction)
        if fraction == 1.0:
            fraction = None
    if not only and fraction is None:
        return scenario
    s = scenario
    if "estimator" in only:
        keep = tuple(e for e in s.estimators if _matches(only["estimator"], e[2], e[0]))
        _found("estimator", only["estimator"], [n for e in s.estimators for n in dict.fromkeys((e[2], e[0]))])
        s = dataclasses.replace(s, estimators=keep)
    if "sequence" in only:
        keep_seq = tuple(q for q in s.sequences if _matches(only["sequence"], q[0]))
        _found("sequence", only["sequence"], list(dict.fromkeys(q[0] for q in s.sequences)))
        s = dataclasses.replace(s, sequences=keep_seq)
    if "seed" in only:
        s = _only_seeds(s, only["seed"])
    if "protocol" in only:
        wanted = only["protocol"]
        names = [p.name for p in s.protocols]
        for w in wanted:
            if w != "baseline" and not any(fnmatch.fnmatchcase(n, w) for n in names):
                raise VioGymError(f"protocol={w} matches no protocol of the scenario (it has: baseline, "
                                  f"{', '.join(names)})", field="--only")
        s = dataclasses.replace(s, protocols=tuple(p for p in s.protocols if _matches(wanted, p.name)))
    if "parameter" in only:
        s = _only_parameters(s, only["parameter"])
    if "axis" in only:
        s = _only_axes(s, only["axis"])
    if fraction is not None:
        from vio_gym.sweep.protocols import kind_of

        protos = []
        for p in s.protocols:
            cut = kind_of(p.kind).subset
            protos.append(cut(p, fraction) if cut is not None else p)
        s = dataclasses.replace(s, protocols=tuple(protos))
    record: dict[str, Any] = {}
    if only:
        record["only"] = {k: list(v) for k, v in only.items()}
    if fraction is not None:
        record["fraction"] = fraction
    s = dataclasses.replace(s, subset=FrozenDict(freeze(record)))
    if not s.expand():
        raise VioGymError(f"{describe_subset(s.subset)} keeps no run of the scenario", field="--only")
    return s


def describe_subset(subset: Any) -> str:
    """``"estimator=msckf protocol=oat, fraction 0.1"``: a subset as one line ("" for none;
    a malformed one, as a results folder of a stranger may hold, as far as it reads)."""
    if not isinstance(subset, Mapping):
        return ""
    if isinstance(subset.get("union"), list):  # several subsets run into one folder (merge_plans)
        return " + ".join(t for t in (describe_subset(part) for part in subset["union"]) if t)
    only = subset.get("only")
    parts = []
    for k, vs in (only.items() if isinstance(only, Mapping) else ()):
        for v in (vs if isinstance(vs, (list, tuple)) else [vs]):
            parts.append(f"{k}={v}")
    text = " ".join(parts)
    fraction = subset.get("fraction")
    if isinstance(fraction, (int, float)) and not isinstance(fraction, bool):
        text += f"{', ' if text else ''}fraction {float(fraction):g}"
    return text


def _matches(patterns: Sequence[str], *names: str) -> bool:
    return any(fnmatch.fnmatchcase(n, p) for p in patterns for n in names)


def _found(key: str, wanted: Sequence[str], names: Sequence[str]) -> None:
    for w in wanted:
        if not any(fnmatch.fnmatchcase(n, w) for n in names):
            raise VioGymError(f"{key}={w} matches no {key} of the scenario (it has: {', '.join(names)})",
                              field="--only")


def _only_seeds(s: Scenario, values: Sequence[str]) -> Scenario:
    try:
        wanted = [int(v) for v in values]
    except ValueError:
        raise VioGymError(f"seed= takes an integer, got {', '.join(values)}", field="--only") from None
    every = s.seeds_of(None)
    for w in wanted:
        if w not in every:
            raise VioGymError(f"seed={w} is no seed of the scenario (it has: {', '.join(map(str, every))})",
                              field="--only")
    seeds = tuple(x for x in s.seeds if x in wanted)
    protos = []
    for p in s.protocols:
        own = tuple(x for x in p.seeds if x in wanted)
        if own:
            protos.append(dataclasses.replace(p, seeds=own))
        elif not p.seeds and seeds:
            protos.append(p)
    return dataclasses.replace(s, seeds=seeds, protocols=tuple(protos))


def _only_parameters(s: Scenario, values: Sequence[str]) -> Scenario:
    protos, names = [], []
    for p in s.protocols:
        names += [par.name for par in p.parameters] + [label for label, _ in p.runs]
        if p.parameters:
            keep = tuple(par for par in p.parameters if _matches(values, par.name))
            if keep:
                protos.append(dataclasses.replace(p, parameters=keep))
        elif p.runs:
            runs = tuple(r for r in p.runs if _matches(values, r[0]))
            if runs:
                protos.append(dataclasses.replace(p, runs=runs))
    for w in values:
        if not any(fnmatch.fnmatchcase(n, w) for n in names):
            raise VioGymError(f"parameter={w} matches no parameter of an oat or list protocol (they have: "
                              f"{', '.join(dict.fromkeys(names)) or 'none'})", field="--only")
    return dataclasses.replace(s, protocols=tuple(protos))


def _level_text(value: Any) -> str:
    """A grid level as a run's point writes it: ``90``, ``3.35``, ``0.05``."""
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return f"{value:g}" if isinstance(value, float) else str(value)


def _only_axes(s: Scenario, values: Sequence[str]) -> Scenario:
    wanted: dict[str, list[str]] = {}
    for item in values:
        name, sep, level = item.partition("=")
        if not sep or not name.strip() or not level.strip():
            raise VioGymError(f"axis={item} must be axis=NAME=VALUE (e.g. axis=rate=90)", field="--only")
        wanted.setdefault(name.strip(), []).append(level.strip())
    have: dict[str, list[str]] = {}
    for p in s.protocols:
        if p.kind == "grid":
            for a, levels in p.axes:
                have.setdefault(a, []).extend(_level_text(v) for v in levels)
    for name, levels in wanted.items():
        if name not in have:
            raise VioGymError(f"axis={name}=... matches no axis of a grid protocol (they have: "
                              f"{', '.join(have) or 'none'})", field="--only")
        for w in levels:
            if not any(fnmatch.fnmatchcase(t, w) for t in have[name]):
                raise VioGymError(f"axis={name}={w} matches no level of axis {name} (it has: "
                                  f"{', '.join(dict.fromkeys(have[name]))})", field="--only")
    protos = []
    for p in s.protocols:
        names = [a for a, _ in p.axes]
        if p.kind != "grid" or not set(wanted) <= set(names):
            continue
        axes = tuple((a, tuple(v for v in levels if a not in wanted or _matches(wanted[a], _level_text(v))))
                     for a, levels in p.axes)
        if all(levels for _, levels in axes):
            protos.append(dataclasses.replace(p, axes=axes))
    return dataclasses.replace(s, protocols=tuple(protos))


def _hash(*parts: str) -> str:
    return hashlib.sha256("\x1f".join(parts).encode()).hexdigest()


def _features(tags: Mapping[str, Any]) -> list[str]:
    """What a point stands for, each of which a subset must keep once: an ``oat`` point's
    parameter and level, each axis value of a grid cell, a ``list`` run's label."""
    axes = tags.get("axes")
    if isinstance(axes, Mapping) and axes:
        return [canonical_json([a, thaw(v)]) for a, v in axes.items()]
    return [canonical_json(thaw({k: v for k, v in tags.items() if k != "protocol"}))]


def thin(scenario: Scenario, points: Sequence[tuple[Any, dict[str, Any], tuple]], fraction: float) -> set[str]:
    """The run ids kept of the protocols that are no global design.

    Per protocol of N runs, ``max(1, round(fraction N))`` runs, and at least enough that
    every parameter and level (``oat``), every level of every axis (``grid``: not every
    cell) and every label (``list``) keeps a run: first the fewest points that cover them
    (greedily, most new levels first), then one more run per point in turn, the points
    with fewer runs first; within a point, the (sequence, estimator) and then the seed used
    least so far, ties broken by a hash of the protocol and the run id. Deterministic."""
    kept: set[str] = set()
    used: dict[Any, int] = {}
    by_proto: dict[str, list[tuple[list[str], list[tuple[Any, int, str, str]]]]] = {}
    for proto, tags, stack in points:
        if proto is None or proto.is_global:
            continue
        runs = []
        for seq, seq_opts in scenario.sequences:
            for est, cfg, label in scenario.estimators:
                for seed in scenario.seeds_of(proto):
                    rid = scenario._spec(seq, seq_opts, est, cfg, label, tags, stack, seed).run_id
                    who = (seq, json.dumps(seq_opts, sort_keys=True, default=str), label)
                    runs.append((who, seed, rid, _hash(proto.name, rid)))
        if runs:
            by_proto.setdefault(proto.name, []).append((_features(tags), runs))
    for pname, pts in by_proto.items():
        total = sum(len(r) for _, r in pts)
        target = max(1, math.floor(fraction * total + 0.5))
        order = sorted(range(len(pts)), key=lambda i: _hash(pname, str(i), *pts[i][0]))
        rank = {i: r for r, i in enumerate(order)}
        # the fewest points that keep every level
        uncovered = {f for feats, _ in pts for f in feats}
        count = [0] * len(pts)
        while uncovered:
            best = max(order, key=lambda i: (len(uncovered.intersection(pts[i][0])), -rank[i]))
            count[best] = 1
            uncovered -= set(pts[best][0])
        # then one more run per point in turn, the points with fewer runs first
        left = target - sum(count)
        while left > 0:
            open_ = [i for i in order if count[i] < len(pts[i][1])]
            if not open_:
                break
            low = min(count[i] for i in open_)
            for i in open_:
                if left <= 0:
                    break
                if count[i] == low:
                    count[i] += 1
                    left -= 1
        for i in order:
            runs = list(pts[i][1])
            for _ in range(count[i]):
                best_run = min(runs, key=lambda r: (used.get(r[0], 0), used.get(("seed", r[1]), 0), r[3]))
                runs.remove(best_run)
                kept.add(best_run[2])
                used[best_run[0]] = used.get(best_run[0], 0) + 1
                used[("seed", best_run[1])] = used.get(("seed", best_run[1]), 0) + 1
    return kept


#: Keys of a scenario summary two subsets of one scenario share (the rest is merged).
_SAME_KEYS = ("name", "path", "metric", "failure_factor", "timeout", "source")


def _union(old: list, new: list) -> list:
    """``old`` and the values of ``new`` not in it; numbers in ascending order (a grid's
    levels and the seeds, however the subsets were run one after another)."""
    out = old + [v for v in new if v not in old]
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in out):
        out.sort()
    return out


def _merge_named(old: list, new: list, merge_one: Any) -> list | None:
    by_name = {e.get("name"): e for e in old if isinstance(e, dict)}
    out = []
    for e in old:
        twin = next((n for n in new if isinstance(n, dict) and n.get("name") == e.get("name")), None)
        if twin is None:
            out.append(e)
            continue
        merged = merge_one(e, twin)
        if merged is None:
            return None
        out.append(merged)
    out += [n for n in new if not (isinstance(n, dict) and n.get("name") in by_name)]
    return out


def _merge_protocol(old: dict, new: dict) -> dict | None:
    if set(old) != set(new):
        return None
    out = dict(old)
    for key in old:
        if old[key] == new[key]:
            continue
        if key == "parameters":
            merged = _merge_named(old[key], new[key], lambda a, b: a if a == b else None)
        elif key == "axes":  # [[axis, levels], ...]: the levels of each axis, united
            names = [a[0] for a in old[key]]
            if names != [a[0] for a in new[key]]:
                return None
            merged = [[a[0], _union(list(a[1]), list(b[1]))] for a, b in zip(old[key], new[key])]
        elif key == "seeds":
            merged = _union(list(old[key]), list(new[key]))
        else:
            return None
        if merged is None:
            return None
        out[key] = merged
    return out


def merge_plans(old: Mapping[str, Any], summary: Mapping[str, Any], runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The plan a results folder keeps when a sweep of ``summary``'s scenario writes into a
    folder whose last plan is ``old``: a subset run after another subset of the same
    scenario (same file, same settings) adds its runs to the plan, so the folder's
    reports, cards and ``vio-gym paper`` see every subset run there, and the summary's
    ``subset`` says which filters made it (``{"union": [subset, ...]}``); a subset run
    into a folder whose plan is the whole scenario leaves the whole plan. Anything else
    (another scenario, an edited file, the whole scenario run after a subset) is the new
    plan alone, as before."""
    new_plan = {"scenario": dict(summary), "runs": list(runs)}
    old_summary = old.get("scenario") if isinstance(old, Mapping) else None
    if not (isinstance(old_summary, Mapping) and summary.get("subset")
            and all(old_summary.get(k) == summary.get(k) for k in _SAME_KEYS)
            and isinstance(old.get("runs"), list)):
        return new_plan
    if not old_summary.get("subset"):  # the whole scenario is planned there already
        ids = {r.get("run_id") for r in old["runs"] if isinstance(r, Mapping)}
        if all(r["run_id"] in ids for r in runs):
            return {"scenario": dict(old_summary), "runs": list(old["runs"])}
        return new_plan
    merged = dict(summary)
    merged["seeds"] = _union(list(old_summary.get("seeds") or []), list(summary.get("seeds") or []))
    protocols = _merge_named(list(old_summary.get("protocols") or []), list(summary.get("protocols") or []),
                             _merge_protocol)
    if protocols is None:
        return new_plan
    merged["protocols"] = protocols
    earlier = old_summary["subset"]
    parts = list(earlier["union"]) if isinstance(earlier, Mapping) and isinstance(earlier.get("union"), list) \
        else [earlier]
    if summary["subset"] not in parts:
        parts.append(summary["subset"])
    merged["subset"] = parts[0] if len(parts) == 1 else {"union": parts}
    ids = {r.get("run_id") for r in old["runs"] if isinstance(r, Mapping)}
    return {"scenario": merged, "runs": list(old["runs"]) + [r for r in runs if r["run_id"] not in ids]}
