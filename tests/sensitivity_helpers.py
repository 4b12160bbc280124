"""What the global-sensitivity tests share: the analytic estimator's configuration (its
response a·z1² + b·z1·z2 + c·z3 of the focal scale and the two noise-density exponents)
and a scenario of it with given protocols, swept through the real machinery."""

from __future__ import annotations

from pathlib import Path

import yaml

from vio_gym.sweep import load_scenario, run_sweep

#: The perturbation levels the analytic estimator reads, with the ranges it maps to [-1, 1].
INPUTS = [
    {"reading": "focal_scale", "range": [0.9, 1.1]},
    {"reading": "accel_noise_x", "range": [-2.0, 2.0]},
    {"reading": "gyro_noise_x", "range": [-2.0, 2.0]},
]
#: a, b, c of a z1^2 + b z1 z2 + c z3.
POLY = [1.0, 0.8, 0.5]
POLYNOMIAL = {"function": "polynomial", "coefficients": POLY, "inputs": INPUTS}
#: The same three parameters as a global protocol's (the level tables f, sigma_a, sigma_g).
PARAMETERS = {"f": {"range": [0.9, 1.1]}, "sigma_a": {}, "sigma_g": {}}
ESTIMATOR = "vio_gym.testing.analytic:AnalyticResponse"


def analytic_scenario(name: str, protocols: dict, config: dict | None = None, *, metric: str = "final_ate_rmse",
                      duration: float = 1.0, baseline: bool = False) -> str:
    """A scenario (YAML text) of the analytic estimator on ``duration`` s of the tunnel."""
    return yaml.safe_dump({
        "name": name,
        "sequences": [{"id": "synthetic/tunnel", "options": {"duration": duration}}],
        "estimators": [{"name": ESTIMATOR, "label": "analytic", "config": config or POLYNOMIAL}],
        "seeds": [0],
        "baseline": baseline,
        "timeout": 300,
        "metric": metric,
        "failure_rule": {"lost_timeout": 0.3},
        "levels": "paper",
        "protocols": protocols,
    }, sort_keys=False)


def sweep(folder: Path, name: str, text: str, **kw):
    """Write ``text`` as ``folder/name.yaml`` and sweep it into ``folder/name``:
    (scenario, summary, results folder)."""
    path = folder / f"{name}.yaml"
    path.write_text(text)
    scenario = load_scenario(path, allow_import=True)
    summary = run_sweep(scenario, folder / name, workers=2, progress=False, **kw)
    return scenario, summary, folder / name
