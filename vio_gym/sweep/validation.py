"""Everything a sweep will run, checked before anything runs or is written.

:func:`validate_runs` takes expanded runs (any protocol kind's :class:`RunSpec` objects)
and *builds*, without running, each distinct piece once:

- each estimator with its config (the factory is called and the object closed), so an
  unknown config key or a bad value fails here;
- each sequence's environment with the failure rule, so a sequence that cannot be
  opened or a bad rule fails here, and so does one too short to judge a run on: fewer
  than :data:`MIN_FRAMES` frames (a ``duration: 1e-9`` plays one frame, and ATE,
  coverage and the failure rule need a trajectory);
- each distinct perturbation stack on that environment, so an unknown wrapper or
  argument, a unit that does not fit, a non-finite or out-of-range level fails here.

A failure raises the typed error of the part (EstimatorError, SequenceError,
PerturbationError ...) with the file and a key the user can find: the caller maps a run
to the key that produced it (:func:`scenario_fields` for scenario files; a command line
passes its flags). :func:`validate_scenario` is what ``vio-gym sweep`` (and
``--dry-run``) calls; a new protocol kind needs nothing here beyond tags that say where
its runs come from (``protocol`` plus ``parameter``/``level`` or ``axes``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from os import PathLike
from typing import Any

from vio_gym.errors import EstimatorError, PerturbationError, SequenceError, VioGymError
from vio_gym.sweep.spec import RunSpec, canonical_json, thaw

#: The fewest frames a sequence must play for a run on it to be judged: 10 (0.45 s of
#: the 20 Hz synthetic tunnel; an alignment needs 3 poses, a lost timeout a few frames).
MIN_FRAMES = 10

#: ``spec -> (field, detail)``: where in the input a run's estimator or stack comes from.
FieldOf = Callable[[RunSpec], "tuple[str, str]"]


@dataclass(frozen=True)
class Validated:
    """What :func:`validate_runs` built: counts, and each sequence's duration (s) by
    ``environment_key`` (what an ETA needs)."""

    runs: int
    estimators: int
    environments: int
    stacks: int
    durations: dict[str, float] = field(default_factory=dict)


def environment_key(spec: RunSpec) -> str:
    """The key of the environment a run plays (sequence, its options, failure rule)."""
    return canonical_json([spec.sequence, thaw(spec.sequence_options), thaw(spec.failure_rule)])


def _detail(message: str, detail: str) -> str:
    return f"{detail}: {message}" if detail else message


def _inner(exc: VioGymError) -> str:
    return f"{exc.field}: {exc.message}" if exc.field else exc.message


def validate_runs(
    specs: Sequence[RunSpec],
    *,
    file: str | PathLike[str] | None = None,
    estimator_field: FieldOf | None = None,
    sequence_field: FieldOf | None = None,
    stack_field: FieldOf | None = None,
) -> Validated:
    """Build every distinct estimator, environment and perturbation stack of ``specs``.

    Args:
        specs: the runs.
        file: the file the runs come from (named in errors).
        estimator_field, sequence_field, stack_field: map a run to ``(field, detail)``,
            the key of ``file`` (or the flag) its estimator, sequence or perturbation
            stack comes from, and a detail (the level) added to the message.

    Raises:
        VioGymError: the first piece that cannot be built, naming file and field.
    """
    from vio_gym.env import VioEnv
    from vio_gym.sweep.execute import make_run_estimator
    from vio_gym.wrappers import perturb

    def default(kind: str) -> FieldOf:
        return lambda spec: (kind, "")

    estimator_field = estimator_field or default("estimator")
    sequence_field = sequence_field or default("sequence")
    stack_field = stack_field or default("perturbations")

    estimators: set[str] = set()
    for spec in specs:
        key = canonical_json([spec.estimator, thaw(spec.estimator_config)])
        if key in estimators:
            continue
        estimators.add(key)
        try:
            est = make_run_estimator(spec.estimator, thaw(spec.estimator_config))
        except VioGymError as exc:
            where, detail = estimator_field(spec)
            raise EstimatorError(_detail(exc.message, detail), file=file, field=where) from None
        except Exception as exc:  # noqa: BLE001 - a factory's own error, named as the user's input
            where, detail = estimator_field(spec)
            raise EstimatorError(_detail(f"{type(exc).__name__}: {exc}", detail), file=file, field=where) from None
        close = getattr(est, "close", None)
        if callable(close):
            try:
                close()
            except Exception:  # noqa: BLE001, S110 - closing an unused estimator must not matter
                pass

    envs: dict[str, Any] = {}
    durations: dict[str, float] = {}
    stacks: set[str] = set()
    try:
        for spec in specs:
            ekey = environment_key(spec)
            env = envs.get(ekey)
            if env is None:
                try:
                    env = VioEnv(spec.sequence, sequence_options=thaw(spec.sequence_options),
                                 **thaw(spec.failure_rule))
                except VioGymError as exc:
                    where, detail = sequence_field(spec)
                    raise type(exc)(_detail(f"sequence {spec.sequence!r}: {_inner(exc)}", detail),
                                    file=file, field=where) from None
                except (TypeError, ValueError) as exc:
                    where, detail = sequence_field(spec)
                    raise SequenceError(_detail(f"sequence {spec.sequence!r}: {exc}", detail),
                                        file=file, field=where) from None
                envs[ekey] = env
                durations[ekey] = float(env.sequence.duration)
                if len(env.sequence) < MIN_FRAMES:
                    where, detail = sequence_field(spec)
                    raise SequenceError(_detail(
                        f"sequence {spec.sequence!r} plays {len(env.sequence)} frame(s) "
                        f"({env.sequence.duration:.3g} s): a run needs at least {MIN_FRAMES} to be judged "
                        "(give a longer duration)", detail), file=file, field=where)
            if not spec.perturbations:
                continue
            skey = canonical_json(thaw(spec.perturbations))
            if skey in stacks:
                continue
            stacks.add(skey)
            try:
                perturb(env, thaw(spec.perturbations))
            except VioGymError as exc:
                where, detail = stack_field(spec)
                raise PerturbationError(_detail(_inner(exc), detail), file=file, field=where) from None
            except Exception as exc:  # noqa: BLE001 - a wrapper's own error, named as the user's input
                where, detail = stack_field(spec)
                raise PerturbationError(_detail(f"{type(exc).__name__}: {exc}", detail), file=file,
                                        field=where) from None
    finally:
        for env in envs.values():
            env.close()
    return Validated(runs=len(specs), estimators=len(estimators), environments=len(envs), stacks=len(stacks),
                     durations=durations)


def scenario_fields(scenario: Any) -> tuple[FieldOf, FieldOf, FieldOf]:
    """``(estimator_field, sequence_field, stack_field)`` of a scenario's runs: the key of
    the scenario file each run's estimator, sequence and perturbation stack come from."""
    labels = {label: i for i, (_, _, label) in enumerate(scenario.estimators)}
    sequences = {}
    for i, (sid, options) in enumerate(scenario.sequences):
        sequences.setdefault(canonical_json([sid, thaw(options)]), i)
    kinds = {p.name: p.kind for p in scenario.protocols}

    def estimator_field(spec: RunSpec) -> tuple[str, str]:
        i = labels.get(spec.label)
        return (f"estimators[{i}].config" if i is not None else "estimators"), f"estimator {spec.estimator!r}"

    def sequence_field(spec: RunSpec) -> tuple[str, str]:
        i = sequences.get(canonical_json([spec.sequence, thaw(spec.sequence_options)]))
        return (f"sequences[{i}]" if i is not None else "sequences"), ""

    def stack_field(spec: RunSpec) -> tuple[str, str]:
        return protocol_field(spec, kinds)

    return estimator_field, sequence_field, stack_field


