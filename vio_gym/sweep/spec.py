"""What one run is (:class:`RunSpec`) and what it leaves behind (:class:`RunRecord`).

A run is (sequence, estimator, perturbation stack, seed) plus the failure rule. A spec
is small, frozen and made of JSON values only, so it crosses process and machine
boundaries cheaply and its content hash is a stable run id: the same spec is the same
run in every sweep, which is what lets a killed sweep resume.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from vio_gym.errors import StoreError
from vio_gym.trajectory import Trajectory

#: Outcome of a finished run, the one field every record, index row and results table
#: carries (``status``), with its ``reason``:
#:
#: - ``ok``: the episode reached the end of the data without failing;
#: - ``failed``: the estimator failed, by the failure rule (lost, diverged, no
#:   initialisation) or in its own code (an exception, a segfault or abort of its native
#:   code, an exit without a result, its own time limit): a result of the benchmark;
#: - ``error``: the harness could not give a result: the run process was killed from
#:   outside (SIGKILL, SIGTERM, ...), the harness's timeout ran out, the executor or the
#:   store failed, or the run could not be set up. Not a result: errors stay out of
#:   curves, thresholds and cards, and a plain resume runs them again.
STATUSES = ("ok", "failed", "error")


class FrozenDict(Mapping):
    """A read-only, hashable, picklable mapping of frozen JSON values."""

    __slots__ = ("_d", "_h")

    def __init__(self, items: Mapping[str, Any] | None = None) -> None:
        self._d = {str(k): freeze(v) for k, v in (items or {}).items()}
        self._h: int | None = None

    def __getitem__(self, key: str) -> Any:
        return self._d[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)

    def __hash__(self) -> int:
        if self._h is None:
            self._h = hash(canonical_json(thaw(self)))
        return self._h

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Mapping):
            return thaw(self) == thaw(other)
        return NotImplemented

    def __repr__(self) -> str:
        return f"FrozenDict({self._d!r})"

    def __reduce__(self):
        return (FrozenDict, (thaw(self),))


def freeze(value: Any) -> Any:
    """Deep copy of a JSON-like value with dicts as FrozenDict and lists as tuples."""
    if isinstance(value, Mapping):
        return value if isinstance(value, FrozenDict) else FrozenDict(value)
    if isinstance(value, (list, tuple)):
        return tuple(freeze(v) for v in value)
    if hasattr(value, "item") and callable(value.item):  # numpy scalar
        value = value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"{value!r} ({type(value).__name__}) is not a JSON value")


def thaw(value: Any) -> Any:
    """Plain dicts and lists from a frozen value (a fresh copy the caller may mutate)."""
    if isinstance(value, Mapping):
        return {k: thaw(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [thaw(v) for v in value]
    return value


def canonical_json(value: Any) -> str:
    """JSON with sorted keys and no whitespace: equal values give equal strings."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=True)


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep.

    Args:
        sequence: sequence id for :func:`vio_gym.data.catalog.open_sequence`.
        sequence_options: options of the sequence (``duration``, ``seed``, ...).
        estimator: estimator name for :func:`vio_gym.estimators.make_estimator`, or
            ``module:Class`` for an estimator class that is not registered.
        estimator_config: keyword arguments of the estimator.
        perturbations: the perturbation stack, dicts for :func:`vio_gym.wrappers.perturb`
            (outermost last).
        seed: seed of the episode (environment reset and estimator); the perturbation
            wrappers draw their directions from it.
        failure_rule: keyword arguments of :class:`vio_gym.env.VioEnv` that decide when a
            run has failed (``lost_timeout``, ``init_timeout``, ``divergence``, ...).
        tags: where the run sits in its scenario (``protocol``, ``parameter``, ``level``,
            ``label`` of the estimator, grid axes); part of the run's identity.
        ground_truth: how the run's scores pair the ground truth
            (:class:`vio_gym.metrics.GroundTruthAssociation` fields ``mode``, ``max_gap``,
            ``max_diff``); empty: the default (``auto``). Part of the run's identity only
            when given, so the ids of runs that leave it out do not change.
        realtime: real-time playback (:class:`vio_gym.run.realtime.RealTime` fields
            ``cpu_scale``, ``policy``); empty: none. Part of the identity only when given.
    """

    sequence: str
    sequence_options: Mapping[str, Any] = field(default_factory=FrozenDict)
    estimator: str = "gt_replay"
    estimator_config: Mapping[str, Any] = field(default_factory=FrozenDict)
    perturbations: tuple[Mapping[str, Any], ...] = ()
    seed: int = 0
    failure_rule: Mapping[str, Any] = field(default_factory=FrozenDict)
    tags: Mapping[str, Any] = field(default_factory=FrozenDict)
    ground_truth: Mapping[str, Any] = field(default_factory=FrozenDict)
    realtime: Mapping[str, Any] = field(default_factory=FrozenDict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "ground_truth", FrozenDict(self.ground_truth))
        object.__setattr__(self, "realtime", FrozenDict(self.realtime))
        object.__setattr__(self, "sequence_options", FrozenDict(self.sequence_options))
        object.__setattr__(self, "estimator_config", FrozenDict(self.estimator_config))
        object.__setattr__(self, "perturbations", tuple(FrozenDict(p) for p in self.perturbations))
        object.__setattr__(self, "failure_rule", FrozenDict(self.failure_rule))
        object.__setattr__(self, "tags", FrozenDict(self.tags))
        object.__setattr__(self, "seed", int(self.seed))

    @property
    def run_id(self) -> str:
        """16 hex digits of the SHA-256 of the spec's canonical JSON."""
        return hashlib.sha256(canonical_json(self.to_dict()).encode()).hexdigest()[:16]

    @property
    def label(self) -> str:
        """The estimator's label in reports (its ``label`` tag, else its name)."""
        return str(self.tags.get("label", self.estimator))

    def to_dict(self) -> dict[str, Any]:
        d = {
            "sequence": self.sequence,
            "sequence_options": thaw(self.sequence_options),
            "estimator": self.estimator,
            "estimator_config": thaw(self.estimator_config),
            "perturbations": thaw(self.perturbations),
            "seed": self.seed,
            "failure_rule": thaw(self.failure_rule),
            "tags": thaw(self.tags),
        }
        if self.ground_truth:
            d["ground_truth"] = thaw(self.ground_truth)
        if self.realtime:
            d["realtime"] = thaw(self.realtime)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunSpec:
        return cls(**{k: d[k] for k in d})


