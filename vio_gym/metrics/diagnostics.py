"""Per-episode summaries of estimator diagnostics.

Estimators may report, per step, ``info_rank`` and ``info_dim`` (rank and size of the
information matrix), ``jacobian_cond`` (condition number of the stacked measurement
Jacobian) and ``hessian_min_eig`` (smallest eigenvalue of the Gauss-Newton/filter
Hessian). The paper links breakdowns to rank loss, ill-conditioning and indefinite
Hessians; this module condenses a run's series into those counts.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping


def _num(d: Mapping, key: str) -> float | None:
    v = d.get(key)
    if v is None:
        return None
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(v) else v


def _int(v: float | None) -> int | None:
    return None if v is None else int(v)


def summarize_diagnostics(diagnostics: Iterable[Mapping | None], *, hessian_tol: float = 0.0
                          ) -> dict:
    """Summary of per-step diagnostics dicts (None or empty entries: steps without any).

    Returns a dict:
        ``n_steps``: entries given; ``n_reported``: entries with at least one known key;
        ``rank_deficient_steps``: steps with info_rank < info_dim;
        ``first_rank_deficient_step``: index of the first such step (None if none);
        ``min_rank``, ``info_dim`` (largest reported);
        ``worst_condition``: largest jacobian_cond (inf counts);
        ``indefinite_hessians``: steps with hessian_min_eig < -hessian_tol;
        ``min_hessian_eig``: smallest reported eigenvalue.
    Fields with no reported value are None.
    """
    n_steps = 0
    n_reported = 0
    rank_def = 0
    first_def = None
    min_rank = None
    info_dim = None
    worst_cond = None
    indefinite = 0
    min_eig = None
    for i, d in enumerate(diagnostics):
        n_steps += 1
        if not d:
            continue
        rank, dim = _num(d, "info_rank"), _num(d, "info_dim")
        cond, eig = _num(d, "jacobian_cond"), _num(d, "hessian_min_eig")
        if rank is None and dim is None and cond is None and eig is None:
            continue
        n_reported += 1
        if rank is not None:
            min_rank = rank if min_rank is None else min(min_rank, rank)
        if dim is not None:
            info_dim = dim if info_dim is None else max(info_dim, dim)
        if rank is not None and dim is not None and rank < dim:
            rank_def += 1
            if first_def is None:
                first_def = i
        if cond is not None:
            worst_cond = cond if worst_cond is None else max(worst_cond, cond)
        if eig is not None:
            min_eig = eig if min_eig is None else min(min_eig, eig)
            if eig < -hessian_tol:
                indefinite += 1
    return {
        "n_steps": n_steps,
        "n_reported": n_reported,
        "rank_deficient_steps": rank_def,
        "first_rank_deficient_step": first_def,
        "min_rank": _int(min_rank),
        "info_dim": _int(info_dim),
        "worst_condition": worst_cond,
        "indefinite_hessians": indefinite,
        "min_hessian_eig": min_eig,
    }
