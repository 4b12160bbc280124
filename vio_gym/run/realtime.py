"""Real-time playback: frames arrive at the sensor clock, and a busy estimator misses them.

Without it, :func:`~vio_gym.run.run_episode` waits for an estimator however slow it is.
With ``realtime=RealTime(cpu_scale=4)`` frame k arrives at its sensor time ``t_k`` (the
base environment's frame clock, whatever a wrapper stamps on the observation) and the
estimator is busy with it for ``cost_k * cpu_scale`` seconds of sensor time, where
``cost_k`` is the CPU time (s) the step measured on this machine: this process's CPU time
around ``estimator.step`` and its diagnostics (:func:`time.process_time`, every thread),
plus the CPU time of the estimator's child processes as they report it
(``child_cpu_seconds``, see :func:`cpu_clock`: the native worker of OpenVINS, SchurVINS
and ORB-SLAM3 sends its own process CPU time with every answer). ``cpu_scale`` is how
much slower the target CPU is than this one (an embedded board: about 3-4); 0 plays every
frame and only records the costs.

Frames that arrive while the estimator is busy (``t_j < free``) are missed, by policy:

``drop``
    every frame arriving while busy is never seen; the estimator waits for the next
    frame that arrives after it is free.
``latest``
    a one-frame buffer: the newest frame that arrived while busy is delivered as soon as
    the estimator is free (late: it starts at ``free``, not at ``t_j``); older ones are
    dropped.

A missed frame goes through the environment's :func:`~vio_gym.env.vio_env.frame_dropped`
step, as :class:`~vio_gym.wrappers.FrameDrop`'s frames do: every wrapper still perturbs
its data, its IMU samples reach the estimator with the next frame it sees (the IMU stream
stays complete), and the environment records nothing for it. **Poses of missed frames:**
there are none. The record holds a pose for each answered frame only, stamped with that
frame's sensor time (under ``latest`` the answer is late: its ``latency`` says by how
much); the scores (ATE, coverage, failure rule) run over the answered frames as for any
dropped frame, so an estimator that misses frames is judged on fewer, and fails by the
failure rule (``lost_timeout``) if it answers nothing OK for too long.

The record keeps ``realtime`` (the settings), ``cost`` (CPU s of each answered frame,
unscaled), ``latency`` (s from a frame's arrival to its answer) and ``missed`` (the
frames skipped for being busy). :meth:`RealTime.replay` builds the same playback from a
record (an :class:`~vio_gym.env.EpisodeRecord`, an episode result, or their JSON): the
recorded costs replace the measured ones, so the same frames are missed and a
deterministic estimator gives the same run bit for bit.

Example:
    >>> from vio_gym.wrappers.testing import tiny_env
    >>> from vio_gym.estimators import make_estimator
    >>> from vio_gym.run import run_episode
    >>> rt = RealTime(cpu_scale=1.0, costs=(0.12,) * 40)  # 120 ms per frame at 20 Hz
    >>> r = run_episode(tiny_env(), make_estimator("gt_replay"), seed=0, realtime=rt)
    >>> r.record.missed.tolist()[:4]
    [1, 2, 4, 5]
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from vio_gym.errors import VioGymError

#: The policies of a busy estimator (see the module docstring).
POLICIES = ("drop", "latest")


@dataclass(frozen=True)
class RealTime:
    """Settings of a real-time playback.

    Args:
        cpu_scale: how many times slower the target CPU is than this machine's: a step
            keeps the estimator busy for its measured CPU time times this (s of sensor
            time). 0: no real-time constraint (every frame is played; costs recorded).
        policy: ``"drop"`` or ``"latest"`` (see :mod:`vio_gym.run.realtime`).
        costs: CPU seconds of each answered frame in order (unscaled), used instead of
            measuring: a replay (:meth:`replay`) or a scripted cost. Past its end the
            costs are measured again (and the result says so in a note).
    """

    cpu_scale: float = 1.0
    policy: str = "drop"
    costs: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        scale = self.cpu_scale
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not math.isfinite(scale) \
                or scale < 0:
            raise VioGymError(f"must be a finite number >= 0, got {scale!r}", field="realtime.cpu_scale")
        object.__setattr__(self, "cpu_scale", float(scale))
        if self.policy not in POLICIES:
            raise VioGymError(f"must be one of {', '.join(POLICIES)}, got {self.policy!r}",
                              field="realtime.policy")
        if self.costs is not None:
            try:
                costs = tuple(float(c) for c in self.costs)
            except (TypeError, ValueError):
                raise VioGymError("must be a list of CPU seconds (numbers)", field="realtime.costs") from None
            bad = [c for c in costs if not math.isfinite(c) or c < 0]
            if bad:
                raise VioGymError(f"must be finite and >= 0, got {bad[0]!r}", field="realtime.costs")
            object.__setattr__(self, "costs", costs)

    @property
    def constrained(self) -> bool:
        """True when frames can be missed (``cpu_scale > 0``)."""
        return self.cpu_scale > 0

    def to_dict(self) -> dict[str, Any]:
        """The settings as recorded (``replay``: the costs came from a record)."""
        return {"cpu_scale": self.cpu_scale, "policy": self.policy, "replay": self.costs is not None}

    @classmethod
    def from_any(cls, value: Any, *, field: str = "realtime") -> RealTime | None:
        """A RealTime from a RealTime, a number (``cpu_scale``), a mapping (``cpu_scale``,
        ``policy``, ``costs``), or None/False (no real-time playback)."""
        if value is None or value is False:
            return None
        if isinstance(value, RealTime):
            return value
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return cls(cpu_scale=value)
        if isinstance(value, Mapping):
            unknown = sorted(set(value) - {"cpu_scale", "policy", "costs"})
            if unknown:
                raise VioGymError(f"unknown key(s) {unknown}; known: cpu_scale, policy, costs",
                                  field=f"{field}.{unknown[0]}")
            try:
                return cls(**{k: value[k] for k in value})
            except VioGymError as exc:
                raise VioGymError(exc.message, field=exc.field.replace("realtime", field, 1)) from None
        raise VioGymError(f"expected a cpu_scale or a mapping {{cpu_scale:, policy:}}, got {value!r}",
                          field=field)

    @classmethod
    def replay(cls, record: Any) -> RealTime:
        """The playback that reproduces ``record``: its settings and its recorded costs.

        ``record``: an :class:`~vio_gym.env.EpisodeRecord`, an
        :class:`~vio_gym.run.EpisodeResult`, or the JSON of either (``result.json`` of
        ``vio-gym run --save``, i.e. ``EpisodeResult.to_dict()``, or its ``record``).
        """
        rec = getattr(record, "record", record)  # an EpisodeResult
        if isinstance(rec, Mapping):
            rec = rec.get("record", rec)
            if not isinstance(rec, Mapping):
                raise VioGymError("expected an episode record (a mapping)", field="record")
            settings, costs = rec.get("realtime"), rec.get("cost")
        else:
            settings, costs = getattr(rec, "realtime", None), getattr(rec, "cost", None)
        if not isinstance(settings, Mapping):
            raise VioGymError("the record was not played in real time (no realtime settings)",
                              field="realtime")
        if costs is None:
            raise VioGymError("the record holds no per-frame costs", field="cost")
        costs = [c for c in np.asarray(costs, dtype=object).reshape(-1).tolist()]
        if any(c is None for c in costs):
            raise VioGymError("the record has frames without a measured cost", field="cost")
        return cls(cpu_scale=settings.get("cpu_scale"), policy=settings.get("policy", "drop"),
                   costs=tuple(costs))

    def player(self, frame_times: np.ndarray) -> Player:
        """A fresh :class:`Player` for one episode over the sensor's ``frame_times``."""
        return Player(self, frame_times)


