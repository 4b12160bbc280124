"""The attacker as agent: a greedy (bandit) policy against an estimator, beside the static worst case.

Full level on one axis per step: each axis once, then always the axis whose steps so far
earned the most error per unit of budget, until the budget is spent. Scored as in
``adversary_random.py``.

    python examples/adversary_greedy.py                      # msckf, 8 s tunnel
    python examples/adversary_greedy.py --estimator gt_replay --duration 1.5
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

from vio_gym.adversary.policies import greedy_policy, play, static_worst

_spec = importlib.util.spec_from_file_location("adversary_random", Path(__file__).with_name("adversary_random.py"))
common = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(common)


def main(argv: list[str] | None = None) -> int:
    args = common.arguments(__doc__).parse_args(argv)
    env = common.make(args)
    attack = play(env, greedy_policy(env), seed=args.seed, name="greedy")
    static, _ = static_worst(env, seed=args.seed)
    env.close()
    common.report("greedy", [attack], static, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