def _finite_or_none(x: Any) -> Any:
    """JSON has no NaN or infinity: a non-finite metric is stored as null."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


@dataclass(frozen=True, eq=False)
class RunRecord:
    """What a finished run leaves: its spec, outcome, metrics and trajectories.

    Args:
        spec: the run.
        status: ``ok``, ``failed`` or ``error`` (see :data:`STATUSES`).
        reason: why the run failed or errored (None when ok).
        failure_time: episode time (s) of the failure, if it failed during the episode.
        metrics: scalar metrics (``ate_rmse``, ``coverage``, ``penalised_rmse``, ...).
        diagnostics: summary of the estimator's diagnostics.
        perturbation_spec: the perturbation stack as the wrappers recorded it.
        versions: versions of vio_gym, python and the main libraries, and the host.
        started, finished: wall-clock times (Unix s); duration = finished - started.
        trajectory: the estimate (body poses T_W_B), or None.
        ground_truth: ground truth at the estimate's frame times (T_W_G), or None.
        events: the scheduled events with their metrics (:mod:`vio_gym.metrics.events`).
        timeline: per-frame status, error rate and error since the first event's onset
            (:func:`vio_gym.metrics.events.timeline`), for the report; None without events.
    """

    spec: RunSpec
    status: str
    reason: str | None = None
    failure_time: float | None = None
    metrics: Mapping[str, Any] = field(default_factory=dict)
    diagnostics: Mapping[str, Any] = field(default_factory=dict)
    perturbation_spec: tuple = ()
    versions: Mapping[str, Any] = field(default_factory=dict)
    started: float = 0.0
    finished: float = 0.0
    trajectory: Trajectory | None = None
    ground_truth: Trajectory | None = None
    events: tuple = ()
    timeline: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise StoreError(f"status must be one of {STATUSES}, got {self.status!r}", field="status")

    @property
    def run_id(self) -> str:
        return self.spec.run_id

    @property
    def duration(self) -> float:
        return self.finished - self.started

    def to_json_dict(self) -> dict[str, Any]:
        """The record without its trajectories, as JSON values."""
        return {
            "run_id": self.run_id,
            "spec": self.spec.to_dict(),
            "status": self.status,
            "reason": self.reason,
            "failure_time": self.failure_time,
            "metrics": {k: _finite_or_none(v) for k, v in dict(self.metrics).items()},
            "diagnostics": {k: _finite_or_none(v) for k, v in dict(self.diagnostics).items()},
            "perturbation_spec": list(self.perturbation_spec),
            "versions": dict(self.versions),
            "started": self.started,
            "finished": self.finished,
            "duration": self.duration,
            **({"events": [dict(e) for e in self.events], "timeline": self.timeline} if self.events else {}),
        }

    @classmethod
    def from_json_dict(
        cls,
        d: Mapping[str, Any],
        trajectory: Trajectory | None = None,
        ground_truth: Trajectory | None = None,
    ) -> RunRecord:
        return cls(
            spec=RunSpec.from_dict(d["spec"]),
            status=d["status"],
            reason=d.get("reason"),
            failure_time=d.get("failure_time"),
            metrics=dict(d.get("metrics") or {}),
            diagnostics=dict(d.get("diagnostics") or {}),
            perturbation_spec=tuple(d.get("perturbation_spec") or ()),
            versions=dict(d.get("versions") or {}),
            started=float(d.get("started", 0.0)),
            finished=float(d.get("finished", 0.0)),
            trajectory=trajectory,
            ground_truth=ground_truth,
            events=tuple(d.get("events") or ()),
            timeline=d.get("timeline"),
        )