def cpu_clock(estimator: Any) -> float:
    """CPU seconds used so far by this process and the estimator's child processes.

    An estimator that runs its system in another process gives that process's CPU time
    (s, cumulative, as the child last reported it) as ``child_cpu_seconds``; a difference
    of two readings around a step is the step's cost.
    """
    return time.process_time() + child_cpu_seconds(estimator)


def child_cpu_seconds(estimator: Any) -> float:
    """The CPU seconds the estimator's child processes last reported (its
    ``child_cpu_seconds``; 0 without one, or for one that is broken or not a finite number)."""
    try:
        child = getattr(estimator, "child_cpu_seconds", None)
    except Exception:  # noqa: BLE001 - a broken property costs nothing extra
        return 0.0
    ok = isinstance(child, (int, float)) and not isinstance(child, bool) and math.isfinite(child)
    return float(child) if ok else 0.0


class Player:
    """The sensor clock of one episode: which frames a busy estimator misses.

    ``free`` is the sensor time at which the estimator finishes its last frame. Call
    :meth:`answered` after each answered frame and :meth:`misses` for each frame that
    arrives next.
    """

    def __init__(self, realtime: RealTime, frame_times: np.ndarray) -> None:
        self.realtime = realtime
        self.times: list[float] = np.asarray(frame_times, dtype=np.float64).reshape(-1).tolist()
        self.free = -math.inf
        self.costs: list[float] = []
        self.latency: list[float] = []
        self.missed: list[int] = []
        self.measured = 0  # costs measured past the end of the replayed ones

    def cost(self, measured: float) -> float:
        """The cost of the next answered frame: the replayed one, else ``measured``."""
        replayed = self.realtime.costs
        i = len(self.costs)
        if replayed is not None and i < len(replayed):
            return replayed[i]
        if replayed is not None:
            self.measured += 1
        return float(measured)

    def answered(self, k: int, cost: float) -> None:
        """Frame ``k`` was answered at a cost of ``cost`` CPU s (unscaled)."""
        arrival = self.times[k]
        start = arrival if arrival >= self.free else self.free  # late only under "latest"
        self.free = start + cost * self.realtime.cpu_scale
        self.costs.append(cost)
        self.latency.append(self.free - arrival)

    def misses(self, k: int) -> bool:
        """True if frame ``k``, arriving now, is missed (and recorded as such)."""
        if not self.realtime.constrained or self.times[k] >= self.free:
            return False
        if self.realtime.policy == "latest" and not (k + 1 < len(self.times) and self.times[k + 1] < self.free):
            return False  # the newest frame that arrived while busy: delivered when free
        self.missed.append(k)
        return True


