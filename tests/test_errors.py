"""Errors survive processes: every vio_gym error pickles, prints its message, and arrives
with it from an ``AsyncVectorEnv`` worker, a process pool and a sweep's run process."""

from __future__ import annotations

import pickle
from concurrent.futures import ProcessPoolExecutor

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AsyncVectorEnv
from test_env_support import register_tiny

import vio_gym.metrics.alignment  # noqa: F401 - defines DegenerateAlignment
import vio_gym.vocabulary  # noqa: F401 - defines VocabularyError
from vio_gym.errors import ActionError, PerturbationError, VioGymError
from vio_gym.testing import EstimatorCheckError, TrackingError
from vio_gym.testing.tracking import Trial


def _all_error_classes() -> list[type[VioGymError]]:
    try:
        import vio_gym_adapters.orbslam3.process  # noqa: F401 - defines OrbSlam3Died
    except ImportError:  # pragma: no cover - the adapters ship with vio_gym
        pass
    out, todo = [], [VioGymError]
    while todo:
        cls = todo.pop()
        out.append(cls)
        todo.extend(cls.__subclasses__())
    return sorted(set(out), key=lambda c: c.__qualname__)


ERRORS = _all_error_classes()


def _example(cls: type[VioGymError]) -> VioGymError:
    return cls("level 2 is out of range", file="spec.yaml", field="[0] Occlusion.rate", line=4)


def test_every_error_class_is_found():
    names = {c.__name__ for c in ERRORS}
    assert {"VioGymError", "PerturbationError", "BagError", "DegenerateAlignment", "VocabularyError"} <= names


@pytest.mark.parametrize("cls", ERRORS, ids=lambda c: c.__name__)
def test_every_vio_gym_error_pickles_with_its_message_file_field_and_line(cls):
    err = _example(cls)
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is cls
    assert str(back) == str(err) == "spec.yaml:4: [0] Occlusion.rate: level 2 is out of range"
    assert (back.message, back.file, back.field, back.line) == (err.message, err.file, err.field, err.line)


@pytest.mark.parametrize("cls", ERRORS, ids=lambda c: c.__name__)
def test_rebuilding_an_error_from_itself_keeps_its_message(cls):
    # AsyncVectorEnv re-raises a worker's error as ``type(err)(err)``
    err = _example(cls)
    again = cls(err)
    assert str(again) == str(err) and again.field == err.field and again.line == 4
    assert isinstance(str(again), str)


def test_assertion_errors_of_the_testing_package_pickle_too():
    trial = Trial(perturbations=({"name": "FrameDrop", "rate": 0.3},), seed=1, status="failed",
                  reason="lost", failure_time=2.5, metrics={"ate_rmse": 0.2})
    err = TrackingError("gt_replay did not track", trial)
    back = pickle.loads(pickle.dumps(err))
    assert str(back) == "gt_replay did not track" and back.trial == trial
    assert str(TrackingError(err)) == str(err) and TrackingError(err).trial == trial
    check = pickle.loads(pickle.dumps(EstimatorCheckError("step returned None")))
    assert str(check) == "step returned None"


def _raise(cls_name: str) -> None:
    cls = next(c for c in _all_error_classes() if c.__name__ == cls_name)
    raise _example(cls)


def test_errors_raised_in_a_process_pool_arrive_with_their_message():
    with ProcessPoolExecutor(max_workers=2) as pool:
        futures = {c: pool.submit(_raise, c.__name__) for c in ERRORS}
        for cls, fut in futures.items():
            exc = fut.exception(timeout=60)
            assert type(exc) is cls
            assert str(exc) == "spec.yaml:4: [0] Occlusion.rate: level 2 is out of range"


def test_an_error_in_an_async_vector_env_worker_arrives_with_its_message():
    env_id = register_tiny()
    envs = AsyncVectorEnv([lambda: gymnasium.make(env_id) for _ in range(2)], shared_memory=False)
    try:
        envs.reset(seed=0)
        bad = {"pose": np.full((2, 7), np.nan), "status": np.zeros(2, dtype=np.int64)}
        with pytest.raises(ActionError) as info:
            envs.step(bad)
        assert "action.pose" in str(info.value) and "finite" in str(info.value)
    finally:
        envs.close(terminate=True)


def test_a_perturbation_error_in_a_sweep_run_process_keeps_its_message():
    from vio_gym.sweep.isolation import run_isolated
    from vio_gym.sweep.spec import RunSpec

    spec = RunSpec(sequence="synthetic/tunnel", sequence_options={"duration": 1.0},
                   perturbations=({"name": "Occlusion", "rate": 0.5, "depth": -1.0},))
    record = run_isolated(spec, timeout=120)
    assert record.status == "error"
    assert "[0] Occlusion.depth" in record.reason and "must be > 0" in record.reason, record.reason
    with pytest.raises(PerturbationError, match=r"\[0\] Occlusion.depth: must be > 0"):
        from vio_gym.sweep.execute import make_run_env

        make_run_env(spec)
