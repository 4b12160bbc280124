"""The paper as data: its claims (``scenarios/paper_claims.yaml``) judged against a
results folder of ``scenarios/paper.yaml``, what that folder holds of the full protocol
and what it cost (:mod:`vio_gym.paper.cost`), and its figures regenerated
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
from vio_gym.paper.cost import Cost, FullProtocol, costs, full_protocol, subset_statement

__all__ = ["DIFFERS", "NOT_MEASURABLE", "REPRODUCED", "Claim", "ClaimResult", "Claims", "Cost", "FullProtocol",
           "costs", "evaluate", "full_protocol", "load_claims", "parse_claims", "subset_statement"]
