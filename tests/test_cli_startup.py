"""A CLI a CI job can call hundreds of times: what ``import vio_gym`` and each verb import.

No wall-clock limits: each test runs a fresh interpreter and reads ``sys.modules`` at its
end, so a heavy import that creeps back in (gymnasium, scipy, matplotlib ...) fails here
whatever the machine's speed. ``import vio_gym`` must still register the gymnasium ids,
whichever of the two is imported first.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("gymnasium", "numpy", "scipy", "matplotlib", "yaml", "cv2", "evo")
IDS = ["vio_gym/Adversary-v0", "vio_gym/SyntheticDark-v0", "vio_gym/SyntheticStraight-v0",
       "vio_gym/SyntheticTunnel-v0", "vio_gym/SyntheticWinding-v0"]


def run_python(code: str) -> dict:
    """Run ``code`` in a fresh interpreter; it must print one JSON line last."""
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT,
                         capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


_LOADED = f"""
import json, sys
print(json.dumps({{"heavy": sorted({{m.split(".")[0] for m in sys.modules}} & set({HEAVY!r})),
                  **globals().get("extra", {{}})}}))
"""


def cli_modules(*argv: str) -> tuple[int, list[str], str]:
    """Exit code, the heavy top-level packages loaded and stderr of ``vio-gym ARGV``."""
    code = f"""
import contextlib, io, sys
from vio_gym.cli import main
err = io.StringIO()
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
    try:
        rc = main({list(argv)!r})
    except SystemExit as exc:
        rc = exc.code
extra = {{"rc": rc, "err": err.getvalue()}}
""" + _LOADED
    d = run_python(code)
    return d["rc"], d["heavy"], d["err"]


def test_import_vio_gym_imports_neither_gymnasium_nor_numpy():
    d = run_python("import vio_gym\n" + _LOADED)
    assert d["heavy"] == []


@pytest.mark.parametrize("first", ["vio_gym", "gymnasium", "gymnasium.envs.registration"])
def test_ids_are_registered_whichever_is_imported_first(first):
    d = run_python(f"""
import importlib, importlib.util
importlib.import_module({first!r})
importlib.util.find_spec("gymnasium")  # a look-up that does not import must not spend the hook
import vio_gym
import gymnasium
ids = sorted(k for k in gymnasium.registry if k.startswith("vio_gym/"))
spec = gymnasium.spec("vio_gym/SyntheticTunnel-v0")
import sys
hooks = [type(f).__name__ for f in sys.meta_path if type(f).__module__ == "vio_gym._gym_hook"]
extra = {{"ids": ids, "entry": spec.entry_point, "hooks": hooks,
          "loader": type(gymnasium.__loader__).__name__}}
""" + _LOADED)
    assert d["ids"] == IDS
    assert d["entry"] == "vio_gym.env.vio_env:VioEnv"
    assert d["hooks"] == []  # spent: nothing is left in front of every later import
    assert d["loader"] == "SourceFileLoader"  # gymnasium keeps its own loader


def test_import_vio_gym_then_gym_make_as_the_readme_does():
    d = run_python("""
import vio_gym
import gymnasium as gym
env = gym.make("vio_gym/SyntheticTunnel-v0", sequence_options={"duration": 0.5})
extra = {"env": type(env.unwrapped).__name__, "id": env.spec.id}
env.close()
""" + _LOADED)
    assert d["env"] == "VioEnv" and d["id"] == "vio_gym/SyntheticTunnel-v0"


def test_version_and_help_import_nothing_heavy():
    for argv in (["--version"], ["--help"], [], ["eval", "--help"], ["list", "--help"]):
        rc, heavy, _ = cli_modules(*argv)
        assert rc in (0, None), argv
        assert heavy == [], argv


def test_a_verb_imports_only_its_own_module():
    d = run_python("""
import contextlib, io, sys
from vio_gym.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    try:
        main(["eval", "--help"])
    except SystemExit:
        pass
extra = {"verbs": sorted(m for m in sys.modules if m.startswith("vio_gym.cli."))}
""" + _LOADED)
    assert d["verbs"] == ["vio_gym.cli.eval"]
    assert d["heavy"] == []


def test_every_verb_parses_alone_as_in_the_full_parser():
    from vio_gym.cli import _module_names, build_parser

    def choices(parser):
        sub = next(a for a in parser._actions if a.dest == "command")
        return sub.choices

    full = choices(build_parser())
    assert set(full) == set(_module_names()) and "eval" in full
    for name in full:
        alone = choices(build_parser([name, "--help"]))
        assert list(alone) == [name]
        assert alone[name].format_help() == full[name].format_help()
    assert choices(build_parser(["--version"])) == {}
    assert set(choices(build_parser(["evl"]))) == set(full)  # the error lists them all


def test_a_misspelt_verb_is_one_line_naming_the_real_ones(capsys):
    from vio_gym.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["evl", "a", "b"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1 and "'eval'" in err and "'sweep'" in err


def test_eval_imports_neither_gymnasium_scipy_nor_matplotlib(tmp_path):
    rng = np.random.default_rng(0)
    t = 1000 + np.arange(300) / 20
    rows = np.column_stack([t, rng.normal(size=(300, 3)).cumsum(0), np.tile([0, 0, 0, 1.0], (300, 1))])
    np.savetxt(tmp_path / "gt.txt", rows, fmt="%.9f")
    for argv in (["--relation", "both"], ["--rpe", "1", "--delta-unit", "frames"], ["--json"]):
        rc, heavy, err = cli_modules("eval", str(tmp_path / "gt.txt"), str(tmp_path / "gt.txt"), *argv)
        assert rc == 0, err
        assert heavy == ["numpy"], argv


@pytest.mark.parametrize("columns", ["", "60", "200"])
def test_help_is_argparse_default_layout_at_every_width(monkeypatch, columns):
    import argparse

    from vio_gym.cli import _formatter, build_parser

    monkeypatch.setenv("COLUMNS", columns)
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for p in (parser, sub.choices["eval"], sub.choices["run"]):
        ours = p.format_help()
        assert p.formatter_class is _formatter
        p.formatter_class = argparse.HelpFormatter  # what argparse alone lays out (via shutil)
        assert ours == p.format_help()


def test_a_failing_registration_never_breaks_import_gymnasium():
    d = run_python("""
import warnings
import vio_gym, vio_gym._gym_hook as hook
def boom():  # a registration that raises
    raise RuntimeError("registration exploded")
hook._register = boom
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    import gymnasium
extra = {"gym": gymnasium.__name__, "warned": [str(w.message) for w in caught]}
""" + _LOADED)
    assert d["gym"] == "gymnasium"
    assert any("could not register" in w and "exploded" in w for w in d["warned"])
