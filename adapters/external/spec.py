"""Declarative spec of an external estimator process (one YAML file per system).

Keys (``{placeholders}`` are filled per episode, see :data:`PLACEHOLDERS`)::

    name: openvins
    input:                       # how the perturbed stream is exported
      format: bag                # euroc | bag
      ros_version: 1             # bag only: 1 or 2
      topics: {cam0: /cam0/image_raw, cam1: /cam1/image_raw, imu: /imu0}   # or a preset name
      image_format: raw          # bag only: raw | png | jpeg
    config:                      # the calibration dialect written from the believed calibration
      dialect: openvins          # openvins | schurvins | airslam | orbslam3
      options: {calib_cam_extrinsics: false}
    command: [roslaunch, ov_msckf, serial.launch, "path_bag:={data}"]   # an argument list, never a shell string
    cwd: "{workdir}"
    env: {ROS_LOG_DIR: "{workdir}/ros"}
    timeout: 900                 # seconds for the whole process
    trajectory:
      path: "{output}/traj.txt"  # where the trajectory appears (a glob is allowed)
      format: tum                # tum: t x y z qx qy qz qw [more columns ignored] | euroc_ns: t_ns x y z qx qy qz qw
      time_offset: 0.0           # seconds added to the file's times to get the stream's
      frame: body                # body (IMU pose T_W_B) | cam0 (T_W_C0, turned into T_W_B with the believed T_B_C0)
      keyframes_only: false      # sparse output: the replay interpolates over gaps up to max_gap
      max_gap: 0.5

Placeholders: ``{workdir}`` (the episode's folder), ``{data}`` (the exported EuRoC folder or
bag), ``{euroc_mav0}`` (``{data}/mav0``), ``{config}`` (the folder of the dialect's files),
``{config.ROLE}`` (one file of the dialect, e.g. ``{config.settings}``), ``{output}`` (a
folder for results), ``{vocabulary}`` (the ORB vocabulary, resolved only when used),
``{python}`` (this interpreter).
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

from vio_gym.errors import EstimatorError

SPEC_DIR = Path(__file__).resolve().parent / "specs"
PLACEHOLDERS = ("workdir", "data", "euroc_mav0", "config", "output", "vocabulary", "python")
FORMATS = ("tum", "euroc_ns")
FRAMES = ("body", "cam0")
_FIELD = re.compile(r"\{([a-z_0-9.]+)\}")


@dataclass(frozen=True)
class TrajectorySpec:
    path: str
    format: str = "tum"
    time_offset: float = 0.0
    frame: str = "body"
    keyframes_only: bool = False
    max_gap: float = 0.5


@dataclass(frozen=True)
class ExternalSpec:
    """A parsed, validated spec (see the module docstring)."""

    name: str
    command: tuple[str, ...]
    trajectory: TrajectorySpec
    input_format: str = "euroc"
    ros_version: int = 1
    topics: Any = "cerberus"
    image_format: str = "raw"
    dialect: str | None = None
    dialect_options: Mapping[str, Any] = field(default_factory=dict)
    cwd: str = "{workdir}"
    env: Mapping[str, str] = field(default_factory=dict)
    timeout: float = 600.0
    file: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "input": {"format": self.input_format, "ros_version": self.ros_version,
                      "topics": self.topics, "image_format": self.image_format},
            "config": {"dialect": self.dialect, "options": dict(self.dialect_options)},
            "command": list(self.command), "cwd": self.cwd, "env": dict(self.env),
            "timeout": self.timeout,
            "trajectory": dict(self.trajectory.__dict__),
        }

    @property
    def program(self) -> str:
        return self.command[0]


def _err(msg: str, field: str, file: Any) -> EstimatorError:
    return EstimatorError(msg, file=file, field=field)


def parse_spec(d: Mapping[str, Any], *, file: str | PathLike[str] | None = None) -> ExternalSpec:
    """Validate a spec mapping; errors name the file and the field."""
    if not isinstance(d, Mapping):
        raise _err("a spec must be a mapping", "spec", file)
    unknown = set(d) - {"name", "input", "config", "command", "cwd", "env", "timeout", "trajectory"}
    if unknown:
        raise _err(f"unknown key(s) {sorted(unknown)}", "spec", file)
    for key in ("name", "command", "trajectory"):
        if key not in d:
            raise _err("missing key", key, file)
    cmd = d["command"]
    if isinstance(cmd, str) or not isinstance(cmd, list) or not cmd or not all(isinstance(a, (str, int, float)) for a in cmd):
        raise _err("must be a non-empty list of arguments (never a shell string)", "command", file)
    inp = dict(d.get("input") or {})
    fmt = inp.pop("format", "euroc")
    if fmt not in ("euroc", "bag"):
        raise _err(f"must be 'euroc' or 'bag', got {fmt!r}", "input.format", file)
    ros_version = int(inp.pop("ros_version", 1))
    if ros_version not in (1, 2):
        raise _err(f"must be 1 or 2, got {ros_version!r}", "input.ros_version", file)
    topics = inp.pop("topics", "cerberus")
    image_format = inp.pop("image_format", "raw")
    if inp:
        raise _err(f"unknown key(s) {sorted(inp)}", "input", file)
    cfg = dict(d.get("config") or {})
    dialect = cfg.pop("dialect", None)
    from vio_gym_adapters.external.dialects import DIALECTS

    if dialect is not None and dialect not in DIALECTS:
        raise _err(f"unknown dialect {dialect!r}; known: {sorted(DIALECTS)}", "config.dialect", file)
    options = cfg.pop("options", {}) or {}
    if cfg:
        raise _err(f"unknown key(s) {sorted(cfg)}", "config", file)
    tr = d["trajectory"]
    if not isinstance(tr, Mapping) or "path" not in tr:
        raise _err("must be a mapping with at least 'path'", "trajectory", file)
    bad = set(tr) - set(TrajectorySpec.__dataclass_fields__)
    if bad:
        raise _err(f"unknown key(s) {sorted(bad)}", "trajectory", file)
    traj = TrajectorySpec(**{k: tr[k] for k in tr})
    if traj.format not in FORMATS:
        raise _err(f"must be one of {FORMATS}, got {traj.format!r}", "trajectory.format", file)
    if traj.frame not in FRAMES:
        raise _err(f"must be one of {FRAMES}, got {traj.frame!r}", "trajectory.frame", file)
    try:
        timeout = float(d.get("timeout", 600.0))
    except (TypeError, ValueError):
        raise _err(f"must be a number, got {d.get('timeout')!r}", "timeout", file) from None
    if not timeout > 0:
        raise _err(f"must be positive, got {timeout}", "timeout", file)
    env = d.get("env") or {}
    if not isinstance(env, Mapping):
        raise _err("must be a mapping", "env", file)
    return ExternalSpec(
        name=str(d["name"]), command=tuple(str(a) for a in cmd), trajectory=traj,
        input_format=fmt, ros_version=ros_version, topics=topics, image_format=image_format,
        dialect=dialect, dialect_options=dict(options), cwd=str(d.get("cwd", "{workdir}")),
        env={str(k): str(v) for k, v in env.items()}, timeout=timeout,
        file=None if file is None else str(file),
    )


def is_shipped_spec(name: str) -> bool:
    """True if ``name`` is the name of a spec shipped in :data:`SPEC_DIR` (``openvins``...)."""
    return bool(re.fullmatch(r"[a-z0-9_]+", name)) and (SPEC_DIR / f"{name}.yaml").is_file()


def load_spec(spec: str | PathLike[str] | Mapping[str, Any]) -> ExternalSpec:
    """A spec from a mapping, a YAML path, or the name of a shipped spec (``openvins``...)."""
    if isinstance(spec, Mapping):
        return parse_spec(spec)
    path = Path(spec)
    if isinstance(spec, str) and is_shipped_spec(spec):
        path = SPEC_DIR / f"{spec}.yaml"
    import yaml

    try:
        with open(path, encoding="utf-8") as fh:
            d = yaml.safe_load(fh)
    except FileNotFoundError:
        shipped = sorted(p.stem for p in SPEC_DIR.glob("*.yaml"))
        raise EstimatorError(f"spec not found (shipped specs: {', '.join(shipped)})", file=path,
                             field="spec") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise EstimatorError(f"malformed YAML ({getattr(exc, 'problem', exc)})", file=path,
                             line=None if mark is None else mark.line + 1) from None
    return parse_spec(d, file=path)


def fill(template: str, values: Mapping[str, str], *, file: Any = None, field: str = "command") -> str:
    """Replace ``{name}`` placeholders; an unknown one raises EstimatorError."""
    def sub(m: re.Match[str]) -> str:
        key = m.group(1)
        if key not in values:
            raise EstimatorError(f"unknown placeholder {{{key}}}; known: {sorted(values)}",
                                 file=file, field=field)
        return str(values[key])

    return _FIELD.sub(sub, template)


def placeholders_used(spec: ExternalSpec) -> set[str]:
    texts = list(spec.command) + [spec.cwd, spec.trajectory.path] + list(spec.env.values())
    return {m.group(1) for t in texts for m in _FIELD.finditer(t)}


def is_shipped_spec_value(spec: Any) -> bool:
    """True if a config's ``spec`` value is one shipped with vio_gym: a shipped spec's name,
    or the path of a file in :data:`SPEC_DIR` (see :mod:`vio_gym.trust`)."""
    if isinstance(spec, str) and is_shipped_spec(spec):
        return True
    if not isinstance(spec, (str, PathLike)) or not str(spec):
        return False
    real = Path(os.path.realpath(Path(spec).expanduser()))
    return real.parent == Path(os.path.realpath(SPEC_DIR)) and real.is_file()
