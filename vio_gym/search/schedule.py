"""Searching over time: a hypothesis state machine that builds schedules of events.

Where :func:`~vio_gym.search.find_failure` searches constant perturbations, a schedule
search builds a *sequence* of events, one rule step at a time: each step adds an event
-- which perturbation (an :class:`~vio_gym.search.Dimension`), its level on the
dimension's grid, its onset and its duration on a time grid -- as long as the
:class:`ScheduleBudget` allows (how many events, how strong, how long in all), and runs
the schedule built so far. Once a run breaks the evaluator's criterion, hypothesis
shrinks the failing sequence of steps: it deletes events that are not needed and moves
every draw toward its simplest value -- the first dimension, the weakest level, the
earliest onset, the shortest duration (the longest: an event that lasts to the end, a
step) -- so the schedule it returns is a minimal one: the event(s) the failure needs,
at the smallest level, earliest onset and shortest duration that still fail, within one
grid step (hypothesis shrinks the draws in that order: level before onset before duration).

Each event becomes a spec entry with the schedule keys ``at`` and ``for``
(:mod:`vio_gym.wrappers.schedule`), e.g.
``{"name": "ImuBias", "sensor": "accel", "magnitude": 0.3, "at": 1.0}``. Runs go through
the :class:`~vio_gym.search.Evaluator`: its run cache makes the shrinker's revisits
free (events are put in a canonical order first, so the same set of events is the same
run), and a named evaluator with a store writes every run where ``vio-gym report`` finds it.

Example:
    >>> from vio_gym.search import Evaluator, dimension, find_schedule_failure
    >>> ev = Evaluator("vio_gym.testing.scripted:ScriptedEvents", "synthetic/tunnel",
    ...                estimator_config={"max_accel_step": 0.25},
    ...                sequence_options={"duration": 3.0, "imu_noise": False, "imu_bias": False})
    >>> dims = [dimension("ImuBias.magnitude", 0.0, 0.5, 0.05, sensor="accel")]
    >>> found = find_schedule_failure(ev, dims, horizon=3.0, onset_step=0.5, max_examples=30)
    >>> [(e.level, e.onset, e.duration) for e in found.events]
    [(0.3, 1.0, 0.5)]
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from vio_gym.errors import VioGymError, check_number
from vio_gym.search.space import Dimension, as_dimensions
from vio_gym.search.trials import Evaluator, Trial


@dataclass(frozen=True)
class ScheduleBudget:
    """What a searched schedule may spend.

    Attributes:
        max_events: events in one schedule at most.
        max_strength: the largest level of an event, as a fraction of the way from its
            dimension's identity to its bound (1: the whole box).
        max_duration: seconds of events in all (an event without an end counts to the
            horizon); None: no bound.
        max_energy: the sum over events of strength (fraction of the bound) times
            seconds; None: no bound.
    """

    max_events: int = 3
    max_strength: float = 1.0
    max_duration: float | None = None
    max_energy: float | None = None

    def __post_init__(self) -> None:
        if isinstance(self.max_events, bool) or not isinstance(self.max_events, int) or not 1 <= self.max_events <= 100:
            raise VioGymError(f"must be an integer in [1, 100], got {self.max_events!r}", field="max_events")
        check_number(self.max_strength, "max_strength", low=0.0, high=1.0, low_open=True)
        check_number(self.max_duration, "max_duration", low=0.0, low_open=True, optional=True)
        check_number(self.max_energy, "max_energy", low=0.0, low_open=True, optional=True)

    def to_dict(self) -> dict[str, Any]:
        return {"max_events": self.max_events, "max_strength": self.max_strength,
                "max_duration": self.max_duration, "max_energy": self.max_energy}


@dataclass(frozen=True)
class ScheduledEvent:
    """One event of a searched schedule: ``dimension`` at ``level`` from ``onset`` (s since
    the first frame) for ``duration`` seconds (None: to the end of the run)."""

    dimension: Dimension
    level: float
    onset: float
    duration: float | None

    @property
    def label(self) -> str:
        return self.dimension.label

    def entry(self) -> dict[str, Any]:
        """The spec entry, with the schedule keys ``at`` (and ``for``) in seconds."""
        out = self.dimension.axis.entry(self.level)
        out["at"] = self.onset
        if self.duration is not None:
            out["for"] = self.duration
        return out

    def strength(self) -> float:
        """The level as a fraction of the way from the identity to the bound on its side."""
        d = self.dimension
        bound = d.high if self.level >= d.identity else d.low
        return abs(self.level - d.identity) / abs(bound - d.identity)

    def seconds(self, horizon: float) -> float:
        """How long it lasts within ``horizon`` seconds."""
        end = horizon if self.duration is None else min(horizon, self.onset + self.duration)
        return max(0.0, end - self.onset)

    def describe(self) -> str:
        how = "to the end" if self.duration is None else f"for {self.duration:g} s"
        return f"{self.label} {self.level:g} at {self.onset:g} s {how}"

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "level": self.level, "onset": self.onset, "duration": self.duration,
                "entry": self.entry()}


@dataclass(frozen=True)
class ScheduleSearch:
    """The result of :func:`find_schedule_failure`.

    Attributes:
        events: the minimal failing schedule's events (empty: no failure found).
        perturbations: its spec entries (with ``at``/``for``), as run.
        trial: its run (None when nothing failed).
        budget: the budget searched under.
        runs: every trial asked for (shrinking included); executed: episodes actually run
            (the rest came from the run cache).
    """

    events: tuple[ScheduledEvent, ...]
    perturbations: tuple[dict[str, Any], ...]
    trial: Trial | None
    budget: ScheduleBudget
    runs: tuple[Trial, ...] = ()
    executed: int = 0
    examples: int = 0

    @property
    def found(self) -> bool:
        return self.trial is not None

    def to_dict(self) -> dict[str, Any]:
        return {
            "found": self.found, "events": [e.to_dict() for e in self.events],
            "perturbations": list(self.perturbations),
            "violations": [] if self.trial is None else list(self.trial.violations),
            "failure_time": None if self.trial is None else self.trial.failure_time,
            "budget": self.budget.to_dict(), "runs": len(self.runs), "executed": self.executed,
        }

    def __str__(self) -> str:
        if not self.found:
            return f"no failing schedule found ({len(self.runs)} trials, {self.executed} runs)"
        what = "; ".join(e.describe() for e in self.events)
        return (f"minimal failing schedule: {what} -- {'; '.join(self.trial.violations)} "
                f"({len(self.runs)} trials, {self.executed} runs)")


def level_grid(d: Dimension, max_strength: float = 1.0) -> list[float]:
    """The levels an event of ``d`` may take: its grid without the identity, weakest first
    (the side toward ``high`` before the side toward ``low`` at equal distance), at most
    ``max_strength`` of the way to each bound."""
    out: list[tuple[float, int, float]] = []
    for sign, bound in ((1, d.high), (-1, d.low)):
        reach = abs(bound - d.identity) * max_strength
        steps = int(math.floor(reach / d.resolution + 1e-9))
        for k in range(1, steps + 1):
            out.append((k * d.resolution, 0 if sign > 0 else 1, d.snap(d.identity + sign * k * d.resolution)))
    out.sort()
    levels: list[float] = []
    for _, _, v in out:
        if v != d.identity and v not in levels:
            levels.append(v)
    return levels


def _order(events: Sequence[ScheduledEvent], dims: Sequence[Dimension]) -> list[ScheduledEvent]:
    """A canonical order of a schedule's events (the same events, the same run):
    ``TimeOffset`` innermost, then by onset, dimension, level and duration."""
    index = {id(d): i for i, d in enumerate(dims)}
    return sorted(events, key=lambda e: (0 if e.dimension.axis.name == "TimeOffset" else 1, e.onset,
                                         index.get(id(e.dimension), 0), e.level,
                                         math.inf if e.duration is None else e.duration))


class _Found(Exception):
    def __init__(self, events: list[ScheduledEvent], stack: tuple[dict, ...], trial: Trial) -> None:
        super().__init__(f"fails with {[e.describe() for e in events]}")
        self.events = tuple(events)
        self.stack = stack
        self.trial = trial


def find_schedule_failure(
    evaluate: Evaluator,
    space: Any,
    *,
    horizon: float,
    onset_step: float = 0.5,
    duration_step: float | None = None,
    budget: ScheduleBudget | None = None,
    seed: int = 0,
    max_examples: int = 100,
    metric: str = "penalised_rmse",
    derandomize: bool = True,
) -> ScheduleSearch:
    """Search schedules of events in ``space`` for one that breaks ``evaluate``'s criterion.

    Args:
        evaluate: runs and judges a stack (:class:`~vio_gym.search.Evaluator`).
        space: the dimensions an event may take (see :func:`~vio_gym.search.find_failure`);
            each dimension's resolution is its level grid.
        horizon: the mission's length (s): onsets lie on ``[0, horizon)``.
        onset_step: the onset grid (s).
        duration_step: the duration grid (s; default ``onset_step``): events last
            1, 2, ... steps, or to the end of the run (a step change, the longest).
        budget: how many, how strong, how long (default :class:`ScheduleBudget`).
        seed: the episode seed of every run.
        max_examples: hypothesis examples (schedules) to try before shrinking.
        metric: the error hypothesis's ``target()`` maximises.
        derandomize: hypothesis's derandomised mode (the same search every time).
    """
    from hypothesis import HealthCheck, Phase, Verbosity, settings
    from hypothesis import strategies as st
    from hypothesis.stateful import (
        RuleBasedStateMachine,
        precondition,
        rule,
        run_state_machine_as_test,
    )

    from vio_gym.search.trials import check_metric

    if isinstance(max_examples, bool) or not isinstance(max_examples, int) or max_examples < 1:
        raise VioGymError(f"must be an integer >= 1, got {max_examples!r}", field="max_examples")
    check_metric(metric, "metric")
    horizon = check_number(horizon, "horizon", low=0.0, low_open=True)
    onset_step = check_number(onset_step, "onset_step", low=0.0, low_open=True)
    duration_step = check_number(onset_step if duration_step is None else duration_step, "duration_step",
                                 low=0.0, low_open=True)
    budget = budget or ScheduleBudget()
    dims = as_dimensions(space)
    if not dims:
        raise VioGymError("the space has no dimension", field="space")
    grids = [level_grid(d, budget.max_strength) for d in dims]
    empty = [d.label for d, g in zip(dims, grids) if not g]
    if empty:
        raise VioGymError(f"no level of {empty[0]} on its grid within max_strength {budget.max_strength:g}",
                          field="space")
    onsets = [round(k * onset_step, 9) for k in range(int(math.ceil(horizon / onset_step - 1e-9)))]
    durations = [round(k * duration_step, 9) for k in range(1, int(math.ceil(horizon / duration_step - 1e-9)) + 1)]
    first, executed0 = len(evaluate.runs), evaluate.executed
    examples = [0]

    def allowed(events: list[ScheduledEvent]) -> bool:
        if budget.max_duration is not None and sum(e.seconds(horizon) for e in events) > budget.max_duration + 1e-9:
            return False
        if budget.max_energy is not None and sum(e.strength() * e.seconds(horizon) for e in events) > \
                budget.max_energy + 1e-9:
            return False
        return True

    class ScheduleMachine(RuleBasedStateMachine):
        """The schedule under construction: each step adds an event and runs the schedule."""

        def __init__(self) -> None:
            super().__init__()
            self.events: list[ScheduledEvent] = []
            self.value = math.nan
            examples[0] += 1

        @precondition(lambda self: len(self.events) < budget.max_events)
        @rule(
            which=st.integers(0, len(dims) - 1),
            level=st.integers(0, max(len(g) for g in grids) - 1),
            onset=st.integers(0, len(onsets) - 1),
            duration=st.integers(0, len(durations)),
        )
        def add_event(self, which: int, level: int, onset: int, duration: int) -> None:
            grid = grids[which]
            event = ScheduledEvent(dims[which], grid[min(level, len(grid) - 1)], onsets[onset],
                                   durations[duration] if duration < len(durations) else None)
            candidate = _order([*self.events, event], dims)
            if not allowed(candidate):
                return  # over the budget: the step adds nothing (and the shrinker drops it)
            self.events = candidate
            stack = tuple(e.entry() for e in candidate)
            trial = evaluate(list(stack), seed=seed, events=len(candidate))
            value = trial.metric(metric)
            self.value = value if math.isfinite(value) else self.value
            if not trial.passed:
                raise _Found(candidate, stack, trial)

        def teardown(self) -> None:
            if math.isfinite(self.value):
                from hypothesis import target

                target(self.value, label=metric)

    config = settings(
        max_examples=max_examples, deadline=None, database=None, derandomize=derandomize,
        suppress_health_check=list(HealthCheck), verbosity=Verbosity.quiet, report_multiple_bugs=False,
        phases=(Phase.explicit, Phase.generate, Phase.target, Phase.shrink),
        stateful_step_count=budget.max_events,
    )
    def fails(events: list[ScheduledEvent]) -> Trial | None:
        stack = tuple(e.entry() for e in events)
        trial = evaluate(list(stack), seed=seed, events=len(events))
        return None if trial.passed else trial

    try:
        run_state_machine_as_test(ScheduleMachine, settings=config)
    except _Found as found:
        events, trial = _polish(list(found.events), found.trial, fails, allowed, dims, grids, onsets,
                                durations)
        return ScheduleSearch(tuple(events), tuple(e.entry() for e in events), trial, budget,
                              tuple(evaluate.runs[first:]), evaluate.executed - executed0, examples[0])
    return ScheduleSearch((), (), None, budget, tuple(evaluate.runs[first:]), evaluate.executed - executed0,
                          examples[0])


def _polish(events: list[ScheduledEvent], trial: Trial, fails, allowed, dims: list[Dimension],
            grids: list[list[float]], onsets: list[float], durations: list[float]
            ) -> tuple[list[ScheduledEvent], Trial]:
    """Make hypothesis's shrunk schedule 1-minimal (its shrinker may keep a harmless first
    step): drop every event the failure does not need, then move each event one grid
    step simpler -- weaker, earlier, shorter -- while it still fails and stays within the
    budget. Every run is a
    cached trial of the evaluator, so what hypothesis already ran costs nothing."""
    changed = True
    while changed:
        changed = False
        for i in range(len(events)):
            rest = events[:i] + events[i + 1:]
            if rest and (t := fails(rest)) is not None:
                events, trial, changed = rest, t, True
                break
        if changed:
            continue
        for i, e in enumerate(events):
            grid = grids[next(k for k, d in enumerate(dims) if d is e.dimension)]
            options = []
            li = grid.index(e.level) if e.level in grid else -1
            if li > 0:
                options.append(ScheduledEvent(e.dimension, grid[li - 1], e.onset, e.duration))
            oi = onsets.index(e.onset) if e.onset in onsets else -1
            if oi > 0:
                options.append(ScheduledEvent(e.dimension, e.level, onsets[oi - 1], e.duration))
            di = len(durations) if e.duration is None else durations.index(e.duration)
            if di > 0:
                options.append(ScheduledEvent(e.dimension, e.level, e.onset, durations[di - 1]))
            for option in options:
                candidate = _order(events[:i] + [option] + events[i + 1:], dims)
                if allowed(candidate) and (t := fails(candidate)) is not None:
                    events, trial, changed = candidate, t, True
                    break
            if changed:
                break
    return events, trial


def _build_at_bounds(dim: Dimension) -> None:
    """Build ``dim``'s wrapper at each bound on a tiny in-memory environment: its
    arguments are checked where they are defined (a PerturbationError naming them)."""
    from vio_gym.wrappers import perturb
    from vio_gym.wrappers.testing import tiny_env

    for bound in (dim.low, dim.high):
        if bound != dim.identity:
            perturb(tiny_env(frames=2), [dim.axis.entry(bound)]).close()


#: Keys of a schedule-search file (:func:`load_schedule_space`).
SPACE_KEYS = ("dimensions", "horizon", "onset_step", "duration_step", "budget")
_DIMENSION_KEYS = ("axis", "low", "high", "resolution", "label")


def load_schedule_space(path: Any) -> dict[str, Any]:
    """A schedule search's space from a YAML file, checked, errors naming the file and field::

        dimensions:                 # each: the text form, or a mapping
          - b_a=ImuBias.magnitude:0:0.5:0.05,sensor=accel
          - {axis: Occlusion.rate, low: 0, high: 0.8, resolution: 0.1, label: occluder, style: black}
        horizon: 4                  # s (optional: the sequence's duration)
        onset_step: 0.5             # s (optional)
        duration_step: 0.5          # s (optional)
        budget: {max_events: 2, max_strength: 1.0, max_duration: 3, max_energy: 2}

    Returns ``{"dimensions": [Dimension...]}`` plus the other keys given (``budget`` a
    :class:`ScheduleBudget`). A mapping dimension's keys other than ``axis``, ``low``,
    ``high``, ``resolution`` and ``label`` are the perturbation's fixed arguments, checked
    by the trust rules (:func:`vio_gym.trust.check_perturbation`) like any spec entry's.
    """
    from pathlib import Path

    from vio_gym.errors import PerturbationError
    from vio_gym.search.space import dimension, parse_dimension
    from vio_gym.yaml_input import load_yaml

    file = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise VioGymError(f"cannot read the file ({type(exc).__name__}: {exc})", file=file) from None
    data = load_yaml(text, file=file, strict=True)
    if not isinstance(data, dict):
        raise VioGymError(f"a schedule search file is a mapping of {list(SPACE_KEYS)}", file=file)
    unknown = [k for k in data if k not in SPACE_KEYS]
    if unknown:
        raise VioGymError(f"unknown key {unknown[0]!r}; a schedule search file takes {list(SPACE_KEYS)}",
                          file=file, field=str(unknown[0]))
    dims_in = data.get("dimensions")
    if not isinstance(dims_in, list) or not dims_in:
        raise VioGymError("a non-empty list of dimensions is needed", file=file, field="dimensions")
    if len(dims_in) > 100:
        raise VioGymError(f"at most 100 dimensions, got {len(dims_in)}", file=file, field="dimensions")
    out: dict[str, Any] = {"dimensions": []}
    for i, d in enumerate(dims_in):
        where = f"dimensions[{i}]"
        try:
            if isinstance(d, str):
                dim = parse_dimension(d)
            elif isinstance(d, dict):
                missing = [k for k in ("axis", "low", "high") if k not in d]
                if missing:
                    raise PerturbationError(f"missing key {missing[0]!r}", field=missing[0])
                fixed = {k: v for k, v in d.items() if k not in _DIMENSION_KEYS}
                if not all(isinstance(k, str) for k in fixed):
                    raise PerturbationError("argument names are strings", field="axis")
                label = d.get("label", "")
                if not isinstance(label, str):
                    raise PerturbationError(f"a label is a string, got {label!r}", field="label")
                if not isinstance(d["axis"], str):
                    raise PerturbationError(f"an axis is 'Name.argument', got {d['axis']!r}", field="axis")
                dim = dimension(d["axis"], d["low"], d["high"], d.get("resolution"), label=label, **fixed)
            else:
                raise PerturbationError(f"a dimension is its text form or a mapping, got {d!r}", field="")
            from vio_gym.trust import check_perturbation

            check_perturbation(dim.axis.name, dict(dim.axis.fixed), field="")
            _build_at_bounds(dim)
        except VioGymError as exc:
            sub = f"{where}.{exc.field}" if exc.field else where
            raise VioGymError(exc.message, file=file, field=sub) from None
        out["dimensions"].append(dim)
    for key in ("horizon", "onset_step", "duration_step"):
        if key in data:
            try:
                out[key] = check_number(data[key], key, low=0.0, low_open=True, high=366 * 86400.0)
            except VioGymError as exc:
                raise VioGymError(exc.message, file=file, field=key) from None
    if "budget" in data:
        b = data["budget"]
        names = ("max_events", "max_strength", "max_duration", "max_energy")
        if not isinstance(b, dict) or any(k not in names for k in b):
            bad = next((k for k in b if k not in names), None) if isinstance(b, dict) else None
            raise VioGymError(f"a budget is a mapping of {list(names)}" + (f"; unknown key {bad!r}" if bad else ""),
                              file=file, field="budget" if bad is None else f"budget.{bad}")
        try:
            out["budget"] = ScheduleBudget(**b)
        except VioGymError as exc:
            raise VioGymError(exc.message, file=file, field=f"budget.{exc.field}") from None
    return out


__all__ = ["SPACE_KEYS", "ScheduleBudget", "ScheduleSearch", "ScheduledEvent", "find_schedule_failure", "level_grid",
           "load_schedule_space"]
