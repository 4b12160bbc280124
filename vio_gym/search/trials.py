"""One trial of a search: an estimator run under a perturbation stack, judged by a criterion.

:class:`Evaluator` turns ``(perturbations, seed)`` into a :class:`Trial`. It runs the
episode one of two ways:

- both the estimator and the environment are named by strings (a registered estimator
  or ``module:Class``; a sequence id or a gymnasium id): the run is a
  :class:`vio_gym.sweep.RunSpec` executed by :func:`vio_gym.sweep.execute_run`, and may be
  written to a :class:`vio_gym.sweep.ResultStore` so reports show it;
- otherwise (an estimator class, factory or instance; an environment factory or
  instance): :func:`vio_gym.run.run_episode` on ``perturb(env, perturbations)``.

Trials are cached by (canonical perturbation spec, seed), so hypothesis's shrinking and
an optimiser's revisits never rerun an identical run.
"""

from __future__ import annotations

import json
import math
from collections import OrderedDict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from vio_gym.errors import VioGymError

#: Arguments whose identity value is 1 (a scale); every other level argument's is 0.
SCALE_ARGUMENTS = {("FocalLengthError", "scale"), ("DistortionError", "scale"), ("Photometric", "contrast"),
                   ("Photometric", "gamma")}


#: Error metrics (m, deg) of a run that a criterion may bound and a search may maximise.
ERROR_METRICS = ("ate_rmse", "final_ate_rmse", "penalised_rmse", "ate_rot_rmse", "final_ate_rot_rmse")
#: Of those, the position errors in metres (what ``max_rmse`` bounds).
POSITION_METRICS = ("ate_rmse", "final_ate_rmse", "penalised_rmse")


def check_metric(name: Any, field: str, allowed: tuple[str, ...] = ERROR_METRICS) -> str:
    """``name`` if it is one of ``allowed``, else VioGymError naming ``field`` (and the closest)."""
    if name not in allowed:
        import difflib

        close = difflib.get_close_matches(str(name), allowed, n=1, cutoff=0.5)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise VioGymError(f"unknown metric {name!r}{hint}; choose {', '.join(allowed)}", field=field)
    return str(name)


def identity_of(name: str, argument: str) -> float:
    """The value of ``name.argument`` that leaves the data and belief unchanged."""
    return 1.0 if (name, argument) in SCALE_ARGUMENTS else 0.0


def canonical(perturbations: Iterable[Mapping[str, Any]]) -> str:
    """Canonical JSON of a perturbation stack (the cache key; order is kept)."""
    return json.dumps([dict(p) for p in perturbations], sort_keys=True, separators=(",", ":"), default=str)


@dataclass(frozen=True)
class Criterion:
    """When a run counts as tracking.

    Args:
        max_rmse: largest accepted value of ``metric`` (m); None: no bound. A NaN metric
            (nothing tracked, degenerate alignment) violates a bound.
        min_coverage: smallest accepted coverage ratio; None: no bound.
        metric: the error metric bounded by ``max_rmse`` (``ate_rmse``,
            ``final_ate_rmse``, ``penalised_rmse``).
        allow_failure: if False (default) a run that failed by the environment's failure
            rule (lost too long, diverged, crashed) does not track, whatever its numbers.
    """

    max_rmse: float | None = None
    min_coverage: float | None = 1.0
    metric: str = "ate_rmse"
    allow_failure: bool = False

    def __post_init__(self) -> None:
        from vio_gym.errors import check_number

        check_metric(self.metric, "metric", POSITION_METRICS)
        check_number(self.max_rmse, "max_rmse", optional=True)
        check_number(self.min_coverage, "min_coverage", low=0.0, high=1.0, optional=True)

    def violations(self, trial: Trial) -> tuple[str, ...]:
        """What in ``trial`` breaks the criterion (empty: it tracks)."""
        out = []
        if trial.failed and not self.allow_failure:
            when = "" if trial.failure_time is None else f" at {trial.failure_time:.2f} s"
            out.append(f"failed{when}: {trial.reason}")
        if self.max_rmse is not None:
            value = trial.metric(self.metric)
            if not value <= self.max_rmse:
                out.append(f"{self.metric} {value:.4g} m > max_rmse {self.max_rmse:g} m")
        if self.min_coverage is not None:
            cov = trial.metric("coverage")
            if not cov >= self.min_coverage:
                out.append(f"coverage {cov:.3f} < min_coverage {self.min_coverage:g}")
        return tuple(out)


