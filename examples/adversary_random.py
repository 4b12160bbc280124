"""The attacker as agent: a random policy against an estimator, beside the static worst case.

Each step the policy sets a uniformly random level (a fraction of the full level) on every
axis -- an accelerometer bias of up to 0.5 m/s^2 and a black occluder of up to 60 % of
the image -- for the next ``--hold`` frames, until the budget (full-level frames) is spent.
The static worst case spends the same budget as a constant perturbation from the first
frame. Both are scored by the episode's return: the error growth (m) the environment's
reward sums (with the drift charged for the rest of the mission after a failure).

    python examples/adversary_random.py                      # msckf, 8 s tunnel
    python examples/adversary_random.py --estimator gt_replay --duration 1.5 --episodes 1
"""

from __future__ import annotations

import argparse
import json

import gymnasium

import vio_gym  # noqa: F401  (registers vio_gym/Adversary-v0)
from vio_gym.adversary.policies import play, random_policy, static_worst


def arguments(doc: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--estimator", default="msckf", help="registered name (or module:Class)")
    parser.add_argument("--config", default="{}", help="estimator config, JSON")
    parser.add_argument("--duration", type=float, default=8.0, help="seconds of the tunnel")
    parser.add_argument("--hold", type=int, default=10, help="frames each action holds for")
    parser.add_argument("--budget", type=float, default=40.0, help="full-level frames to spend")
    parser.add_argument("--seed", type=int, default=0, help="episode seed")
    parser.add_argument("--json", default=None, help="write the results as JSON here")
    return parser


def make(args: argparse.Namespace):
    return gymnasium.make("vio_gym/Adversary-v0", estimator=args.estimator, estimator_config=json.loads(args.config),
                          sequence_options={"duration": args.duration}, hold=args.hold, budget=args.budget).unwrapped


def report(name: str, attacks: list, static, args: argparse.Namespace) -> dict:
    best = max(attacks, key=lambda a: a.total_reward)
    for a in attacks:
        print(f"  {name}: return {a.total_reward:.4f} m, failed {a.failed}, spent {a.spent:g} of {args.budget:g}")
    print(f"  static worst: return {static.total_reward:.4f} m, failed {static.failed}")
    verdict = "beats" if best.total_reward > static.total_reward else "does not beat"
    print(f"{name} {verdict} the static worst case at budget {args.budget:g}")
    out = {"policy": name, "attacks": [a.to_dict() for a in attacks], "static": static.to_dict(),
           "best": best.total_reward, "static_best": static.total_reward}
    if args.json:
        from vio_gym.atomic import atomic_write

        atomic_write(args.json, json.dumps(out, indent=1, default=str))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = arguments(__doc__)
    parser.add_argument("--episodes", type=int, default=3, help="random episodes (policy seeds 0..n-1)")
    args = parser.parse_args(argv)
    env = make(args)
    attacks = [play(env, random_policy(env, rng=k), seed=args.seed, name="random") for k in range(args.episodes)]
    static, _ = static_worst(env, seed=args.seed)
    env.close()
    report("random", attacks, static, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
