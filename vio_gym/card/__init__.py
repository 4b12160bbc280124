"""Robustness cards: what an estimator tolerates, read off a stress sweep.

``vio-gym card RESULTS`` (or :func:`build_cards` + :func:`write_cards`) turns a results
folder into one card per estimator and sequence (or pooled over sequences): the nominal
accuracy over seeds, the tolerated interval on each side of nominal for every swept
parameter (with the bracket it was read from, sharpened by ``search threshold`` runs
stored in the same folder), the occlusion envelope, the failure modes seen, deployment
statements in the paper's style linked to their evidence, and how to reproduce it all.
See ``docs/card.md``.
"""

from vio_gym.card.build import build_cards, judge, search_stores
from vio_gym.card.model import Card, Criterion, ParameterCard, Side, Statement
from vio_gym.card.render import to_html, to_json, to_markdown, write_cards

__all__ = [
    "Card", "Criterion", "ParameterCard", "Side", "Statement", "build_cards", "judge", "search_stores",
    "to_html", "to_json", "to_markdown", "write_cards",
]