@dataclass(frozen=True)
class Trial:
    """The outcome of one run.

    Attributes:
        perturbations: the stack run (spec entries, innermost first).
        seed: the episode seed.
        status: ``ok`` (reached the end of the data) or ``failed`` (failure rule).
        reason: why it failed (None when ok).
        failure_time: episode time of the failure (s), or None.
        metrics: the episode's scalar metrics (``ate_rmse``, ``coverage``,
            ``penalised_rmse``, ...).
        violations: what breaks the evaluator's criterion (empty: the run tracks).
        run_id: the run's id in the result store (spec runs), else None.
    """

    perturbations: tuple[dict[str, Any], ...]
    seed: int
    status: str
    reason: str | None
    failure_time: float | None
    metrics: Mapping[str, Any] = field(default_factory=dict)
    violations: tuple[str, ...] = ()
    run_id: str | None = None

    @property
    def failed(self) -> bool:
        return self.status != "ok"

    @property
    def passed(self) -> bool:
        """True if the run meets the criterion it was judged by."""
        return not self.violations

    def metric(self, name: str) -> float:
        """A metric as a float (NaN when missing or not a number)."""
        v = self.metrics.get(name)
        try:
            return float(v) if v is not None else math.nan
        except (TypeError, ValueError):
            return math.nan

    @property
    def rmse(self) -> float:
        return self.metric("ate_rmse")

    @property
    def coverage(self) -> float:
        return self.metric("coverage")

    @property
    def penalised_rmse(self) -> float:
        return self.metric("penalised_rmse")

    def to_dict(self) -> dict[str, Any]:
        return {
            "perturbations": [dict(p) for p in self.perturbations], "seed": self.seed,
            "status": self.status, "reason": self.reason, "failure_time": self.failure_time,
            "metrics": dict(self.metrics), "violations": list(self.violations), "run_id": self.run_id,
        }

    def describe(self) -> str:
        """One line: outcome and the main numbers."""
        how = "tracks" if self.passed else "does not track"
        return (f"{how}: ATE {self.rmse:.4g} m, coverage {self.coverage:.3f}, penalised RMSE "
                f"{self.penalised_rmse:.4g} m" + ("" if self.passed else f" ({'; '.join(self.violations)})"))


class RunCache:
    """A bounded in-memory cache of trials by (evaluator key, canonical stack, seed)."""

    def __init__(self, maxsize: int = 4096) -> None:
        self.maxsize = int(maxsize)
        self._d: OrderedDict[tuple, Trial] = OrderedDict()
        self.hits = 0
        self.misses = 0
        self._alive: dict[int, Any] = {}  # objects keyed by id() stay alive: no id reuse

    def keep(self, *objects: Any) -> None:
        """Keep ``objects`` alive as long as the cache (their ids are in its keys)."""
        for obj in objects:
            self._alive[id(obj)] = obj

    def get(self, key: tuple) -> Trial | None:
        trial = self._d.get(key)
        if trial is None:
            self.misses += 1
            return None
        self.hits += 1
        self._d.move_to_end(key)
        return trial

    def put(self, key: tuple, trial: Trial) -> None:
        self._d[key] = trial
        self._d.move_to_end(key)
        while len(self._d) > self.maxsize:
            self._d.popitem(last=False)

    def __len__(self) -> int:
        return len(self._d)

    def clear(self) -> None:
        self._d.clear()
        self._alive.clear()


def _resolve_env_id(name: str, sequence_options: Mapping[str, Any]) -> tuple[str, dict, dict]:
    """(sequence id, sequence options, failure rule) of a gymnasium id or a sequence id."""
    import gymnasium

    from vio_gym.env.registration import NAMESPACE

    env_id = name if name in gymnasium.registry else f"{NAMESPACE}/{name}"
    if env_id in gymnasium.registry and "sequence" in (gymnasium.registry[env_id].kwargs or {}):
        kwargs = dict(gymnasium.registry[env_id].kwargs)
        sequence = kwargs.pop("sequence")
        opts = {**dict(kwargs.pop("sequence_options", None) or {}), **dict(sequence_options)}
        return str(sequence), opts, kwargs
    return name, dict(sequence_options), {}


