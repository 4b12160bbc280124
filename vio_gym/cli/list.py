"""``vio-gym list envs|estimators|sequences``."""

from __future__ import annotations

import argparse

COMMAND = "list"
HELP = "list environment ids, estimators (with availability) or sequences"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("what", choices=("envs", "estimators", "sequences"), help="what to list")


def run(args: argparse.Namespace) -> int:
    if args.what == "envs":
        import gymnasium

        from vio_gym.env.registration import register_catalog, registered_ids
        from vio_gym.errors import VioGymError

        try:
            register_catalog()
        except VioGymError:
            pass  # a dataset module that cannot list its names adds no ids
        for env_id in registered_ids():
            print(f"{env_id:36s} {gymnasium.registry[env_id].kwargs.get('sequence', '')}")
    elif args.what == "estimators":
        from importlib import metadata

        from vio_gym.estimators import GROUP, estimator_status

        # built-in (shipped with vio-gym) or the plug-in distribution that registered it
        origin = {ep.name: getattr(ep.dist, "name", None) or "?" for ep in metadata.entry_points(group=GROUP)}
        for name, (ok, why) in estimator_status().items():
            src = origin.get(name, "in-process")
            src = "built-in" if src == "vio-gym" else f"plug-in {src}" if src != "in-process" else src
            print(f"{name:18s} {src:34s} {'available' if ok else 'unavailable'}{': ' + why if why else ''}")
    else:
        from vio_gym.data import list_sequences

        for s in list_sequences():
            print(s)
    return 0
