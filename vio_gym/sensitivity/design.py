"""Global designs: the parameters of a ``morris`` or ``sobol`` protocol and SALib's sample.

A :class:`Factor` is one perturbed parameter with a range in its level table's own unit
and scale (``x`` in [-2, 2] for the 10^x tables, degrees for ``R_IC``, per cent for the
occlusion rate, ...) and a distribution over it. A :class:`Design` is SALib's sample
over the factors, one row per design point; :meth:`Design.stack` turns a row into the
perturbation stack of an ordinary run, built from the same templates as the ``oat`` and
``grid`` protocols, so every design point is a run like any other.

Two samplers (SALib):

- ``morris`` (:func:`SALib.sample.morris.sample`): ``trajectories`` r one-at-a-time
  paths through a ``levels``-point grid of the unit hypercube, r (D + 1) points for D
  factors. Path k is drawn from the same random stream whatever r is, so raising
  ``trajectories`` keeps the first paths (and their runs).
- ``sobol`` (:func:`SALib.sample.sobol.sample`): Saltelli's scheme on a scrambled
  Sobol' sequence, ``N`` base samples (a power of two), N (D + 2) points, or
  N (2D + 2) with second-order indices. The base sequence is a prefix of itself, so
  doubling ``N`` keeps the first base samples (and their runs).

Design values are rounded to 12 significant digits, so the runs' ids (a hash of the
perturbation values) do not depend on the last bit of a floating-point computation.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vio_gym.errors import ScenarioError
from vio_gym.sweep.spec import FrozenDict

#: Protocol kinds that are global designs.
METHODS = ("morris", "sobol")
#: Distributions a factor may take over its range (SALib's name in brackets): ``uniform``
#: (``unif``), ``log-uniform`` over a positive range (``logunif``: the occlusion dynamics
#: d in [0.05, 20], whose levels are spaced by factors), ``triangular`` with a ``peak``
#: (``triang``), ``normal`` with ``mean`` and ``sd``, truncated to the range (``truncnorm``).
DISTRIBUTIONS = ("uniform", "log-uniform", "triangular", "normal")

_DIGITS = 12


def _round(value: float) -> float:
    return float(f"{float(value):.{_DIGITS}g}")


@dataclass(frozen=True)
class Factor:
    """One parameter of a global design (a SALib "variable").

    Args:
        name: the parameter's name in the scenario (a tag of every run).
        template: perturbation template (wrapper dicts) with ``$<placeholder>``.
        placeholder: the template's placeholder this factor fills (``level`` for a
            single-axis table or an inline template, the axis name of a multi-axis table).
        group: factors of one group share one template (the axes of one multi-axis
            table, e.g. occlusion rate and dynamics: one ``Occlusion`` wrapper).
        low, high: the range, in the table's unit and scale (``unit``).
        distribution: one of :data:`DISTRIBUTIONS`.
        shape: ``(peak,)`` of a triangular, ``(mean, sd)`` of a normal, in ``unit``.
        hold: values of the group's other placeholders that are no factor (an axis of a
            multi-axis table held fixed, e.g. ``{"dynamics": 1.0}``).
        unit: the unit of ``low``/``high`` (``x: 10^x × nominal``, ``deg``, ``%``, ...).
        table: the level table it comes from ("" for an inline template).
        label: a human label for plots.
    """

    name: str
    template: tuple[Mapping[str, Any], ...]
    placeholder: str
    group: str
    low: float
    high: float
    distribution: str = "uniform"
    shape: tuple[float, ...] = ()
    hold: Mapping[str, Any] = field(default_factory=FrozenDict)
    unit: str = ""
    table: str = ""
    label: str = ""

    def summary(self) -> dict[str, Any]:
        """JSON description (what a results folder keeps of the factor)."""
        return {
            "name": self.name, "low": self.low, "high": self.high,
            "distribution": self.distribution, "shape": list(self.shape), "hold": dict(self.hold),
            "unit": self.unit, "table": self.table, "label": self.label,
        }


@dataclass(frozen=True)
class Design:
    """SALib's sample over ``factors``: ``X[i]`` is design point i, in the factors' units.

    Args:
        method: ``morris`` or ``sobol``.
        factors: the factors, in column order.
        settings: the sampler's settings (``trajectories``, ``levels``, ``seed`` for
            Morris; ``N``, ``second_order``, ``seed`` for Sobol') and the analysis'
            (``resamples``, ``confidence``).
        X: the design matrix, one tuple per point.
    """

    method: str
    factors: tuple[Factor, ...]
    settings: Mapping[str, Any]
    X: tuple[tuple[float, ...], ...]

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.factors]

    @property
    def block(self) -> int:
        """Points per independent unit: a Morris trajectory (D + 1) or one Sobol' base
        sample with its cross-samples (D + 2, or 2D + 2 with second order)."""
        d = len(self.factors)
        if self.method == "morris":
            return d + 1
        return 2 * d + 2 if self.settings.get("second_order") else d + 2

    @property
    def blocks(self) -> int:
        """Number of trajectories (Morris) or base samples (Sobol')."""
        return len(self.X) // self.block

    def problem(self) -> dict[str, Any]:
        """SALib's problem dict (names, bounds, dists)."""
        return salib_problem([f.summary() for f in self.factors])

    def point(self, i: int) -> dict[str, float]:
        """``{factor: value}`` of design point ``i``."""
        return dict(zip(self.names, self.X[i]))

    def stack(self, i: int) -> tuple[Mapping[str, Any], ...]:
        """The perturbation stack of design point ``i``: each group's template with its
        factors' values (and held values) substituted, groups in factor order."""
        from vio_gym.sweep.scenario import substitute

        values: dict[str, dict[str, Any]] = {}
        templates: dict[str, tuple] = {}
        for f, v in zip(self.factors, self.X[i]):
            if f.group not in values:
                values[f.group] = dict(f.hold)
                templates[f.group] = f.template
            values[f.group][f.placeholder] = v
        out: list[Mapping[str, Any]] = []
        for group, template in templates.items():
            out.extend(substitute(template, values[group]))
        return tuple(out)

    def summary(self) -> dict[str, Any]:
        """JSON description: method, settings, factors and the matrix."""
        return {
            "method": self.method,
            "settings": dict(self.settings),
            "factors": [f.summary() for f in self.factors],
            "X": [list(row) for row in self.X],
            "block": self.block,
            "salib": salib_version(),
        }


def salib_problem(factors: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """SALib's problem dict of factors given as :meth:`Factor.summary` dicts: names,
    ``bounds`` and ``dists`` (``unif [lo, hi]``, ``triang [lo, hi, peak fraction]``,
    ``truncnorm [lo, hi, mean, sd]``)."""
    bounds, dists = [], []
    for f in factors:
        lo, hi, shape = float(f["low"]), float(f["high"]), [float(v) for v in f.get("shape") or ()]
        dist = f.get("distribution", "uniform")
        if dist == "triangular":
            bounds.append([lo, hi, (shape[0] - lo) / (hi - lo)])
            dists.append("triang")
        elif dist == "normal":
            bounds.append([lo, hi, shape[0], shape[1]])
            dists.append("truncnorm")
        elif dist == "log-uniform":
            bounds.append([lo, hi])
            dists.append("logunif")
        else:
            bounds.append([lo, hi])
            dists.append("unif")
    return {"num_vars": len(factors), "names": [str(f["name"]) for f in factors], "bounds": bounds, "dists": dists}


def salib_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("SALib")
    except PackageNotFoundError:  # pragma: no cover - a dependency
        return "missing"


def _salib(file: Any, field: str):
    try:
        import SALib  # noqa: F401
    except ImportError:  # pragma: no cover - a dependency of vio-gym
        raise ScenarioError("global designs need SALib (pip install SALib)", file=file, field=field) from None


def sample_design(
    method: str,
    factors: Sequence[Factor],
    settings: Mapping[str, Any],
    *,
    file: Any = None,
    field: str = "",
) -> Design:
    """SALib's sample of ``method`` over ``factors`` (see the module doc).

    Args:
        method: ``morris`` or ``sobol``.
        factors: validated factors (low < high, shapes inside the range).
        settings: ``trajectories``, ``levels``, ``seed`` (Morris) or ``N``,
            ``second_order``, ``seed`` (Sobol'), already validated.
        file, field: named in an error SALib raises (e.g. a distribution it refuses).
    """
    import warnings

    _salib(file, field)
    factors = tuple(factors)
    problem = salib_problem([f.summary() for f in factors])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if method == "morris":
                from SALib.sample import morris

                X = morris.sample(problem, int(settings["trajectories"]), num_levels=int(settings["levels"]),
                                  seed=int(settings["seed"]))
            elif method == "sobol":
                from SALib.sample import sobol

                X = sobol.sample(problem, int(settings["N"]), calc_second_order=bool(settings["second_order"]),
                                 scramble=True, seed=int(settings["seed"]))
            else:
                raise ScenarioError(f"unknown design method {method!r}", file=file, field=field)
    except ValueError as exc:
        raise ScenarioError(f"SALib refused the design: {exc}", file=file, field=field) from None
    X = np.asarray(X, dtype=np.float64)
    if not np.all(np.isfinite(X)):
        raise ScenarioError("the design has non-finite values (check the distributions)", file=file, field=field)
    rows = tuple(tuple(_round(v) for v in row) for row in X)
    return Design(method=method, factors=factors, settings=FrozenDict(settings), X=rows)


def is_power_of_two(n: int) -> bool:
    return n >= 1 and (n & (n - 1)) == 0