class Evaluator:
    """Runs ``(perturbations, seed)`` and judges the run by a :class:`Criterion`.

    Args:
        estimator: a registered estimator name or ``module:Class`` (with
            ``estimator_config``), an estimator class or zero-argument factory (called
            once per run), or an estimator instance (reset before each run).
        env: a sequence id (``synthetic/tunnel``) or gymnasium id
            (``vio_gym/SyntheticTunnel-v0``), a zero-argument factory of environments,
            or an environment (reset before each run).
        estimator_config: keyword arguments of a named estimator.
        sequence_options: options of a named sequence (``duration``, ``seed``, ...).
        failure_rule: :class:`~vio_gym.env.VioEnv` keyword arguments (``lost_timeout``...)
            for a named sequence.
        criterion: when a run tracks (default: no failure, full coverage).
        base: perturbations applied below every trial's own (a fixed background).
        store: a :class:`~vio_gym.sweep.ResultStore` (or folder) to write every run to;
            needs a named estimator and environment.
        tags: extra tags of stored runs (``protocol`` defaults to ``"search"``).
        cache: a :class:`RunCache` to share, True (a private one, default) or False.
        ground_truth: how scores pair the ground truth (a mode or
            :class:`~vio_gym.metrics.GroundTruthAssociation` fields); None: ``auto``.
    """

    def __init__(
        self,
        estimator: Any = "gt_replay",
        env: Any = "synthetic/tunnel",
        *,
        estimator_config: Mapping[str, Any] | None = None,
        sequence_options: Mapping[str, Any] | None = None,
        failure_rule: Mapping[str, Any] | None = None,
        criterion: Criterion | None = None,
        base: Iterable[Mapping[str, Any]] = (),
        store: Any = None,
        tags: Mapping[str, Any] | None = None,
        cache: RunCache | bool = True,
        ground_truth: Any = None,
    ) -> None:
        from vio_gym.metrics.association import GroundTruthAssociation

        self.ground_truth = {} if ground_truth is None else GroundTruthAssociation.from_any(ground_truth).to_dict()
        self.estimator = estimator
        self.env = env
        self.estimator_config = dict(estimator_config or {})
        self.sequence_options = dict(sequence_options or {})
        self.failure_rule = dict(failure_rule or {})
        self.criterion = criterion or Criterion()
        self.base = tuple(dict(p) for p in base)
        self.tags = {"protocol": "search", **dict(tags or {})}
        self.named = isinstance(estimator, str) and isinstance(env, str)
        if store is not None and not self.named:
            raise VioGymError(
                "a result store needs the estimator and the environment named by strings "
                f"(got {type(estimator).__name__} and {type(env).__name__})", field="store",
            )
        if store is not None and not hasattr(store, "write"):
            from vio_gym.sweep import ResultStore

            store = ResultStore(store, create=True)
        self.store = store
        self.cache = RunCache() if cache is True else (None if cache is False or cache is None else cache)
        self.runs: list[Trial] = []  # every trial asked for, in order (cache hits included)
        self.specs: list[Any] = []  # RunSpecs of the episodes run (named evaluators)
        self.executed = 0  # episodes actually run
        if self.named:
            seq, opts, rule = _resolve_env_id(env, self.sequence_options)
            self._sequence, self._sequence_options = seq, opts
            self._failure_rule = {**rule, **self.failure_rule}
            self._key: tuple = ("spec", estimator, canonical([self.estimator_config]), seq, canonical([opts]),
                                canonical([self._failure_rule]), canonical([self.ground_truth]))
        else:
            # objects are keyed by identity (the cache keeps them alive)
            self._key = ("objects", id(estimator), id(env), canonical([self.estimator_config]),
                         canonical([self.sequence_options]), canonical([self.failure_rule]),
                         canonical([self.ground_truth]))
            if self.cache is not None:
                self.cache.keep(estimator, env)

    # -- running ------------------------------------------------------------------------
    def __call__(self, perturbations: Iterable[Mapping[str, Any]] = (), seed: int = 0, **tags: Any) -> Trial:
        """The trial of ``perturbations`` (after :attr:`base`) with episode ``seed``."""
        stack = self.base + tuple(dict(p) for p in perturbations)
        key = self._key + (canonical(stack), int(seed))
        raw = self.cache.get(key) if self.cache is not None else None
        if raw is None:
            raw = self._run_spec(stack, int(seed), tags) if self.named else self._run_local(stack, int(seed))
            self.executed += 1
            if self.cache is not None:
                self.cache.put(key, raw)
        trial = replace(raw, violations=self.criterion.violations(raw))
        self.runs.append(trial)
        return trial

    def save_plan(self, name: str = "search", metric: str = "penalised_rmse") -> None:
        """Add the runs made so far to the store's plan, so ``vio-gym report`` lists them
        (as a ``list`` protocol named after the ``protocol`` tag). Runs of earlier
        searches saved under the same ``name`` stay in the plan."""
        if self.store is None or not self.specs:
            return
        from vio_gym.sweep import RunSpec

        protocol = str(self.tags.get("protocol", "search"))
        previous = self.store.plan()
        same = previous.get("scenario", {}).get("name") == name
        protocols = list(previous["scenario"].get("protocols", [])) if same else []
        if protocol not in [p["name"] for p in protocols]:
            protocols.append({"name": protocol, "kind": "list", "parameters": [], "axes": []})
        specs = [RunSpec.from_dict(r["spec"]) for r in previous.get("runs", [])] if same else []
        specs += self.specs
        unique = list({s.run_id: s for s in specs}.values())
        summary = {"name": name, "path": None, "metric": metric, "failure_factor": None, "timeout": None,
                   "seeds": sorted({s.seed for s in unique}), "protocols": protocols, "source": None}
        self.store.begin(name, None, summary, unique)

    def describe(self) -> str:
        """The estimator and environment, for messages."""
        est = self.estimator if isinstance(self.estimator, str) else getattr(
            self.estimator, "__name__", type(self.estimator).__name__)
        if isinstance(self.env, str):
            env = self.env + (f" {self.sequence_options}" if self.sequence_options else "")
        else:
            env = getattr(self.env, "__name__", type(self.env).__name__)
        return f"estimator {est!r} on {env}"

    def run_spec(self, perturbations: Iterable[Mapping[str, Any]], seed: int = 0, **tags: Any):
        """The :class:`~vio_gym.sweep.RunSpec` of a trial (named evaluators only)."""
        from vio_gym.sweep import RunSpec

        if not self.named:
            raise VioGymError("only an evaluator of a named estimator and sequence has run specs", field="estimator")
        return RunSpec(
            sequence=self._sequence, sequence_options=self._sequence_options, estimator=self.estimator,
            estimator_config=self.estimator_config, perturbations=tuple(dict(p) for p in perturbations),
            seed=seed, failure_rule=self._failure_rule, tags={**self.tags, **tags},
            ground_truth=self.ground_truth,
        )

    def _run_spec(self, stack: tuple[dict, ...], seed: int, tags: Mapping[str, Any]) -> Trial:
        from vio_gym.sweep import execute_run

        spec = self.run_spec(stack, seed, **_json_tags(tags))
        self.specs.append(spec)
        record = execute_run(spec)
        if record.status == "error":
            raise VioGymError(f"run could not be set up: {record.reason}", field="perturbations")
        if self.store is not None:
            self.store.write(record)
        return Trial(
            perturbations=stack, seed=seed, status=record.status, reason=record.reason,
            failure_time=record.failure_time, metrics=dict(record.metrics), run_id=record.run_id,
        )

    def _run_local(self, stack: tuple[dict, ...], seed: int) -> Trial:
        import gymnasium

        from vio_gym.run.episode import run_episode
        from vio_gym.wrappers import perturb

        env = self.env
        made_env = not isinstance(env, gymnasium.Env)
        if made_env:
            env = _make_env(env, self.sequence_options, self.failure_rule)
        estimator = _make_estimator(self.estimator, self.estimator_config)
        try:
            wrapped = perturb(env, list(stack)) if stack else env
            result = run_episode(wrapped, estimator, seed=seed, ground_truth=self.ground_truth or None)
        finally:
            if made_env:
                env.close()
        failure = result.failure
        reason = None
        if failure is not None:
            reason = f"{failure.reason}: {failure.detail}" if failure.detail else str(failure.reason)
        metrics = {k: v for k, v in result.metrics.items() if not isinstance(v, str)}
        return Trial(
            perturbations=stack, seed=seed, status="failed" if failure is not None else "ok", reason=reason,
            failure_time=None if failure is None else float(failure.time), metrics=metrics,
        )


