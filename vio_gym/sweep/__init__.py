"""Sweeps: scenario files expanded to runs, executed on a process pool, Dask or Ray,
stored atomically with a SQLite index, resumable after any kill.

Example:
    >>> from vio_gym.sweep import parse_scenario
    >>> s = parse_scenario({
    ...     "name": "tiny", "sequences": ["synthetic/tunnel"], "estimators": ["gt_replay"],
    ...     "seeds": 2, "protocols": {"oat": {"kind": "oat", "parameters": {"f": {
    ...         "perturbation": {"name": "FocalLengthError", "scale": "$level"},
    ...         "levels": [0.95, 1.0, 1.05]}}}}}, check_estimators=False)
    >>> len(s.expand())  # (1 baseline + 3 levels) x 2 seeds
    8
"""

from vio_gym.sweep.execute import execute_run
from vio_gym.sweep.isolation import run_isolated
from vio_gym.sweep.runner import SweepSummary, run_sweep
from vio_gym.sweep.scenario import Parameter, Protocol, Scenario, load_scenario, parse_scenario
from vio_gym.sweep.spec import RunRecord, RunSpec
from vio_gym.sweep.store import ResultStore

__all__ = [
    "Parameter",
    "Protocol",
    "ResultStore",
    "RunRecord",
    "RunSpec",
    "Scenario",
    "SweepSummary",
    "execute_run",
    "load_scenario",
    "parse_scenario",
    "run_isolated",
    "run_sweep",
]
