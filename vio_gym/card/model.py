"""What a robustness card says, as frozen dataclasses (rendered by :mod:`vio_gym.card.render`).

Levels are in the scenario's own unit (degrees, percent, log10 exponent, scale); each
parameter carries the :class:`~vio_gym.report.labels.LevelAxis` that tells a reader
what a level means.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

# the one criterion of card, report and gate lives in vio_gym.metrics.tolerance (re-exported here)
from vio_gym.metrics.tolerance import Criterion, RunVerdict  # noqa: F401
from vio_gym.report.labels import LevelAxis

FORMAT = "vio_gym-card/1"


@dataclass(frozen=True)
class Side:
    """The tolerated part of one side of nominal (``below`` or ``above``).

    Attributes:
        side: ``below`` or ``above``.
        tolerated: the farthest level from nominal that passed before the first failure
            (None: the first level out already failed).
        failing: the first level that failed walking out (None: none failed).
        swept_to: the farthest level tested on this side (None: no level on this side).
        source: ``oat levels`` or ``search threshold`` (the sharper bracket wins).
        seeds: the seeds the bracket was read from.
        run_ids: the runs at the two ends of the bracket.
        note: a disagreement between sources, or why a search was not used.
    """

    side: str
    tolerated: float | None
    failing: float | None
    swept_to: float | None
    source: str = "oat levels"
    seeds: tuple[int, ...] = ()
    run_ids: tuple[str, ...] = ()
    note: str = ""

    @property
    def reached(self) -> bool:
        """True if a failing level was found on this side."""
        return self.failing is not None

    @property
    def width(self) -> float | None:
        """|failing - tolerated| (None when either end is missing)."""
        if self.failing is None or self.tolerated is None:
            return None
        return abs(self.failing - self.tolerated)


@dataclass(frozen=True)
class LevelSummary:
    """The runs at one level of a parameter: how many, how many passed, why others did not."""

    level: Any
    runs: int
    passed: int
    reasons: tuple[str, ...]
    median_rmse: float
    seeds: tuple[int, ...]
    run_ids: tuple[str, ...]


@dataclass(frozen=True)
class ParameterCard:
    """Tolerated interval of one swept parameter (one protocol's ``oat`` parameter)."""

    protocol: str
    parameter: str
    axis: LevelAxis
    nominal: float | None
    nominal_failed: bool
    below: Side
    above: Side
    levels: tuple[LevelSummary, ...]
    kind: str = "calibration"  # calibration (a belief), measurement (the data), other

    @property
    def anchor(self) -> str:
        return f"param-{self.protocol}-{self.parameter}"


@dataclass(frozen=True)
class EnvelopeRow:
    """For one value of the second grid axis (the dynamic factor d): the largest first-axis
    value (occlusion rate p) still tolerated by the card's criterion (it tracks, and its
    penalised RMSE is within the bound), walking up from the smallest (``levels``: the values
    swept there; none in between was); ``why`` says why the
    runs at ``first_failing`` were not (``lost at 3.20 s``, ``penalised RMSE 0.0265 m >
    bound 0.0132 m``: a run that tracked with too large an error)."""

    value: Any
    tracks_up_to: Any
    first_failing: Any
    swept_to: Any
    seeds: tuple[int, ...]
    run_ids: tuple[str, ...]
    non_monotone: bool = False
    why: tuple[str, ...] = ()
    levels: tuple[Any, ...] = ()  # the first-axis values swept at this value, increasing


@dataclass(frozen=True)
class Envelope:
    """The occlusion envelope (or the envelope of any two-axis grid)."""

    protocol: str
    along: LevelAxis
    across: LevelAxis
    rows: tuple[EnvelopeRow, ...]

    @property
    def anchor(self) -> str:
        return f"envelope-{self.protocol}"


@dataclass(frozen=True)
class Statement:
    """A deployment statement and the evidence it was read from (an anchor of the card
    and the runs)."""

    text: str
    anchor: str
    run_ids: tuple[str, ...] = ()


@dataclass(frozen=True)
class Stat:
    """Median and spread of a metric over the unperturbed runs."""

    metric: str
    median: float
    low: float
    high: float
    n: int


@dataclass(frozen=True)
class Card:
    """One estimator's robustness card on one sequence (or pooled over sequences)."""

    label: str
    estimator: str
    config: dict[str, Any]
    sequences: tuple[str, ...]
    pooled: bool
    criterion: Criterion
    nominal: tuple[Stat, ...]
    nominal_outcomes: tuple[str, ...]
    parameters: tuple[ParameterCard, ...]
    envelopes: tuple[Envelope, ...]
    failure_modes: tuple[tuple[str, int, tuple[str, ...]], ...]
    harness_errors: int
    statements: tuple[Statement, ...]
    reproduce: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """A file-safe name: ``label--sequence`` (``--pooled`` when pooled)."""
        seq = "pooled" if self.pooled else self.sequences[0]
        return _safe(f"{self.label}--{seq}")


def _safe(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in text)
