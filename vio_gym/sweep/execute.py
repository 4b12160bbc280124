"""Execute one run in this process: environment + perturbations + estimator + episode.

:func:`execute_run` never raises for a problem of the run itself: it returns a
:class:`RunRecord` whose status says what happened (``ok``, ``failed`` by the failure
rule or by an estimator exception, ``error`` when the run could not be set up, when the
harness's side of it raised -- the data, the environment, a perturbation, a full disk
under the frame cache -- or when it is too short to judge, ``invalid input: ...``). A crash
of native code kills the process; :func:`vio_gym.sweep.isolation.run_isolated` records
that case.
"""

from __future__ import annotations

import importlib
import platform
import sys
import time
import traceback
from dataclasses import replace
from functools import lru_cache
from typing import Any

from vio_gym.errors import EstimatorError, SequenceError, VioGymError
from vio_gym.sweep.spec import RunRecord, RunSpec, thaw


@lru_cache(maxsize=1)
def versions() -> dict[str, str]:
    """Versions of vio_gym, Python, the main libraries and the host that ran a run."""
    from importlib import metadata

    from vio_gym.wrappers.occluder_actor import ACTOR_VERSION

    out = {"vio_gym": _version("vio-gym"), "python": platform.python_version(), "host": platform.node(),
           "occluder_actor": str(ACTOR_VERSION)}  # the rendered actor's pixels
    for dist in ("numpy", "scipy", "gymnasium", "opencv-python-headless"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    return out


def _version(dist: str) -> str:
    from importlib import metadata

    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        import vio_gym

        return vio_gym.__version__


def make_run_estimator(name: str, config: dict[str, Any]) -> Any:
    """The estimator of a run: a registered name, or ``module:Class`` (not registered)."""
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            cls = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise EstimatorError(f"cannot load estimator {name!r} ({exc})", field="estimator") from None
        return cls(**config)
    from vio_gym.estimators import make_estimator

    return make_estimator(name, **config)


def make_run_env(spec: RunSpec) -> Any:
    """The (perturbed) environment of a run."""
    from vio_gym.env import VioEnv

    env = VioEnv(spec.sequence, sequence_options=thaw(spec.sequence_options), **thaw(spec.failure_rule))
    if spec.perturbations:
        from vio_gym.wrappers import perturb

        env = perturb(env, thaw(spec.perturbations))
    return env


def _short_exc(exc: BaseException) -> str:
    if isinstance(exc, VioGymError):
        return str(exc)
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" at {frames[-1].filename.rsplit('/', 1)[-1]}:{frames[-1].lineno}" if frames else ""
    from vio_gym.run.episode import disk_full

    what = "disk full: " if disk_full(exc) else ""
    return f"{what}{type(exc).__name__}: {exc}{where}"


def _float(x: Any) -> Any:
    if isinstance(x, bool):  # flags (silent_divergence) stay flags
        return x
    try:
        return float(x)
    except (TypeError, ValueError):
        return x


def execute_run(spec: RunSpec) -> RunRecord:
    """Run ``spec`` here and now; see the module docstring for the statuses.

    A finished run's metrics hold ``run_cpu_time``: the CPU seconds the whole run cost
    (this process, every thread, from the environment's set-up to the scores, plus the
    estimator's child processes: those it started and reaped during the run, as the OS
    counts them, or -- for one still running -- as it last reported it,
    ``child_cpu_seconds``, see :func:`vio_gym.run.realtime.cpu_clock`), beside
    ``cost_total`` (the estimator's steps alone); ``vio-gym paper`` sums it into a
    protocol's CPU-hours."""
    started = time.time()
    cpu_started = time.process_time()
    children_started = _reaped_children_cpu()
    child_cpu = 0.0
    env = estimator = None
    stage = "environment"
    try:
        env = make_run_env(spec)
        from vio_gym.run.episode import too_short_to_judge

        short = too_short_to_judge(env)
        if short is not None:
            stage = "invalid input"
            raise SequenceError(short, field="duration")
        pert_spec: list = []
        if spec.perturbations:
            from vio_gym.wrappers import perturbation_spec

            pert_spec = perturbation_spec(env)
        stage = "estimator"
        estimator = make_run_estimator(spec.estimator, thaw(spec.estimator_config))
        stage = "episode"
        from vio_gym.run.episode import run_episode
        from vio_gym.run.realtime import child_cpu_seconds

        result = run_episode(env, estimator, seed=spec.seed, ground_truth=thaw(spec.ground_truth) or None,
                             realtime=thaw(spec.realtime) or None)
        child_cpu = child_cpu_seconds(estimator)
        stage = "scoring"
        truth = body_truth(env.unwrapped.sequence)
    except Exception as exc:  # noqa: BLE001 - every setup problem becomes a recorded error
        return RunRecord(
            spec=spec,
            status="error",
            reason=f"{stage}: {_short_exc(exc)}",
            versions=versions(),
            started=started,
            finished=time.time(),
        )
    finally:
        for obj in (estimator, env):
            if obj is not None:
                try:
                    obj.close()
                except Exception:  # noqa: BLE001, S110 - closing must not hide the result
                    pass
    record = record_from_episode(spec, result, pert_spec, started, truth)
    # the native workers are closed (and reaped) by run_episode: the OS's count of them
    children = max(_reaped_children_cpu() - children_started, child_cpu)
    run_cpu = time.process_time() - cpu_started + children
    return replace(record, metrics={**record.metrics, "run_cpu_time": run_cpu},
                   versions={**record.versions, "estimator": estimator_version(estimator)})


def _reaped_children_cpu() -> float:
    """CPU seconds (user + system) of this process's terminated, reaped children so far."""
    try:
        import resource
    except ImportError:  # pragma: no cover - not a POSIX system
        return 0.0
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return float(r.ru_utime + r.ru_stime)



def estimator_version(estimator: Any) -> str:
    """The ``version`` class attribute of an estimator (``"unversioned"`` if it has none),
    recorded with each run so a card or a comparison names the estimator's version."""
    return str(getattr(type(estimator), "version", "unversioned"))


def body_truth(sequence: Any) -> Any:
    """The sequence's ground truth as body poses ``T_W_B = T_W_G @ T_G_B`` (or None)."""
    from vio_gym.geometry import inv_T

    gt = getattr(sequence, "ground_truth", None)
    if gt is None or len(gt.t) < 2:
        return None
    return gt.transform(right=inv_T(sequence.calibration.T_B_G))


def _truth_at(truth: Any, times: Any) -> Any:
    if truth is None or times is None or len(times) == 0:
        return None
    inside = times[(times >= truth.t[0]) & (times <= truth.t[-1])]
    return truth.interpolate(inside) if inside.size else None


def record_from_episode(
    spec: RunSpec, result: Any, pert_spec: list, started: float, truth: Any = None
) -> RunRecord:
    """The record of a finished episode (a :class:`vio_gym.run.EpisodeResult`).

    ``truth`` (body poses) is sampled at the estimate's times, for the report's plots.
    """
    failure = result.failure
    reason = None
    failure_time = None
    if failure is not None:
        detail = failure.detail or ""
        reason = f"{failure.reason}: {detail}" if detail else str(failure.reason)
        if result.exception:
            last = [ln for ln in result.exception.strip().splitlines() if ln.strip()][-1:]
            reason += f" ({last[0].strip()})" if last and last[0].strip() not in reason else ""
        failure_time = float(failure.time)
    metrics = {k: _float(v) for k, v in dict(result.metrics).items() if not isinstance(v, str)}
    events, timeline = _events_of(result, truth)
    metrics.update(_event_columns(events))
    diagnostics = dict(result.diagnostics_summary or {})
    trajectory = result.final if result.final is not None and len(result.final) else result.online
    if trajectory is not None and len(trajectory) == 0:
        trajectory = None
    ground_truth = _truth_at(truth, None if trajectory is None else trajectory.t)
    return RunRecord(
        spec=spec,
        status="failed" if failure is not None else "ok",
        reason=reason,
        failure_time=failure_time,
        metrics=metrics,
        diagnostics={k: _float(v) for k, v in diagnostics.items()},
        perturbation_spec=tuple(pert_spec),
        versions=versions(),
        started=started,
        finished=time.time(),
        trajectory=trajectory,
        ground_truth=ground_truth,
        events=tuple(events),
        timeline=timeline,
    )


def _events_of(result: Any, truth: Any) -> tuple[list, dict | None]:
    """The run's scored events and their timeline (issue 29; ([], None) without events)."""
    events = list(getattr(result, "events", None) or [])
    if not events or truth is None:
        return events, None
    from vio_gym.metrics.events import timeline

    return events, timeline(result.record, truth, float(result.metrics["mission_start"]), events)


def _event_columns(events: list) -> dict[str, Any]:
    from vio_gym.metrics.events import event_columns

    return event_columns(events) if events else {}


if __name__ == "__main__":  # pragma: no cover - manual check of one run
    import json

    print(json.dumps(execute_run(RunSpec.from_dict(json.loads(sys.argv[1]))).to_json_dict(), indent=2))
