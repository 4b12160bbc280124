"""The paper as data: its claims (``scenarios/paper_claims.yaml``) judged against a
results folder of ``scenarios/paper.yaml``, and its figures regenerated
(``vio-gym paper OUT``; ``docs/paper.md``)."""

from vio_gym.paper.claims import (
    DIFFERS,
    NOT_MEASURABLE,
    REPRODUCED,
    Claim,
    ClaimResult,
    Claims,
    evaluate,
    load_claims,
    parse_claims,
)

__all__ = ["DIFFERS", "NOT_MEASURABLE", "REPRODUCED", "Claim", "ClaimResult", "Claims", "evaluate", "load_claims",
           "parse_claims"]
