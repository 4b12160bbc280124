"""The adversary examples run as written, on tiny settings (the scripted estimator, 2.5 s)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTED = "vio_gym.testing.scripted:ScriptedEvents"
TINY = ["--estimator", SCRIPTED, "--config", json.dumps({"max_accel_step": 0.25, "max_occlusion": 0.4}),
        "--duration", "2.5", "--hold", "5", "--budget", "30"]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.parametrize("name, extra", [
    ("adversary_random", ["--episodes", "2"]),
    ("adversary_greedy", []),
    ("adversary_optimise", ["--iterations", "1", "--population", "2", "--elite", "1"]),
])
def test_example_runs_and_compares_with_the_static_worst_case(tmp_path, capsys, name, extra):
    out = tmp_path / f"{name}.json"
    assert _load(name).main([*TINY, *extra, "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "the static worst case at budget 30" in text
    result = json.loads(out.read_text())
    attacks = result["attacks"]
    assert attacks and all(0.0 <= a["spent"] <= 30.0 + 1e-9 for a in attacks)
    assert result["best"] == max(a["total_reward"] for a in attacks)
    static = result["static"]
    # the static attack is one constant level from the first frame an action reaches:
    # 30 over the 50 frames after the first, on one axis (0.6) or shared (0.3 each)
    levels = [knot[1] for e in static["schedule"] for knot in e["steps"] if knot[1] > 0]
    assert levels and (all(v == pytest.approx(0.6) for v in levels) or all(v == pytest.approx(0.3) for v in levels))
    assert static["spent"] == pytest.approx(30.0)
    # a played attack replays as an ordinary stack, with the same outcome
    from vio_gym.search import Evaluator

    ev = Evaluator(SCRIPTED, "synthetic/tunnel", estimator_config={"max_accel_step": 0.25, "max_occlusion": 0.4},
                   sequence_options={"duration": 2.5})
    best = max(attacks, key=lambda a: a["total_reward"])
    assert ev(best["schedule"], seed=0).failed == best["failed"]
