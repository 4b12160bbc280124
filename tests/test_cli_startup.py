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

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("gymnasium", "numpy", "scipy", "matplotlib", "yaml", "cv2", "evo")
IDS = ["vio_gym/SyntheticDark-v0", "vio_gym/SyntheticStraight-v0", "vio_gym/SyntheticTunnel-v0",
       "vio_gym/SyntheticWinding-v0"]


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
