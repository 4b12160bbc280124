"""The attacker as the agent: :class:`AdversaryEnv` (``vio_gym/Adversary-v0``) and policies.

See :mod:`vio_gym.adversary.env` for the action, budget, observation and reward, and
:mod:`vio_gym.adversary.policies` for the random, greedy and cross-entropy attackers
and the static worst case they are compared with.
"""

from vio_gym.adversary.env import DEFAULT_AXES, DEFAULT_DIAGNOSTICS, AdversaryEnv

__all__ = ["DEFAULT_AXES", "DEFAULT_DIAGNOSTICS", "AdversaryEnv"]
