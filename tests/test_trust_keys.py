"""Every config key of every estimator and every perturbation argument is declared in
:mod:`vio_gym.trust`, and every key that can name code or a file is refused without
``--allow-import`` when its value names code or a file outside the folders the user named."""

from __future__ import annotations

import dataclasses
import inspect
import re
from pathlib import Path

import pytest

from vio_gym.errors import EstimatorError, PerturbationError
from vio_gym.estimators import _REGISTERED, estimator_names, load_estimator
from vio_gym.trust import (
    ESTIMATOR_KEYS,
    EXECUTE,
    MODULE,
    READ,
    SEQUENCE,
    SETTINGS,
    VALUE,
    WRAPPER_KEYS,
    WRITE,
    check_perturbation,
    check_trusted,
    declared_naming_keys,
    factory_id,
    schema_of,
)
from vio_gym.wrappers import PERTURBATIONS

ROOT = Path(__file__).resolve().parents[1]

#: Every declared key that can name code or a file. A new one must be added here (and so
#: be thought about); the test below shows each refused.
NAMING_KEYS = [
    ("vio_gym_adapters.baselines:DeadReckoning", "sequence", SEQUENCE),
    ("vio_gym_adapters.baselines:DeadReckoning", "sequence_options", SETTINGS),
    ("vio_gym_adapters.baselines:GroundTruthReplay", "fail_if", MODULE),
    ("vio_gym_adapters.baselines:GroundTruthReplay", "sequence", SEQUENCE),
    ("vio_gym_adapters.baselines:GroundTruthReplay", "sequence_options", SETTINGS),
    ("vio_gym_adapters.baselines:RawDeadReckoning", "sequence", SEQUENCE),
    ("vio_gym_adapters.baselines:RawDeadReckoning", "sequence_options", SETTINGS),
    *[(f"vio_gym_adapters.external.adapter:{cls}", key, kind)
      for cls in ("AirSlam", "ExternalProcess", "OpenVinsRos", "OrbSlam3Upstream", "SchurVins")
      for key, kind in (("options", SETTINGS), ("spec", EXECUTE), ("vocabulary", READ), ("workdir", WRITE))
      if key != "spec" or cls == "ExternalProcess"],
    ("vio_gym_adapters.openvins.adapter:OpenVins", "build", EXECUTE),
    ("vio_gym_adapters.openvins.adapter:OpenVins", "options", SETTINGS),
    ("vio_gym_adapters.openvins.adapter:OpenVins", "workdir", WRITE),
    ("vio_gym_adapters.schurvins.adapter:SchurVinsLive", "build", EXECUTE),
    ("vio_gym_adapters.schurvins.adapter:SchurVinsLive", "options", SETTINGS),
    ("vio_gym_adapters.schurvins.adapter:SchurVinsLive", "workdir", WRITE),
    ("vio_gym_adapters.orbslam3.adapter:OrbSlam3", "settings_extra", SETTINGS),
    ("vio_gym_adapters.orbslam3.adapter:OrbSlam3", "vocabulary", READ),
    ("vio_gym_adapters.orbslam3.adapter:OrbSlam3", "vocabulary_options", SETTINGS),
    ("vio_gym_adapters.orbslam3.adapter:OrbSlam3", "workdir", WRITE),
]


