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
        from vio_gym.estimators import estimator_status

        for name, (ok, why) in estimator_status().items():
            print(f"{name:18s} {'available' if ok else 'unavailable'}{': ' + why if why else ''}")
    else:
        from vio_gym.data import list_sequences

        for s in list_sequences():
            print(s)
    return 0
