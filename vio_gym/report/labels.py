"""What a reader sees: human names and units of swept parameters, grid axes and metrics.

A level in a scenario is a number in the level table's unit (degrees, centimetres,
percent, a log10 exponent, a scale factor). :func:`level_axis` finds, from the run
specs a sweep actually ran, which perturbation argument the level drives and how
(``angle = level``, ``rate = level / 100``, ``x = level``), and names it for a reader:

    >>> from vio_gym.report.labels import level_axis
    >>> ax = level_axis("R_IC", [(0.8, [{"name": "ExtrinsicRotationError", "angle": 0.8}]),
    ...                          (-0.4, [{"name": "ExtrinsicRotationError", "angle": -0.4}])])
    >>> ax.label
    'camera-IMU rotation error Δθ_RIC [°]'
    >>> ax.value_text(0.8)
    '+0.8°'

Every label is plain text (Unicode, no TeX): the figures draw with matplotlib's
mathtext parsing switched off, so a ``$`` in a parameter name is just a character.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

#: Metric names as a reader reads them (units included).
METRIC_LABELS = {
    "penalised_rmse": "ATE RMSE with drift penalty [m]",
    "ate_rmse": "ATE RMSE, SE(3)-aligned [m]",
    "final_ate_rmse": "ATE RMSE of the final trajectory [m]",
    "ate_pct_path": "ATE as % of the path length [%]",
    "final_ate_pct_path": "final-trajectory ATE as % of the path length [%]",
    "coverage": "coverage C = d_track / d_total",
    "ate_rot_rmse": "rotation ATE RMSE [°]",
    "relative_rmse": "relative RMSE (vs the unperturbed run, same seed)",
}


def metric_label(metric: str) -> str:
    """``"ATE RMSE with drift penalty [m]"`` for ``penalised_rmse``; the name itself if unknown."""
    return METRIC_LABELS.get(metric, metric)


@dataclass(frozen=True)
class _Quantity:
    name: str
    symbol: str
    unit: str  # unit of the wrapper's argument ("fraction": 0..1, shown in %)
    kind: str = "linear"  # linear | log10 | scale
    base_unit: str = ""  # log10: unit of the quantity at x = 0


_ACC, _GYR = "m/s²", "rad/s"
_ACC_D, _GYR_D = "m/s²/√Hz", "rad/s/√Hz"


def _quantity(name: str, argument: str, entry: Mapping[str, Any]) -> _Quantity | None:
    """The quantity that argument ``argument`` of perturbation ``name`` sets."""
    accel = entry.get("sensor", "accel") == "accel"
    if name == "ImuBias":
        sym = "b_a" if accel else "b_g"
        what = "accelerometer bias" if accel else "gyroscope bias"
        if argument == "x":
            return _Quantity(what, sym, "", "log10", _ACC if accel else _GYR)
        if argument == "magnitude":
            return _Quantity(what, f"|{sym}|", _ACC if accel else _GYR)
    if name == "ImuNoise":
        sym = "σ_a" if accel else "σ_g"
        what = "accelerometer noise density" if accel else "gyroscope noise density"
        if argument == "x":
            return _Quantity(what, sym, "", "log10", _ACC_D if accel else _GYR_D)
        if argument == "added_density":
            return _Quantity(f"added {what}", sym, _ACC_D if accel else _GYR_D)
    table = {
        ("ExtrinsicRotationError", "angle"): _Quantity("camera-IMU rotation error", "Δθ_RIC", "°"),
        ("ExtrinsicTranslationError", "offset"): _Quantity("camera-IMU translation error", "Δt_IC", "cm"),
        ("FocalLengthError", "scale"): _Quantity("focal length", "f / f_true", "×", "scale"),
        ("PrincipalPointError", "offset"): _Quantity("principal point offset", "Δc_p", "px"),
        ("DistortionError", "scale"): _Quantity("radial distortion", "k1 / k1_true", "×", "scale"),
        ("Occlusion", "rate"): _Quantity("occlusion rate", "p", "fraction"),
        ("Occlusion", "dynamics"): _Quantity("dynamic factor", "d = F_mask/F_dataset", ""),
        ("TimeOffset", "offset"): _Quantity("camera-IMU time offset", "Δt_d", "s"),
        ("ImuGap", "duration"): _Quantity("IMU gap", "duration", "s"),
        ("FrameDrop", "rate"): _Quantity("frame drop rate", "", "fraction"),
        ("ImageNoise", "sigma"): _Quantity("image noise", "σ_img", "grey levels"),
        ("MotionBlur", "length"): _Quantity("motion blur length", "", "px"),
        ("Photometric", "brightness"): _Quantity("brightness offset", "", "grey levels"),
        ("Photometric", "contrast"): _Quantity("contrast gain", "", "×", "scale"),
    }
    return table.get((name, argument))


@dataclass(frozen=True)
class LevelAxis:
    """How to read the levels of one swept parameter (or one grid axis).

    Attributes:
        key: the parameter's (axis's) name in the scenario (``R_IC``, ``rate``).
        name: what it is (``camera-IMU rotation error``).
        symbol: its symbol, plain text (``Δθ_RIC``; may be empty).
        unit: the unit the levels are written in (``°``, ``%``, ``cm``, ``×``; empty: none).
        kind: ``linear``, ``log10`` (the level x scales ``base`` by 10^x) or ``scale``
            (a factor on the true value; 1 is the truth).
        base: log10 only: the quantity at x = 0 (None: the sequence's calibrated value).
        base_unit: log10 only: the unit of ``base``.
        perturbation: ``Name.argument`` the level drives (empty if unknown).
        scale: level = argument value × ``scale`` (100 for a rate written in %).
    """

    key: str
    name: str
    symbol: str = ""
    unit: str = ""
    kind: str = "linear"
    base: float | None = None
    base_unit: str = ""
    perturbation: str = ""
    scale: float = 1.0

    def level_of(self, value: float) -> float:
        """The level (in the scenario's unit) of a value of the driven argument."""
        return float(f"{float(value) * self.scale:.12g}")

    @property
    def title(self) -> str:
        """``camera-IMU rotation error Δθ_RIC``."""
        return f"{self.name} {self.symbol}".strip()

    @property
    def label(self) -> str:
        """The axis label, with its unit: ``camera-IMU rotation error Δθ_RIC [°]``."""
        if self.kind == "log10":
            return f"{self.title}: level x, {self._log_formula()}"
        return f"{self.title} [{self.unit}]" if self.unit else self.title

    def _log_formula(self) -> str:
        sym = self.symbol or self.name
        if self.base is None:
            return f"{sym} = 10^x × calibrated"
        return f"|{sym}| = {_num(self.base)}·10^x {self.base_unit}".strip()

    def value_text(self, level: Any) -> str:
        """A level as a reader reads it: ``+0.8°``, ``30 %``, ``×1.05 (+5.0 %)``,
        ``x = 0.4 (0.251 m/s²)``."""
        if not _is_number(level):
            return str(level)
        v = float(level)
        if self.kind == "log10":
            phys = self.physical(v)
            return f"x = {_num(v)}" + (f" ({_num(phys[0])} {phys[1]})" if phys else f" (×{_num(10.0 ** v)} calibrated)")
        if self.kind == "scale":
            return f"×{_num(v)} ({(v - 1.0) * 100.0:+.1f} %)"
        if self.unit in ("°", "%"):
            sign = "+" if v > 0 and self.unit == "°" else ""
            return f"{sign}{_num(v)}{'' if self.unit == '°' else ' '}{self.unit}"
        if self.unit:
            return f"{'+' if v > 0 and self._signed() else ''}{_num(v)} {self.unit}"
        return _num(v)

    def _signed(self) -> bool:
        return self.unit in ("cm", "px", "s")

    def physical(self, level: float) -> tuple[float, str] | None:
        """(value, unit) of a level in the quantity's own terms, for statements:
        log10 levels as the quantity (``0.251 m/s²``), scales as a percentage error;
        None where the level is already that (or the base is the calibration's)."""
        if self.kind == "log10":
            return None if self.base is None else (self.base * 10.0 ** float(level), self.base_unit)
        if self.kind == "scale":
            return ((float(level) - 1.0) * 100.0, "%")
        return None


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _num(v: float) -> str:
    """A short number: four significant digits (0.8, 0.2512, 0.001, 12.5)."""
    return f"{v:.4g}"


def format_number(v: Any) -> str:
    """Numbers in tables and statements: 3-4 significant digits, ``–`` for none."""
    if v is None:
        return "–"
    if isinstance(v, bool) or not _is_number(v):
        return str(v)
    if isinstance(v, int):
        return str(v)
    return "nan" if math.isnan(v) else _num(float(v))


def _driven(level_entries: Sequence[tuple[Any, Sequence[Mapping[str, Any]]]],
            key: str = "") -> tuple[str, str, Mapping, float] | None:
    """(perturbation, argument, an entry, divisor) of the argument every run's level
    drives as ``value = level / divisor``; None if there is none."""
    numeric = [(float(lv), st) for lv, st in level_entries if _is_number(lv)]
    if not numeric:
        return None
    candidates: dict[tuple[int, str, str], list[float]] = {}
    first_level, first_stack = numeric[0]
    for i, e in enumerate(first_stack):
        for arg, val in e.items():
            if arg != "name" and _is_number(val):
                candidates[(i, str(e.get("name")), arg)] = []
    for lv, stack in numeric:
        for key in list(candidates):
            i, name, arg = key
            if i >= len(stack) or stack[i].get("name") != name or not _is_number(stack[i].get(arg)):
                del candidates[key]
                continue
            val = float(stack[i][arg])
            if lv == 0 and val == 0:
                continue
            if val == 0:
                del candidates[key]
                continue
            candidates[key].append(lv / val)
    found = [(i, name, arg, ratios[0]) for (i, name, arg), ratios in candidates.items()
             if ratios and all(math.isclose(r, ratios[0], rel_tol=1e-9) for r in ratios)]
    if not found:
        return None
    # with few levels several arguments may look proportional: prefer the one named like
    # the parameter (an axis ``rate`` drives ``Occlusion.rate``), then a unit divisor (1, 100)
    found.sort(key=lambda c: (c[2] != key, not any(math.isclose(c[3], d) for d in (1.0, 100.0))))
    i, name, arg, ratio = found[0]
    return name, arg, first_stack[i], ratio


def level_axis(
    key: str,
    level_entries: Iterable[tuple[Any, Sequence[Mapping[str, Any]]]],
    info: Mapping[str, Any] | None = None,
) -> LevelAxis:
    """Describe parameter (or grid axis) ``key`` from ``(level, perturbation stack)`` of
    the runs that swept it; ``info`` is the scenario's entry (``label``, ``unit``)."""
    info = dict(info or {})
    found = _driven(list(level_entries), key)
    if found is not None:
        name, arg, entry, divisor = found
        q = _quantity(name, arg, entry)
        if q is not None:
            unit = q.unit
            if unit == "fraction":
                unit = "%" if math.isclose(divisor, 100.0) else ""
            elif not math.isclose(divisor, 1.0) and q.kind != "log10":
                unit = info.get("unit") or f"{q.unit} × {_num(divisor)}"
            base = None
            if q.kind == "log10" and name == "ImuBias":
                from vio_gym.wrappers.imu import NOMINAL_ACCEL_BIAS, NOMINAL_GYRO_BIAS

                nominal = entry.get("nominal")
                base = float(nominal) if _is_number(nominal) else (
                    NOMINAL_ACCEL_BIAS if entry.get("sensor", "accel") == "accel" else NOMINAL_GYRO_BIAS)
            elif q.kind == "log10" and _is_number(entry.get("nominal")):
                base = float(entry["nominal"])
            return LevelAxis(key=key, name=info.get("label") or q.name, symbol=q.symbol, unit=unit,
                             kind=q.kind, base=base, base_unit=q.base_unit, perturbation=f"{name}.{arg}",
                             scale=divisor)
    unit = str(info.get("unit") or "")
    driven = "" if found is None else f"{found[0]}.{found[1]}"
    return LevelAxis(key=key, name=info.get("label") or key, unit=unit, perturbation=driven,
                     scale=1.0 if found is None else found[3])


def plan_axes(plan: Mapping[str, Any]) -> dict[str, dict[str, LevelAxis]]:
    """``{protocol: {parameter or grid axis: LevelAxis}}`` of a results folder's plan
    (``ResultStore.plan()``), read off the perturbation stacks its runs ran."""
    summary = plan.get("scenario", {}) or {}
    runs = [r.get("spec", {}) for r in plan.get("runs", [])]
    out: dict[str, dict[str, LevelAxis]] = {}
    for proto in summary.get("protocols", []):
        name, kind = proto.get("name"), proto.get("kind")
        mine = [s for s in runs if (s.get("tags") or {}).get("protocol") == name]
        found: dict[str, LevelAxis] = {}
        if kind == "oat":
            for par in proto.get("parameters", []):
                pts = [(s["tags"].get("level"), s.get("perturbations", ())) for s in mine
                       if s["tags"].get("parameter") == par["name"]]
                found[par["name"]] = level_axis(par["name"], pts, par)
        elif kind == "grid":
            for axis, _levels in proto.get("axes", []):
                pts = [((s["tags"].get("axes") or {}).get(axis), s.get("perturbations", ())) for s in mine]
                found[axis] = level_axis(axis, pts)
        out[str(name)] = found
    return out
