"""Gymnasium ids of vio_gym, registered when this module is imported.

``import vio_gym`` imports it at once if gymnasium is already imported, else the moment
gymnasium is (``vio_gym/_gym_hook.py``), so ``import vio_gym`` then
``gymnasium.make("vio_gym/SyntheticTunnel-v0")`` works in either import order while the
``vio-gym`` command imports no gymnasium. Only ``gymnasium.register`` with entry-point
strings runs here: nothing heavy is imported until an environment is made.
"""

from __future__ import annotations

import gymnasium

NAMESPACE = "vio_gym"

#: id -> sequence id, for the synthetic presets.
SYNTHETIC_ENVS: dict[str, str] = {
    f"{NAMESPACE}/SyntheticTunnel-v0": "synthetic/tunnel",
    f"{NAMESPACE}/SyntheticStraight-v0": "synthetic/straight",
    f"{NAMESPACE}/SyntheticWinding-v0": "synthetic/winding",
    f"{NAMESPACE}/SyntheticDark-v0": "synthetic/dark",
}

ENTRY_POINT = "vio_gym.env.vio_env:VioEnv"


def env_id_for(sequence_id: str) -> str:
    """The id an environment of a catalogued sequence gets: ``synthetic/tunnel`` ->
    ``vio_gym/SyntheticTunnel-v0``, ``cerberus/seq3`` -> ``vio_gym/CerberusSeq3-v0``."""
    parts = sequence_id.replace("-", "_").replace("/", "_").split("_")
    return f"{NAMESPACE}/{''.join(p[:1].upper() + p[1:] for p in parts if p)}-v0"


def register_sequence(sequence_id: str, env_id: str | None = None, **kwargs) -> str:
    """Register (once) an id for a sequence; returns the id. ``kwargs`` go to VioEnv."""
    env_id = env_id or env_id_for(sequence_id)
    if env_id not in gymnasium.registry:
        gymnasium.register(
            id=env_id,
            entry_point=ENTRY_POINT,
            kwargs={"sequence": sequence_id, **kwargs},
            disable_env_checker=False,
        )
    return env_id


def register_catalog() -> list[str]:
    """Register an id for every catalogued sequence whose dataset is importable."""
    from vio_gym.data import list_sequences

    return [register_sequence(s) for s in list_sequences()]


def registered_ids() -> list[str]:
    """All vio_gym environment ids known to gymnasium."""
    return sorted(k for k in gymnasium.registry if k.startswith(f"{NAMESPACE}/"))


for _env_id, _seq in SYNTHETIC_ENVS.items():
    register_sequence(_seq, _env_id)

#: The attacker's environment: the agent chooses the perturbation, an estimator inside.
ADVERSARY_ID = f"{NAMESPACE}/Adversary-v0"
if ADVERSARY_ID not in gymnasium.registry:
    gymnasium.register(id=ADVERSARY_ID, entry_point="vio_gym.adversary.env:AdversaryEnv", disable_env_checker=False)