def _json_tags(tags: Mapping[str, Any]) -> dict[str, Any]:
    return json.loads(json.dumps(dict(tags), default=str))


def _make_env(env: Any, sequence_options: Mapping[str, Any], failure_rule: Mapping[str, Any]) -> Any:
    if isinstance(env, str):
        from vio_gym.env.factory import make_env

        return make_env(env, sequence_options=dict(sequence_options), **dict(failure_rule))
    if callable(env):
        return env()
    raise VioGymError(f"env must be an id, a factory or an environment, got {env!r}", field="env")


def _make_estimator(estimator: Any, config: Mapping[str, Any]) -> Any:
    if isinstance(estimator, str):
        from vio_gym.sweep.execute import make_run_estimator

        return make_run_estimator(estimator, dict(config))
    if isinstance(estimator, type) or (callable(estimator) and not hasattr(estimator, "step")):
        return estimator(**dict(config))
    if hasattr(estimator, "step") and hasattr(estimator, "reset"):
        return _Reused(estimator)
    raise VioGymError(f"estimator must be a name, a class, a factory or an estimator, got {estimator!r}",
                      field="estimator")


class _Reused:
    """An estimator instance shared by runs: run_episode's ``close`` must not end it."""

    def __init__(self, inner: Any) -> None:
        self._inner = inner

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def close(self) -> None:
        pass


def judge(trials: Iterable[Trial], fail_fraction: float = 0.5) -> bool:
    """True if the level of ``trials`` (repeats of one point) fails: at least
    ``fail_fraction`` of them break the criterion (and at least one does)."""
    trials = list(trials)
    bad = sum(1 for t in trials if not t.passed)
    return bad > 0 and bad >= fail_fraction * len(trials)

