"""Summary statistics of an error series, with evo's definitions."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


def _median(e: np.ndarray) -> float:
    """``np.median`` of a 1-D series, to the bit (the middle element, or the mean of the two
    middle ones), without the ``numpy.ma`` import that ``np.median`` makes on first use."""
    n = e.size
    if np.isnan(e).any():
        return float("nan")
    h = n // 2
    if n % 2:
        return float(np.partition(e, h)[h])
    part = np.partition(e, [h - 1, h])
    return float(np.mean(part[h - 1:h + 1]))


@dataclass(frozen=True)
class ErrorStats:
    """Statistics of errors e_1..e_N (units of the errors).

    rmse = sqrt(mean(e^2)), mean, median, std (population, ddof=0), min, max,
    sse = sum(e^2), n = N. All NaN (n = 0) for an empty series.
    """

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    sse: float
    n: int

    @classmethod
    def of(cls, errors: np.ndarray) -> ErrorStats:
        e = np.asarray(errors, dtype=np.float64).reshape(-1)
        if e.size == 0:
            nan = float("nan")
            return cls(nan, nan, nan, nan, nan, nan, nan, 0)
        sq = e * e
        return cls(
            rmse=float(np.sqrt(np.mean(sq))),
            mean=float(np.mean(e)),
            median=_median(e),
            std=float(np.std(e)),
            min=float(np.min(e)),
            max=float(np.max(e)),
            sse=float(np.sum(sq)),
            n=int(e.size),
        )

    def to_dict(self) -> dict:
        return asdict(self)

    def format(self, indent: int = 10) -> str:
        """Lines ``name<TAB>value`` in evo_ape's order (max mean median min rmse sse std)."""
        rows = [(k, getattr(self, k)) for k in ("max", "mean", "median", "min", "rmse", "sse", "std")]
        return "\n".join(f"{k:>{indent}}\t{v:.6f}" for k, v in rows)
