"""Protocol kinds are modules the scenario parser looks up: each kind's module validates
its keys and expands to points, a new kind is one ``register`` call, ``vio_gym.sweep``
never imports ``vio_gym.sensitivity``, and every protocol may carry its own seeds."""

from __future__ import annotations

import ast
import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from vio_gym.errors import ScenarioError
from vio_gym.sweep.protocols import KINDS, Protocol, ProtocolKind, register
from vio_gym.sweep.protocols.common import Checker
from vio_gym.sweep.scenario import load_scenario, parse_scenario, scenario_summary

ROOT = Path(__file__).resolve().parents[1]

BASE = {
    "name": "t",
    "sequences": [{"id": "synthetic/tunnel", "options": {"duration": 3.0}}],
    "estimators": ["gt_replay", {"name": "dead_reckoning", "label": "dr"}],
    "levels": "paper",
}


def parse(protocols: dict, **top) -> object:
    return parse_scenario({**BASE, **top, "protocols": protocols}, check_estimators=False)


# -- no import cycle -----------------------------------------------------------------------
def _imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
    return out


def test_no_module_of_sweep_imports_sensitivity() -> None:
    """Every import statement (top level or inside a function) of vio_gym/sweep/: none
    names vio_gym.sensitivity; vio_gym.sensitivity may import vio_gym.sweep."""
    files = sorted((ROOT / "vio_gym" / "sweep").rglob("*.py"))
    assert len(files) > 10
    bad = {str(f.relative_to(ROOT)): m for f in files for m in _imports_of(f)
           if m == "vio_gym.sensitivity" or m.startswith("vio_gym.sensitivity.")}
    assert bad == {}
    # and the scan sees the other direction
    assert any(m.startswith("vio_gym.sweep") for f in (ROOT / "vio_gym" / "sensitivity").glob("*.py")
               for m in _imports_of(f))


@pytest.mark.slow
@pytest.mark.parametrize("first", ["vio_gym.sweep", "vio_gym.sensitivity.design"])
def test_each_package_imports_alone_in_a_fresh_interpreter(first: str) -> None:
    code = (f"import sys, {first}\n"
            "from vio_gym.sweep import load_scenario\n"
            "s = load_scenario('scenarios/global_demo.yaml', check_estimators=False)\n"
            "assert len(s.expand()) == 110\n"
            "print(any(m == 'vio_gym.sensitivity' or m.startswith('vio_gym.sensitivity.') for m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    # a global design planned without the analysis package loaded (unless asked for first)
    assert out.stdout.strip() == ("True" if first.startswith("vio_gym.sensitivity") else "False")


def test_the_analysis_names_the_designs_of_the_sweep() -> None:
    from vio_gym.sensitivity import design as old
    from vio_gym.sweep.protocols import design as new

    assert old.Design is new.Design and old.sample_design is new.sample_design and old.Factor is new.Factor


# -- kinds are modules ---------------------------------------------------------------------
def test_builtin_kinds_are_one_module_each_and_the_parser_has_no_kind_branch() -> None:
    assert list(KINDS) == ["oat", "grid", "list", "morris", "sobol"]
    modules = {k: v.parse.__module__ for k, v in KINDS.items()}
    assert modules == {"oat": "vio_gym.sweep.protocols.oat", "grid": "vio_gym.sweep.protocols.grid",
                       "list": "vio_gym.sweep.protocols.listed", "morris": "vio_gym.sweep.protocols.morris",
                       "sobol": "vio_gym.sweep.protocols.sobol"}
    text = (ROOT / "vio_gym" / "sweep" / "scenario.py").read_text(encoding="utf-8")
    tree = ast.parse(text)
    kind_literals = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and n.value in KINDS]
    assert kind_literals == []  # the parser names no kind: it looks kinds up
    assert len(text.splitlines()) < 800


def test_every_kind_declares_its_keys_trust_kinds_and_none_names_code_or_files() -> None:
    from vio_gym.trust import KINDS as TRUST_KINDS
    from vio_gym.trust import VALUE

    for name, kind in KINDS.items():
        assert set(kind.keys) <= set(kind.trust), name
        assert set(kind.trust.values()) <= set(TRUST_KINDS), name
        assert set(kind.trust.values()) == {VALUE}, name  # a protocol key names no code and no file
        assert {"kind", "seeds"} <= set(kind.all_keys())