def protocol_field(spec: RunSpec, kinds: dict[str, str] | None = None) -> tuple[str, str]:
    """``(field, detail)`` of a run's place in its protocol: what its kind says
    (:attr:`~vio_gym.sweep.protocols.ProtocolKind.field`: the label of a ``list`` run), else
    from its tags: the parameter and level of an ``oat`` run, the point of a grid (or any
    kind whose runs carry ``axes``)."""
    from vio_gym.sweep.protocols import KINDS

    tags = spec.tags
    proto = str(tags.get("protocol", ""))
    kind = KINDS.get((kinds or {}).get(proto, ""))
    where = f"protocols.{proto}" if proto else "protocols"
    if kind is not None and kind.field is not None:
        return kind.field(where, tags)
    parameter, level, axes = tags.get("parameter"), tags.get("level"), tags.get("axes")
    if parameter is not None:
        return f"{where}.parameters.{parameter}", "" if level is None else f"level {level!r}"
    if axes:
        point = ", ".join(f"{k}={v!r}" for k, v in dict(axes).items())
        return where, f"point {point}"
    return where, ""


def validate_scenario(scenario: Any, specs: Sequence[RunSpec] | None = None) -> Validated:
    """Check a scenario as a sweep would run it, before anything runs or is written:
    every registered estimator is available, then :func:`validate_runs` on its runs."""
    check_available(scenario)
    specs = scenario.expand() if specs is None else specs
    est, seq, stack = scenario_fields(scenario)
    probes = getattr(scenario, "range_probes", None)
    if callable(probes) and probes():  # global designs: each parameter's range, named, first
        validate_runs(probes(), file=scenario.path, estimator_field=est, sequence_field=seq, stack_field=stack)
    return validate_runs(specs, file=scenario.path, estimator_field=est, sequence_field=seq, stack_field=stack)


def check_available(scenario: Any) -> None:
    """Raise EstimatorError naming the key if a registered estimator cannot run here."""
    names = [(i, name) for i, (name, _, _) in enumerate(scenario.estimators) if ":" not in name]
    if not names:
        return
    from vio_gym.estimators import estimator_status

    status = estimator_status()
    for i, name in names:
        ok, why = status.get(name, (True, ""))
        if not ok:
            raise EstimatorError(f"estimator {name!r} is unavailable: {why}", file=scenario.path,
                                 field=f"estimators[{i}].name")
