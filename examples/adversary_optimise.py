"""The attacker as optimiser: the cross-entropy method over open-loop schedules, beside the static worst case.

The schedule is a level per axis per step of ``--hold`` frames; each iteration plays a
population of schedules drawn from independent normals (clipped to [0, 1]) and refits
them to the best ``--elite``. Scored as in ``adversary_random.py``.

    python examples/adversary_optimise.py                    # msckf, 8 s tunnel, 3 x 6 episodes
    python examples/adversary_optimise.py --estimator gt_replay --duration 1.5 --iterations 1 --population 2
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

from vio_gym.adversary.policies import cross_entropy, static_worst

_spec = importlib.util.spec_from_file_location("adversary_random", Path(__file__).with_name("adversary_random.py"))
common = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(common)


def main(argv: list[str] | None = None) -> int:
    parser = common.arguments(__doc__)
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--population", type=int, default=6)
    parser.add_argument("--elite", type=int, default=2)
    args = parser.parse_args(argv)
    env = common.make(args)
    attack = cross_entropy(env, iterations=args.iterations, population=args.population,
                           elite=min(args.elite, args.population), seed=args.seed)
    static, _ = static_worst(env, seed=args.seed)
    env.close()
    print(f"  cross-entropy: {attack.episodes} episodes")
    common.report("cross_entropy", [attack], static, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
