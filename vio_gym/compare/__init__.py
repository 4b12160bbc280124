"""Regression gate: compare two results folders run by run (``vio-gym compare BASE NEW``).

See :mod:`vio_gym.compare.comparison` for the pairing, the tests and the verdicts, and
``docs/compare.md`` for a CI job that gates on it.
"""

from vio_gym.compare.comparison import (
    EXIT_CODES,
    VERDICTS,
    CellDiff,
    Comparison,
    ComparisonReport,
    GroupResult,
    Shift,
    compare,
)
from vio_gym.compare.render import to_json, to_json_text, to_junit, to_markdown

__all__ = [
    "EXIT_CODES", "VERDICTS", "CellDiff", "Comparison", "ComparisonReport", "GroupResult", "Shift", "compare", "to_json",
    "to_json_text", "to_junit", "to_markdown",
]