def test_an_unknown_key_of_a_kind_names_the_file_the_key_and_the_kinds_keys(tmp_path: Path) -> None:
    p = tmp_path / "s.yaml"
    p.write_text("sequences: [synthetic/tunnel]\nestimators: [gt_replay]\nprotocols:\n"
                 "  g: {kind: grid, axes: {p: [1, 2]}, perturbation: {name: Occlusion, rate: $p}, trajectories: 3}\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(p, check_estimators=False)
    text = str(info.value)
    assert "\n" not in text and str(p) in text and "protocols.g.trajectories" in text
    assert "axes, perturbation, table" in text and "seeds" in text


def test_a_new_kind_is_one_register_call(tmp_path: Path) -> None:
    """A toy kind 'repeat': one perturbation, ``times`` copies tagged by their index."""
    def parse_repeat(c: Checker, name: str, entry: dict, key: str, tables: dict) -> Protocol:
        times = c.count(entry["times"], f"{key}.times", low=1, high=10)
        from vio_gym.sweep.protocols.common import stack

        template = stack(c, entry["perturbation"], f"{key}.perturbation")
        return Protocol(name, "repeat", runs=tuple((f"copy{i}", template) for i in range(times)))

    def points(proto: Protocol):
        for label, st in proto.runs:
            yield {"parameter": label, "level": int(label[4:])}, st

    def summary(proto: Protocol, designs) -> dict:
        return {"parameters": [], "axes": [], "copies": len(proto.runs)}

    kind = ProtocolKind(name="repeat", keys={"times": True, "perturbation": True}, parse=parse_repeat,
                        points=points, summary=summary, trust={"times": "value", "perturbation": "value"})
    register(kind)
    try:
        with pytest.raises(ValueError, match="twice"):
            register(kind)
        s = parse({"r": {"kind": "repeat", "times": 3, "seeds": [7],
                         "perturbation": {"name": "MotionBlur", "length": 5}}}, baseline=False)
        specs = s.expand()
        assert len(specs) == 3 * 2 and {sp.seed for sp in specs} == {7}
        assert sorted({sp.tags["level"] for sp in specs}) == [0, 1, 2]
        assert scenario_summary(s)["protocols"][0]["copies"] == 3
        with pytest.raises(ScenarioError, match="protocols.r.times"):
            parse({"r": {"kind": "repeat", "times": 0, "perturbation": {"name": "MotionBlur", "length": 5}}})
    finally:
        del KINDS["repeat"]
    with pytest.raises(ScenarioError, match="must be one of oat, grid, list, morris, sobol"):
        parse({"r": {"kind": "repeat", "times": 3}})


def test_a_kind_without_trust_kinds_for_its_keys_is_refused() -> None:
    with pytest.raises(ValueError, match="trust kind for times"):
        register(ProtocolKind(name="untrusted", keys={"times": True}, parse=lambda *a: None,
                              points=lambda p: iter(()), summary=lambda p, d: {}))
    assert "untrusted" not in KINDS


# -- per-protocol seeds ----------------------------------------------------------------------
OAT = {"kind": "oat", "parameters": {"f": {"levels": [0.95, 1.05]}}}
GRID = {"kind": "grid", "axes": {"p": [10, 50]}, "perturbation": {"name": "Occlusion", "rate": "$p*0.01"}}


def test_protocol_seeds_replace_the_scenarios_and_the_baseline_takes_them_all() -> None:
    s = parse({"oat": {**OAT, "seeds": 3}, "grid": {**GRID, "seeds": [5]}, "list": {
        "kind": "list", "runs": [{"label": "clean", "perturbations": []}]}}, seeds=[0])
    specs = s.expand()
    seeds_of = {}
    for sp in specs:
        seeds_of.setdefault(sp.tags["protocol"], set()).add(sp.seed)
    assert seeds_of == {"baseline": {0, 1, 2, 5}, "oat": {0, 1, 2}, "grid": {5}, "list": {0}}
    # (4 baseline + 2 levels x 3 + 2 cells x 1 + 1) x 2 estimators
    assert len(specs) == (4 + 6 + 2 + 1) * 2
    # a run's id is its spec: the oat runs of seed 0 are those of the scenario without own seeds
    plain = {sp.run_id for sp in parse({"oat": OAT}, seeds=[0]).expand() if sp.tags["protocol"] == "oat"}
    assert plain == {sp.run_id for sp in specs if sp.tags["protocol"] == "oat" and sp.seed == 0}
    summary = scenario_summary(s)
    assert [p.get("seeds") for p in summary["protocols"]] == [[0, 1, 2], [5], None]
    assert summary["seeds"] == [0]


def test_a_global_design_with_its_own_seeds_plans_its_points_per_seed() -> None:
    s = parse({"m": {"kind": "morris", "trajectories": 2, "seeds": [3, 4], "parameters": {"b_a": {}, "f": {}}}},
              baseline=False)
    runs = s.design_runs()["m"]
    assert sorted({r["seed"] for r in runs}) == [3, 4] and len(runs) == 2 * 2
    ids = {sp.run_id for sp in s.expand()}
    assert all(len(r["run_ids"]) == 6 and set(r["run_ids"]) <= ids for r in runs)
    assert {sp.seed for sp in s.range_probes()} == {3}


@pytest.mark.parametrize("value, where, what", [
    (0, "protocols.oat.seeds", "a seed count must be in"),
    ([1, 1], "protocols.oat.seeds", "holds a seed twice"),
    ([0, -1], "protocols.oat.seeds[1]", "must be an integer in"),
    ("3", "protocols.oat.seeds", "must be a list"),
    ([], "protocols.oat.seeds", "is empty"),
])
def test_a_bad_protocol_seed_names_the_file_and_the_key(tmp_path: Path, value, where, what) -> None:
    import yaml

    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump({**BASE, "protocols": {"oat": {**OAT, "seeds": value}}}))
    with pytest.raises(ScenarioError) as info:
        load_scenario(p, check_estimators=False)
    assert info.value.field == where and what in info.value.message and str(p) in str(info.value)
    assert "\n" not in str(info.value)


