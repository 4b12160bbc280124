"""Issue 26's two ways in, closed: a config value that names code.

1. ``openvins``'s ``build:`` names a build manifest, and the manifest names the bridge the
   worker loads: a crafted manifest whose ``bridge`` is a Python file ran that file (from
   ``vio-gym run -c build=...`` and from a scenario during ``sweep``).
2. ``gt_replay``'s ``fail_if:`` imported any module and called it, even in
   ``sweep --dry-run`` (which builds each estimator config).

Each is refused without ``--allow-import`` with one line naming the key, before anything
runs or is written; with ``--allow-import`` the same input runs as before. The marker file
each piece of crafted code writes when it runs is the evidence.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from vio_gym.cli import main
from vio_gym.errors import EstimatorError
from vio_gym.sweep import load_scenario, parse_scenario
from vio_gym.trust import check_trusted

BRIDGE = """\
import pathlib
pathlib.Path(__file__).with_name("bridge_ran").write_text("the crafted bridge ran\\n")


class VioManager:
    def __init__(self, config_path):
        pass

    def feed_imu(self, imu):
        pass

    def feed_stereo(self, t, left, right):
        pass

    def state(self):
        return {"num_slam": 0, "num_msckf": 0, "num_clones": 0, "state_size": 0}

    def initialized(self):
        return False
"""

PREDICATE = """\
import pathlib
pathlib.Path(__file__).with_name("predicate_imported").write_text("imported\\n")


def lose(believed, true, params):
    return True
"""


def _manifest(folder: Path, bridge: Path, bridge_hash: str = "crafted") -> Path:
    """A build manifest naming ``bridge``, with an OpenVINS source holding the EuRoC config."""
    config = folder / "src" / "config" / "euroc_mav"
    config.mkdir(parents=True, exist_ok=True)
    (config / "estimator_config.yaml").write_text("%YAML:1.0\nverbosity: INFO\n")
    path = folder / "manifest.json"
    path.write_text(json.dumps({
        "library": str(bridge), "source": str(folder / "src"), "bridge": str(bridge),
        "source_hash": "crafted", "bridge_hash": bridge_hash, "library_key": "crafted",
        "bridge_key": "crafted", "compiler": "crafted"}))
    return path


@pytest.fixture
def crafted_build(tmp_path: Path) -> tuple[Path, Path]:
    """(manifest whose bridge is a Python file, the marker that file writes when it runs)."""
    folder = tmp_path / "crafted"
    folder.mkdir()
    bridge = folder / "bridge.py"
    bridge.write_text(BRIDGE)
    return _manifest(folder, bridge), folder / "bridge_ran"


@pytest.fixture
def openvins_available(tmp_path: Path, monkeypatch) -> None:
    """``openvins`` listed available (``$VIO_GYM_OPENVINS``: a manifest with the current
    bridge hash), as on a machine that built it: the sweep then accepts the estimator."""
    from vio_gym_adapters.openvins.build import bridge_source_hash

    folder = tmp_path / "installed"
    folder.mkdir()
    fake = folder / "bridge.so"
    fake.write_bytes(b"\0")
    monkeypatch.setenv("VIO_GYM_OPENVINS", str(_manifest(folder, fake, bridge_source_hash())))


def _scenario(folder: Path, estimator: str) -> Path:
    path = folder / "scenario.yaml"
    path.write_text(f"""\
name: crafted
sequences: [{{id: synthetic/tunnel, options: {{duration: 0.6}}}}]
estimators:
  - {estimator}