def merge_imu(skipped: list[dict[str, Any]], obs: dict[str, Any]) -> dict[str, Any]:
    """``obs`` with the IMU rows of the ``skipped`` observations before its own.

    A padded block (:class:`~vio_gym.env.PaddedImu`: ``imu_count``) keeps its size; more
    samples than it holds raise :class:`~vio_gym.errors.VioGymError`.
    """
    if not skipped:
        return obs
    out = dict(obs)
    if "imu_count" in obs:
        rows = [np.asarray(o["imu"])[: int(o["imu_count"])] for o in (*skipped, obs)]
        merged = np.concatenate(rows, axis=0)
        block = np.zeros_like(np.asarray(obs["imu"]))
        if merged.shape[0] > block.shape[0]:
            raise VioGymError(f"{merged.shape[0]} IMU samples of missed frames do not fit the padded block "
                              f"of {block.shape[0]}; give PaddedImu a larger max_n", field="realtime")
        block[: merged.shape[0]] = merged
        out["imu"] = block
        out["imu_count"] = np.array(merged.shape[0], dtype=np.asarray(obs["imu_count"]).dtype)
        return out
    out["imu"] = np.concatenate([np.asarray(o["imu"]) for o in skipped] + [np.asarray(obs["imu"])], axis=0)
    return out