def test_protocol_seeds_null_is_the_scenarios() -> None:
    a = parse({"oat": {**OAT, "seeds": None}}, seeds=2)
    b = parse({"oat": OAT}, seeds=2)
    assert [sp.run_id for sp in a.expand()] == [sp.run_id for sp in b.expand()]
    assert dataclasses.asdict(a.protocols[0]) == dataclasses.asdict(b.protocols[0])


def test_the_documented_per_protocol_seeds_block_plans_as_it_says() -> None:
    import re

    import yaml

    text = (ROOT / "docs" / "sweeps.md").read_text(encoding="utf-8")
    section = text[text.index("## Seeds per protocol"):]
    block = yaml.safe_load(re.search(r"```yaml\n(.*?)```", section, re.S).group(1))
    s = parse({**block["protocols"]}, seeds=block["seeds"])
    seeds = {}
    for sp in s.expand():
        seeds.setdefault(sp.tags["protocol"], set()).add(sp.seed)
    assert seeds == {"baseline": {0, 1, 2}, "oat": {0, 1, 2}, "occlusion": {0}}


def test_validation_names_a_list_run_by_its_kinds_field() -> None:
    from vio_gym.errors import VioGymError
    from vio_gym.sweep.validation import validate_scenario

    s = parse({"extra": {"kind": "list", "runs": [
        {"label": "fine", "perturbations": []},
        {"label": "bad", "perturbations": [{"name": "MotionBlur", "length": -5}]}]}}, baseline=False)
    with pytest.raises(VioGymError) as info:
        validate_scenario(s)
    assert info.value.field.startswith("protocols.extra.runs") and "run 'bad'" in info.value.message


TOY_KIND = '''
from vio_gym.sweep.protocols import Protocol, ProtocolKind
from vio_gym.sweep.protocols.common import stack


def parse(c, name, entry, key, tables):
    return Protocol(name, "toy", runs=(("only", stack(c, entry["perturbation"], f"{key}.perturbation")),))


def points(proto):
    for label, st in proto.runs:
        yield {"parameter": label}, st


KIND = ProtocolKind(name="toy", keys={"perturbation": True}, parse=parse, points=points,
                    summary=lambda p, d: {"parameters": [], "axes": []}, trust={"perturbation": "value"})
'''


def test_an_installed_package_adds_a_kind_through_its_entry_point(tmp_path: Path) -> None:
    """A real distribution on the path (dist-info with an entry point of the group
    vio_gym.protocols), loaded when a scenario first names its kind."""
    (tmp_path / "toykind.py").write_text(TOY_KIND)
    info = tmp_path / "toykind-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toykind\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[vio_gym.protocols]\ntoy = toykind:KIND\n")
    code = ("import sys\n"
            "from vio_gym.sweep.protocols import KINDS, kind_names\n"
            "from vio_gym.sweep import parse_scenario\n"
            "assert 'toy' not in KINDS and 'toy' in kind_names()\n"
            "assert 'toykind' not in sys.modules\n"
            "s = parse_scenario({'sequences': ['synthetic/tunnel'], 'estimators': ['gt_replay'], 'protocols': {\n"
            "    't': {'kind': 'toy', 'seeds': 2, 'perturbation': {'name': 'MotionBlur', 'length': 3}}}},\n"
            "    check_estimators=False)\n"
            "print(len(s.expand()), 'toy' in KINDS)\n"
            "try:\n"
            "    parse_scenario({'sequences': ['synthetic/tunnel'], 'estimators': ['gt_replay'],\n"
            "                    'protocols': {'t': {'kind': 'nope'}}}, check_estimators=False)\n"
            "except Exception as exc:\n"
            "    print(exc)\n")
    import os

    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert lines[0] == "4 True"  # 1 baseline + 1 toy run, x 2 seeds
    assert "protocols.t.kind: must be one of oat, grid, list, morris, sobol, toy, got 'nope'" in lines[1]
