"""Building an environment from a name: a gymnasium id or a sequence id."""

from __future__ import annotations

from typing import Any

import gymnasium

from vio_gym.env.registration import NAMESPACE, SYNTHETIC_ENVS


def make_env(
    name: str,
    *,
    sequence_options: dict[str, Any] | None = None,
    duration: float | None = None,
    **env_kwargs: Any,
) -> gymnasium.Env:
    """An environment for ``name``: a registered id (``vio_gym/SyntheticTunnel-v0``, the
    namespace may be left out) or a sequence id for ``open_sequence`` (``synthetic/tunnel``,
    ``bag:/data/run.bag``).

    Ids of catalogued dataset sequences (``vio_gym/CerberusSeq3-v0``) are registered on
    first need (``import vio_gym`` registers only the synthetic presets, to stay light).

    ``duration`` (s) shortens the episode: synthetic sequences are generated that long
    (their ``duration`` option); other sources are cut with ``max_steps``.
    """
    from vio_gym.env.vio_env import VioEnv

    opts = dict(sequence_options or {})
    env_id = name if name in gymnasium.registry else f"{NAMESPACE}/{name}"
    if env_id not in gymnasium.registry and env_id.startswith(f"{NAMESPACE}/"):
        from vio_gym.env.registration import register_catalog

        register_catalog()  # dataset ids (CerberusSeq3-v0 ...) register on first need
    if env_id in gymnasium.registry:
        spec = gymnasium.registry[env_id]
        sequence = spec.kwargs.get("sequence")
        synthetic = env_id in SYNTHETIC_ENVS or str(sequence).startswith("synthetic/")
        if duration is not None and synthetic:
            opts["duration"] = float(duration)
        env = gymnasium.make(env_id, **({"sequence_options": opts} if opts else {}), **env_kwargs)
    else:
        synthetic = name.startswith("synthetic/")
        if duration is not None and synthetic:
            opts["duration"] = float(duration)
        env = VioEnv(name, sequence_options=opts or None, **env_kwargs)
    if duration is not None and not synthetic:
        base = env.unwrapped
        times = base.frame_times
        steps = int((times <= times[0] + float(duration) + 1e-9).sum())
        base.max_steps = steps if base.max_steps is None else min(base.max_steps, steps)
    return env