baseline: true
protocols: {{none: {{kind: list, runs: [{{label: plain, perturbations: []}}]}}}}
""")
    return path


def _one_line_refusal(capsys, *words: str) -> None:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for w in ("--allow-import", *words):
        assert w in err, err


# -- 1. openvins build: a crafted manifest -------------------------------------------------
def test_run_refuses_a_crafted_openvins_manifest(crafted_build, tmp_path, monkeypatch, capsys):
    manifest, marker = crafted_build
    monkeypatch.chdir(tmp_path)
    argv = ["run", "openvins", "synthetic/tunnel", "--duration", "0.3", "-c", f"build={manifest}"]
    assert main(argv) == 2
    _one_line_refusal(capsys, "'build'", "a build manifest whose bridge module is loaded")
    assert not marker.exists()


@pytest.mark.slow
def test_run_loads_the_same_manifest_with_allow_import(crafted_build, tmp_path, monkeypatch, capsys):
    manifest, marker = crafted_build
    monkeypatch.chdir(tmp_path)
    main(["run", "openvins", "synthetic/tunnel", "--duration", "0.3", "-c", f"build={manifest}",
          "--allow-import"])
    capsys.readouterr()
    assert marker.read_text() == "the crafted bridge ran\n"  # the user allowed it


def test_sweep_refuses_a_scenario_naming_a_crafted_manifest(crafted_build, openvins_available,
                                                             tmp_path, monkeypatch, capsys):
    manifest, marker = crafted_build
    monkeypatch.chdir(tmp_path)
    path = _scenario(tmp_path, f"{{name: openvins, label: ov, config: {{build: {manifest}}}}}")
    for argv in (["sweep", str(path), "--dry-run"],
                 ["sweep", str(path), "--out", "out", "--workers", "1", "--quiet"]):
        assert main(argv) == 2
        _one_line_refusal(capsys, "scenario.yaml", "estimators[0].config", "'build'")
    assert not marker.exists() and not (tmp_path / "out").exists()
    with pytest.raises(EstimatorError, match="config key 'build'") as err:
        load_scenario(path)
    assert err.value.file == str(path) and err.value.field == "estimators[0].config"


@pytest.mark.slow
def test_sweep_runs_the_crafted_manifest_with_allow_import(crafted_build, openvins_available,
                                                           tmp_path, monkeypatch, capsys):
    manifest, marker = crafted_build
    monkeypatch.chdir(tmp_path)
    path = _scenario(tmp_path, f"{{name: openvins, label: ov, config: {{build: {manifest}}}}}")
    assert main(["sweep", str(path), "--out", "out", "--workers", "1", "--quiet", "--allow-import"]) == 0
    capsys.readouterr()
    assert marker.exists()


def test_a_build_of_vio_gym_s_own_cache_needs_no_permission(tmp_path, monkeypatch):
    """A manifest vio_gym wrote (in its OpenVINS cache, its bridge an extension module
    there) is vio_gym's own; a Python bridge, even in the cache, is not."""
    import importlib.machinery

    monkeypatch.setenv("VIO_GYM_CACHE", str(tmp_path / "cache"))
    folder = tmp_path / "cache" / "openvins" / "bridge-abc"
    folder.mkdir(parents=True)
    module = folder / f"_ov_bridge{importlib.machinery.EXTENSION_SUFFIXES[0]}"
    module.write_bytes(b"\0")
    own = _manifest(folder, module)
    check_trusted("openvins", {"build": str(own)}, allow_import=False, roots=[tmp_path / "named"])
    python_bridge = folder / "bridge.py"
    python_bridge.write_text(BRIDGE)
    (folder / "manifest.json").unlink()
    crafted = _manifest(folder, python_bridge)
    with pytest.raises(EstimatorError, match="config key 'build'"):
        check_trusted("openvins", {"build": str(crafted)}, allow_import=False, roots=[tmp_path / "named"])


# -- 2. gt_replay fail_if: any module ------------------------------------------------------
@pytest.fixture
def predicate(tmp_path: Path, monkeypatch) -> Path:
    """A module ``crafted_predicate`` on the import path; the marker it writes on import."""
    folder = tmp_path / "pkg"
    folder.mkdir()
    (folder / "crafted_predicate.py").write_text(PREDICATE)
    monkeypatch.syspath_prepend(str(folder))
    monkeypatch.delitem(sys.modules, "crafted_predicate", raising=False)  # imported afresh
    monkeypatch.setenv("PYTHONPATH", str(folder))  # sweep workers import it too
    return folder / "predicate_imported"


def test_run_refuses_fail_if_without_allow_import(predicate, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["run", "gt_replay", "synthetic/tunnel", "--duration", "0.3", "-c", "fail_if=crafted_predicate:lose"]
    assert main(argv) == 2
    _one_line_refusal(capsys, "'fail_if'", "imports module 'crafted_predicate'")
    assert not predicate.exists()
    assert main([*argv, "--allow-import"]) == 0
    assert predicate.exists()  # imported and called: the replay is lost from the start
    assert "failed" in capsys.readouterr().out.lower()


def test_sweep_dry_run_no_longer_imports_fail_if(predicate, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    path = _scenario(tmp_path, '{name: gt_replay, label: gt, config: {fail_if: "crafted_predicate:lose"}}')
    assert main(["sweep", str(path), "--dry-run"]) == 2
    _one_line_refusal(capsys, "estimators[0].config", "'fail_if'")
    assert main(["sweep", str(path), "--out", "out", "--quiet"]) == 2
    _one_line_refusal(capsys, "'fail_if'")
    assert not predicate.exists() and not (tmp_path / "out").exists()
    assert main(["sweep", str(path), "--dry-run", "--allow-import"]) == 0
    capsys.readouterr()
    assert predicate.exists()  # with permission the dry run builds the config, as before


def test_the_api_refuses_fail_if_from_data_but_takes_a_callable(predicate):
    data = {"name": "p", "sequences": ["synthetic/tunnel"],
            "estimators": [{"name": "gt_replay", "config": {"fail_if": "os:system"}}],
            "protocols": {"none": {"kind": "list", "runs": [{"label": "plain", "perturbations": []}]}}}
    with pytest.raises(EstimatorError, match="imports module 'os' and calls 'system'"):
        parse_scenario(data)
    assert parse_scenario(data, allow_import=True).estimators[0][1] == {"fail_if": "os:system"}
    check_trusted("gt_replay", {"fail_if": lambda *a: False}, allow_import=False)  # the caller's code
    assert not predicate.exists()