def _factory_keys(factory) -> set[str]:
    """The keys a factory takes: its keyword parameters, followed through ``**kw`` to what
    it forwards to (the shipped external specs, the raw dead reckoning, the config
    dataclass of the MSCKF and the sliding window)."""
    params = inspect.signature(factory).parameters.values()
    keys = {p.name for p in params if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
    if any(p.kind == p.VAR_KEYWORD for p in params):
        name = factory.__name__
        if name in ("Msckf", "SlidingWindow"):
            hint = inspect.signature(factory).parameters["config"].annotation
            config = {"Msckf": "MsckfConfig", "SlidingWindow": "SlidingWindowConfig"}[name]
            assert config in str(hint)
            module = {"Msckf": "vio_gym_adapters.msckf.config",
                      "SlidingWindow": "vio_gym_adapters.sliding_window.config"}[name]
            cls = getattr(__import__(module, fromlist=[config]), config)
            keys |= {f.name for f in dataclasses.fields(cls)}
        else:
            base = factory.__mro__[1]
            keys |= _factory_keys(base)
            if base.__name__ == "ExternalProcess":
                keys.discard("spec")  # fixed by the shipped class
    return keys


def _entry_points_in_pyproject() -> dict[str, str]:
    """``name = "module:Class"`` lines of the ``vio_gym.estimators`` table (no tomllib on 3.10)."""
    text = (ROOT / "pyproject.toml").read_text()
    table = text.split('[project.entry-points."vio_gym.estimators"]', 1)[1].split("\n[", 1)[0]
    found = dict(re.findall(r'^(\w+)\s*=\s*"([^"]+)"', table, re.MULTILINE))
    assert "gt_replay" in found
    return found


def test_every_registered_estimator_declares_exactly_its_config_keys():
    eps = _entry_points_in_pyproject()
    assert set(eps) <= set(estimator_names())
    for name in sorted(set(eps) | set(estimator_names()) - set(_REGISTERED)):
        factory = load_estimator(name)
        schema = ESTIMATOR_KEYS.get(factory_id(factory))
        assert schema is not None, f"{name} ({factory_id(factory)}) declares no config keys in vio_gym.trust"
        assert set(schema.all_keys()) == _factory_keys(factory), name
        if name in eps:
            assert eps[name].split(":")[1] == factory.__name__


def test_every_key_that_can_name_code_or_a_file_is_listed():
    assert declared_naming_keys() == sorted(NAMING_KEYS)
    assert set(ESTIMATOR_KEYS) >= {fid for fid, _, _ in NAMING_KEYS}


def _hostile(kind: str, key: str, outside: Path, named: Path):
    """A value of ``kind`` that names code, or a file outside ``named``."""
    if kind == MODULE:
        return "os:system"
    if kind == EXECUTE:  # a file in the very folder the user named: still code it names
        crafted = named / f"{key}.json"
        crafted.write_text("{}")
        return str(crafted)
    if kind in (READ, WRITE):
        return str(outside / key)
    if kind == SETTINGS:
        return {"some_file": str(outside / "settings.txt")}
    if kind == SEQUENCE:
        return f"euroc:{outside / 'mav'}"
    raise AssertionError(kind)


@pytest.mark.parametrize("factory, key, kind", NAMING_KEYS)
def test_each_naming_key_is_refused_without_allow_import(factory, key, kind, tmp_path):
    names = {factory_id(load_estimator(n)): n for n in estimator_names()}
    name = names[factory]
    named = tmp_path / "named"
    named.mkdir()
    # outside the named folder and outside the temp folder (a work folder may be temporary)
    outside = ROOT / "tests" / "not_named_by_the_user"
    value = _hostile(kind, key, outside, named)
    with pytest.raises(EstimatorError, match=f"config key '{key}") as err:
        check_trusted(name, {key: value}, allow_import=False, roots=[named], field="estimators[0].config")
    assert "--allow-import" in err.value.message and err.value.field == "estimators[0].config"
    check_trusted(name, {key: value}, allow_import=True, roots=[named])
    if kind in (READ, SEQUENCE, SETTINGS):  # the same names inside the named folder are fine
        inside = _hostile(kind, key, named, named)
        check_trusted(name, {key: inside}, allow_import=False, roots=[named])


def test_a_scenario_file_s_folder_is_the_folder_it_may_name(tmp_path):
    """Without roots, the folder of the scenario file is the one named (a path through
    ``..`` or a symlink out of it is not)."""
    folder = tmp_path / "study"
    folder.mkdir()
    scenario = folder / "scenario.yaml"
    (folder / "voc.txt").write_text("")
    check_trusted("orbslam3", {"vocabulary": str(folder / "voc.txt")}, allow_import=False, file=scenario)
    (tmp_path / "secret.txt").write_text("")
    (folder / "link.txt").symlink_to(tmp_path / "secret.txt")
    for bad in (folder / ".." / "secret.txt", folder / "link.txt"):
        with pytest.raises(EstimatorError, match="reads") as err:
            check_trusted("orbslam3", {"vocabulary": str(bad)}, allow_import=False, file=scenario,
                          field="estimators[0].config")
        assert err.value.file == str(scenario)


def test_shipped_specs_and_catalogue_sequences_need_no_permission(tmp_path):
    from vio_gym_adapters.external.spec import SPEC_DIR

    for value in ("openvins", str(SPEC_DIR / "schurvins.yaml")):
        check_trusted("external", {"spec": value}, allow_import=False, roots=[tmp_path])
    check_trusted("gt_replay", {"sequence": "synthetic/tunnel", "fail_if": None}, allow_import=False,
                  roots=[tmp_path])
    with pytest.raises(EstimatorError, match="inline spec"):
        check_trusted("external", {"spec": {"name": "x", "command": ["id"]}}, allow_import=False,
                      roots=[tmp_path])


def test_an_undeclared_key_that_names_a_module_or_code_does_not_slip_through(tmp_path, monkeypatch):
    def plugin(**config):
        return config

    monkeypatch.setitem(_REGISTERED, "undeclared_plugin", plugin)
    named = tmp_path / "named"
    named.mkdir()
    ok = {"rate": 3, "mode": "fast", "table": str(named / "data.csv"), "nested": {"n": [1, 2]}}
    check_trusted("undeclared_plugin", ok, allow_import=False, roots=[named])
    for bad, why in (({"hook": "pkg.mod:fn"}, "names a module"),
                     ({"nested": {"script": str(named / "run.py")}}, "names a code file"),
                     ({"table": str(tmp_path / "elsewhere.csv")}, "reads"),
                     ({"list": ["x", str(named / "lib.so")]}, "names a code file")):
        with pytest.raises(EstimatorError, match=why):
            check_trusted("undeclared_plugin", bad, allow_import=False, roots=[named])
        check_trusted("undeclared_plugin", bad, allow_import=True, roots=[named])
    # a third party declares its keys with config_keys: a declared value is not judged
    plugin.config_keys = {"hook": VALUE, "model": READ}
    assert schema_of(plugin) is not None
    check_trusted("undeclared_plugin", {"hook": "a:b"}, allow_import=False, roots=[named])
    with pytest.raises(EstimatorError, match="config key 'model' reads"):
        check_trusted("undeclared_plugin", {"model": str(tmp_path / "w.onnx")}, allow_import=False,
                      roots=[named])
    plugin.config_keys = {"hook": "typo"}
    with pytest.raises(EstimatorError, match="unknown kind"):
        check_trusted("undeclared_plugin", {"hook": 1}, allow_import=False, roots=[named])


def test_every_perturbation_declares_its_arguments_and_none_names_code_or_files():
    assert set(WRAPPER_KEYS) == set(PERTURBATIONS)
    for name, cls in PERTURBATIONS.items():
        args = [p for p in inspect.signature(cls.__init__).parameters if p not in ("self", "env")]
        assert set(WRAPPER_KEYS[name]) == set(args), name
        assert set(WRAPPER_KEYS[name].values()) == {VALUE}, name
    check_perturbation("Occlusion", {"rate": 0.3, "style": "stripes"})
    for bad in ({"texture": "pkg.mod:make"}, {"texture": "img/rock.png"}):
        with pytest.raises(PerturbationError, match="not declared"):
            check_perturbation("Occlusion", bad)


def test_the_cli_names_the_key_of_a_file_outside_the_current_folder(tmp_path, monkeypatch, capsys):
    from vio_gym.cli import main

    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    argv = ["run", "orbslam3", "synthetic/tunnel", "--duration", "0.6",
            "-c", f"vocabulary={tmp_path / 'voc.txt'}"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'vocabulary' reads" in err and "--allow-import" in err


def test_a_work_folder_may_be_temporary_but_not_inside_vio_gym_s_packages(tmp_path):
    import tempfile

    import vio_gym_adapters

    named = tmp_path / "named"
    named.mkdir()
    check_trusted("openvins", {"workdir": tempfile.gettempdir()}, allow_import=False, roots=[named])
    package = Path(vio_gym_adapters.__file__).parent
    check_trusted("orbslam3", {"vocabulary": str(package / "README.txt")}, allow_import=False, roots=[named])
    with pytest.raises(EstimatorError, match="config key 'workdir' writes into"):
        check_trusted("openvins", {"workdir": str(package)}, allow_import=False, roots=[named])


def test_a_subclass_of_a_vio_gym_estimator_keeps_its_declarations(tmp_path, monkeypatch):
    from vio_gym_adapters.baselines import GroundTruthReplay

    class MyReplay(GroundTruthReplay):
        def __init__(self, *, plugin=None, **kw):
            super().__init__(**kw)

    monkeypatch.setitem(_REGISTERED, "my_replay", MyReplay)
    with pytest.raises(EstimatorError, match="config key 'fail_if' names code"):
        check_trusted("my_replay", {"fail_if": "os:system"}, allow_import=False, roots=[tmp_path])
    with pytest.raises(EstimatorError, match="'plugin' is not declared"):
        check_trusted("my_replay", {"plugin": "pkg:fn"}, allow_import=False, roots=[tmp_path])


def test_every_declared_kind_is_known():
    from vio_gym.trust import KINDS

    for fid, schema in ESTIMATOR_KEYS.items():
        assert {k.kind for k in schema.all_keys().values()} <= set(KINDS), fid


def test_the_reference_estimators_settings_are_numbers_flags_and_choices():
    """The MSCKF's and the sliding window's keys are declared ``value`` as a whole (their
    config dataclasses): every leaf field is a number, a flag or a checked choice, so a
    field that could name a file (a ``str``) must be declared here first."""
    from vio_gym_adapters.msckf.config import MsckfConfig
    from vio_gym_adapters.sliding_window.config import SlidingWindowConfig

    choices = {("TrackerConfig", "detector")}  # validated against a fixed list

    def leaves(cls):
        hints = __import__("typing").get_type_hints(cls)
        for f in dataclasses.fields(cls):
            t = hints[f.name]
            if dataclasses.is_dataclass(t):
                yield from leaves(t)
            else:
                yield cls.__name__, f.name, t

    for config in (MsckfConfig, SlidingWindowConfig):
        for owner, name, t in leaves(config):
            text = str(t)
            assert "str" not in text or (owner, name) in choices, (owner, name, text)
            assert any(w in text for w in ("int", "float", "bool", "str")), (owner, name, text)
