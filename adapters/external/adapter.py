"""An external estimator process driven by a spec: export, write config, launch, parse.

External systems (OpenVINS, SchurVINS, AirSLAM, ORB-SLAM3's own binaries) read a whole
recording and write a trajectory file, so they run after the stream is complete:

1. :class:`ExternalProcess` records the (perturbed) stream the environment produces,
   frame by frame, into its work folder;
2. :meth:`ExternalProcess.final_trajectory` exports it (EuRoC folder or ROS bag, with
   :mod:`vio_gym.data.export`), writes the system's calibration dialect from the believed
   calibration, runs the command (an argument list, in its own process group, with the
   spec's timeout) and reads the trajectory;
3. :func:`run_offline_episode` plays the environment twice: once to record, once to
   answer each frame from the parsed trajectory (:class:`TrajectoryReplay`), so the
   environment scores the system as it scores online agents (failures, coverage,
   penalised RMSE) and the final ATE is the trajectory's.

A process that exits non-zero, times out or writes no trajectory raises
:class:`~vio_gym.errors.EstimatorError` with the reason and the tail of its log; in
:func:`run_offline_episode` that is a failed episode. What fails on the harness's side --
the environment (a corrupt image, a perturbation), or an ``OSError`` while recording or
exporting (a full disk) -- is raised instead, so a sweep records an ``error``, not a
failure of the system.

The program runs in a process group of its own: on its timeout, on an interruption
(Ctrl-C) and after it exits, the whole group is killed (helpers it forked included).
Inside a sweep's run the group is also registered with the run
(:func:`vio_gym.run.children.register_group`), so the harness kills it when it kills
the run. Episode folders are the estimator's own (:func:`vio_gym.run.children.owned_workdir`):
inside a run they live in the run's scratch folder and go with it however the run
ends; ``close`` removes them unless ``keep_workdir``.
"""

from __future__ import annotations

import dataclasses
import glob
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Iterator, Mapping
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from vio_gym_adapters.external.dialects import write_dialect
from vio_gym_adapters.external.spec import (
    ExternalSpec,
    fill,
    is_shipped_spec,
    load_spec,
    placeholders_used,
)
from vio_gym_adapters.native.process import log_tail

from vio_gym.calibration import Calibration
from vio_gym.errors import EstimatorError
from vio_gym.estimator import Estimate, Observation, Status
from vio_gym.geometry import inv_T
from vio_gym.run.children import kill_group, owned_workdir, register_group
from vio_gym.sweep.housekeeping import process_start_time
from vio_gym.trajectory import Trajectory


def read_trajectory(path: str | PathLike[str], fmt: str) -> Trajectory:
    """An external program's trajectory through :mod:`vio_gym.trajectory_formats` (the one reader).

    ``tum``: ``t x y z qx qy qz qw`` in seconds (extra columns ignored: OpenVINS's
    covariance); ``euroc_ns``: the same columns with nanosecond stamps (ORB-SLAM3's
    ``SaveTrajectoryEuRoC``). An empty file is an empty trajectory; of repeated stamps the
    last pose is kept; a malformed file is an :class:`~vio_gym.errors.EstimatorError`
    naming the file and the line.
    """
    return read_program_trajectory(path, time_unit="ns" if fmt == "euroc_ns" else "s")


def read_program_trajectory(path: str | PathLike[str], *, time_unit: str) -> Trajectory:
    """A ``t x y z qx qy qz qw`` file a system wrote (stamps in ``time_unit``), read by
    :func:`vio_gym.trajectory_formats.read_trajectory`: empty or absent is empty, repeated
    stamps keep their last pose, a malformed file is one EstimatorError line.

    The stamps are read as plain numbers and scaled: systems print nanoseconds as floats
    (ORB-SLAM3's ``setprecision(6)`` gives ``1.40364e+18``), which the reader's own unit
    check rightly refuses as either unit in a file of unknown origin, so the layout is
    given (TUM columns, numbers as they stand) rather than detected.
    """
    import warnings

    from vio_gym.errors import DataWarning, TrajectoryError
    from vio_gym.trajectory_formats import TUM_COLUMNS, TrajectoryLayout, _read_text, _scan_text

    p = Path(path)
    if not p.is_file() or not p.read_text(errors="replace").strip():
        return Trajectory.empty()
    try:
        text = _scan_text(p)
        layout = TrajectoryLayout("tum", text.delimiter, TUM_COLUMNS, "s")
        with warnings.catch_warnings():  # a system's repeated stamps are its own business
            warnings.simplefilter("ignore", DataWarning)
            tr = _read_text(p, layout, text, project_rotations=False, unique=False)
    except TrajectoryError as exc:
        raise EstimatorError(str(exc)) from None
    keep = np.r_[np.diff(tr.t) > 0, True]  # of repeated stamps, the last pose the system wrote
    return Trajectory(tr.t[keep] * (1.0 if time_unit == "s" else 1e-9), tr.T[keep])


class ExternalProcess:
    """An estimator that is an external program described by a spec.

    Args:
        spec: a spec mapping, a YAML path, or a shipped spec's name (``openvins``,
            ``schurvins``, ``airslam``, ``orbslam3_upstream``).
        timeout: overrides the spec's timeout (s).
        options: overrides of the dialect options (e.g. ``{"calib_cam_intrinsics": True}``).
        vocabulary: ORB vocabulary for ``{vocabulary}`` (default: as the orbslam3 adapter).
        workdir: parent folder of the episode folders (default: the temp folder);
            ``keep_workdir`` keeps them after ``close``.
    """

    offline = True
    #: Behaviour version: bumped whenever a change moves the numbers this estimator
    #: produces (``bench/sections.py`` records it; the staleness test compares).
    version = "1"

    def __init__(self, spec: str | PathLike[str] | Mapping[str, Any], *, timeout: float | None = None,
                 options: Mapping[str, Any] | None = None, vocabulary: str | None = None,
                 workdir: str | PathLike[str] | None = None, keep_workdir: bool = False) -> None:
        base = load_spec(spec)
        changes: dict[str, Any] = {}
        if timeout is not None:
            if not float(timeout) > 0:
                raise EstimatorError(f"must be positive, got {timeout}", field="timeout")
            changes["timeout"] = float(timeout)
        if options:
            changes["dialect_options"] = {**base.dialect_options, **dict(options)}
        self.spec: ExternalSpec = dataclasses.replace(base, **changes) if changes else base
        self.vocabulary = vocabulary
        self.workdir_parent = None if workdir is None else Path(workdir)
        self.keep_workdir = bool(keep_workdir)
        self._workdir: Path | None = None
        self._remove_workdir: Callable[[], None] | None = None
        self._calibration: Calibration | None = None
        self._n = 0
        self._times: list[float] = []
        self._final: Trajectory | None = None
        self.run_info: dict[str, Any] = {}

    @staticmethod
    def untrusted_code(config: Mapping[str, Any]) -> str | None:
        """The command a config would run that is not one of the shipped specs, or None
        (see :mod:`vio_gym.trust`): an inline spec or a spec file names its own command."""
        spec = config.get("spec")
        if spec is None or (isinstance(spec, str) and is_shipped_spec(spec)):
            return None
        if isinstance(spec, Mapping):
            return f"an inline external spec runs its command {list(spec.get('command') or [])!r}"
        return f"external spec {str(spec)!r} is not shipped with vio_gym: it runs the command it names"

    @classmethod
    def available_for(cls, spec: str | PathLike[str] | Mapping[str, Any]) -> tuple[bool, str]:
        try:
            s = load_spec(spec)
        except EstimatorError as exc:
            return False, str(exc)
        prog = s.program
        if "{" in prog:
            return True, ""
        found = shutil.which(prog)
        return (True, f"{prog} at {found}") if found else (False, f"{prog!r} not found on PATH")

    # -- the estimator protocol ------------------------------------------------------------
    def reset(self, calibration: Calibration, seed: int | None = None) -> None:
        self.close()
        self._calibration = calibration
        self._workdir, self._remove_workdir = owned_workdir(
            f"vio_gym_{self.spec.name}_", self.workdir_parent, keep=self.keep_workdir)
        (self._workdir / "stream").mkdir()
        self._n, self._times, self._final, self.run_info = 0, [], None, {}

    def step(self, observation: Observation) -> Estimate:
        """Record the frame; an offline system has no online estimate (NOT_INITIALIZED)."""
        if self._workdir is None:
            raise EstimatorError("step() before reset()", field="reset")
        t = float(np.asarray(observation["t"]))
        np.savez(self._workdir / "stream" / f"{self._n:07d}.npz", t=np.float64(t),
                 cam0=np.asarray(observation["cam0"]), cam1=np.asarray(observation["cam1"]),
                 imu=np.asarray(observation["imu"], dtype=np.float64).reshape(-1, 7))
        self._n += 1
        self._times.append(t)
        return Estimate.not_initialized()

    def _frames(self) -> Iterator[Any]:
        from vio_gym.data.export import Frame

        for i in range(self._n):
            with np.load(self._workdir / "stream" / f"{i:07d}.npz") as z:
                yield Frame(float(z["t"]), z["cam0"], z["cam1"], z["imu"])

    def final_trajectory(self) -> Trajectory | None:
        """Run the system on the recorded stream and return its trajectory (T_W_B)."""
        if self._final is not None:
            return self._final if len(self._final) else None
        if self._workdir is None or self._calibration is None or self._n == 0:
            return None
        self._final = self._run()
        return self._final if len(self._final) else None

    def _run(self) -> Trajectory:
        from vio_gym.data.export import export_bag, export_euroc

        spec, wd, cal = self.spec, self._workdir, self._calibration
        data = wd / ("euroc" if spec.input_format == "euroc" else ("data.bag" if spec.ros_version == 1 else "data_bag"))
        if spec.input_format == "euroc":
            export_euroc(self._frames(), data, calibration=cal)
        else:
            export_bag(self._frames(), data, ros_version=spec.ros_version, topics=spec.topics,
                       image_format=spec.image_format, calibration=cal, ground_truth_topic=None)
        shutil.rmtree(wd / "stream", ignore_errors=True)
        config_dir = wd / "config"
        output = wd / "output"
        output.mkdir(exist_ok=True)
        files: dict[str, Path] = {}
        if spec.dialect is not None:
            opts = dict(spec.dialect_options)
            if spec.dialect == "orbslam3":
                opts.setdefault("frame_times", np.array(self._times))
            if spec.dialect == "openvins" and isinstance(spec.topics, Mapping):
                opts.setdefault("topics", dict(spec.topics))
            files = write_dialect(spec.dialect, config_dir, cal, **opts)
        else:
            config_dir.mkdir(exist_ok=True)
        values = {"workdir": str(wd), "data": str(data), "euroc_mav0": str(data / "mav0"),
                  "config": str(config_dir), "output": str(output), "python": sys.executable}
        values.update({f"config.{role}": str(p) for role, p in files.items()})
        if "vocabulary" in placeholders_used(spec):
            from vio_gym_adapters.orbslam3.vocabulary import resolve_vocabulary

            values["vocabulary"] = str(resolve_vocabulary(self.vocabulary))
        args = [fill(a, values, file=spec.file) for a in spec.command]
        cwd = Path(fill(spec.cwd, values, file=spec.file, field="cwd"))
        env = dict(os.environ, **{k: fill(v, values, file=spec.file, field="env") for k, v in spec.env.items()})
        log = wd / "process.log"
        self.run_info = {"command": args, "cwd": str(cwd), "timeout": spec.timeout,
                         "dialect": spec.dialect, "dialect_options": {k: v for k, v in spec.dialect_options.items()},
                         "log": str(log)}
        with open(log, "wb") as fh:
            try:
                proc = subprocess.Popen(args, cwd=cwd, env=env, stdout=fh, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL, start_new_session=True)
            except OSError as exc:
                raise EstimatorError(f"cannot start {args[0]!r}: {exc}", file=spec.file, field="command") from None
            started = process_start_time(proc.pid)  # tells its group from a later one of its pid
            register_group(proc.pid)  # the harness kills it if it kills this run
            try:
                code = proc.wait(timeout=spec.timeout)
            except subprocess.TimeoutExpired:
                _kill_and_reap(proc, started)
                self.run_info["returncode"] = None
                raise EstimatorError(f"{spec.name} timed out after {spec.timeout:g} s (killed)"
                                     + self._log_note(log), field="timeout") from None
            except BaseException:  # interrupted (Ctrl-C): the program goes too
                _kill_and_reap(proc, started)
                raise
            kill_group(proc.pid, started)  # helpers it forked and left running
        self.run_info["returncode"] = code
        if code != 0:
            how = f"killed by signal {-code}" if code < 0 else f"exited with code {code}"
            raise EstimatorError(f"{spec.name} {how}" + self._log_note(log), field="command")
        # the filled-in paths are literal (a folder may be called "run[a]"); only the
        # spec's own pattern characters are a glob
        pattern = fill(spec.trajectory.path, {k: glob.escape(v) for k, v in values.items()},
                       file=spec.file, field="trajectory.path")
        found = sorted(glob.glob(pattern))
        if not found:
            raise EstimatorError(f"{spec.name} wrote no trajectory at {pattern}" + self._log_note(log),
                                 field="trajectory.path")
        traj = read_trajectory(found[-1], spec.trajectory.format)
        self.run_info["trajectory_file"] = found[-1]
        if len(traj) == 0:
            return traj
        traj = Trajectory(traj.t + spec.trajectory.time_offset, traj.T)
        if spec.trajectory.frame == "cam0":
            traj = traj.transform(right=inv_T(cal.cameras[0].T_B_C))
        return _snap(traj, np.array(self._times))

    def play(self, env: Any, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        """Play one episode of ``env`` the offline way (:func:`run_offline_episode`).

        A runner that finds ``play`` on an estimator calls it instead of ``run_episode``:
        an offline system cannot answer frame by frame.
        """
        return run_offline_episode(env, self, seed=seed, options=options)

    @staticmethod
    def _log_note(log: Path) -> str:
        tail = log_tail(log, 8)
        return f"; its output ended: {tail}" if tail else ""

    @property
    def workdir(self) -> Path | None:
        return self._workdir

    def close(self) -> None:
        """Remove the episode folder unless kept (idempotent); a kept folder stays in ``workdir``."""
        if self._workdir is not None and not self.keep_workdir:
            remove = self._remove_workdir
            self._remove_workdir = None
            if remove is not None:
                remove()
            else:  # pragma: no cover - a folder set by hand
                shutil.rmtree(self._workdir, ignore_errors=True)
            self._workdir = None


def _kill_and_reap(proc: subprocess.Popen, started: int | None) -> None:
    """Kill the program's whole process group and reap the program."""
    kill_group(proc.pid, started)
    proc.wait()


def _snap(traj: Trajectory, frame_times: np.ndarray, tol: float = 1e-3) -> Trajectory:
    """Snap trajectory stamps to the nearest frame time within ``tol`` (file precision)."""
    if not len(frame_times):
        return traj
    t = traj.t.copy()
    j = np.clip(np.searchsorted(frame_times, t), 1, max(len(frame_times) - 1, 1))
    if len(frame_times) == 1:
        near = np.zeros(len(t), int)
    else:
        near = np.where(np.abs(frame_times[j - 1] - t) <= np.abs(frame_times[j] - t), j - 1, j)
    close = np.abs(frame_times[near] - t) < tol
    t[close] = frame_times[near][close]
    keep = np.r_[np.diff(t) > 0, True]
    return Trajectory(t[keep], traj.T[keep])


class TrajectoryReplay:
    """Answers each frame from a finished trajectory (T_W_B): OK where it has a pose (or can
    interpolate across a gap of at most ``max_gap`` s), NOT_INITIALIZED before its first
    pose, LOST after its last or in longer gaps."""

    def __init__(self, trajectory: Trajectory | None, *, max_gap: float = 0.5,
                 error: BaseException | None = None) -> None:
        self.trajectory = trajectory if trajectory is not None else Trajectory.empty()
        self.max_gap = float(max_gap)
        self.error = error

    def reset(self, calibration: Calibration, seed: int | None = None) -> None:
        if self.error is not None:
            raise self.error

    def step(self, observation: Observation) -> Estimate:
        tr, t = self.trajectory, float(np.asarray(observation["t"]))
        if len(tr) == 0 or t < tr.t[0] - 1e-6:
            return Estimate.not_initialized()
        if t > tr.t[-1] + 1e-6:
            return Estimate.lost()
        i = int(np.searchsorted(tr.t, t))
        if i < len(tr) and abs(tr.t[i] - t) <= 1e-6:
            return Estimate(tr.T[i], Status.OK)
        if i > 0 and abs(tr.t[i - 1] - t) <= 1e-6:
            return Estimate(tr.T[i - 1], Status.OK)
        if 0 < i < len(tr) and tr.t[i] - tr.t[i - 1] <= self.max_gap:
            return Estimate(tr.select(np.array([i - 1, i])).interpolate(np.array([t])).T[0], Status.OK)
        return Estimate.lost()

    def final_trajectory(self) -> Trajectory | None:
        return self.trajectory if len(self.trajectory) else None

    def close(self) -> None:
        pass


def run_offline_episode(env: Any, estimator: ExternalProcess, *, seed: int | None = None,
                        options: dict[str, Any] | None = None) -> Any:
    """Record the stream, run the external system, replay its trajectory through ``env``.

    Returns the :class:`~vio_gym.run.EpisodeResult` of the replay (``estimator`` set to the
    external adapter's name); a process failure is a failed episode with the reason.

    Raises:
        Exception: what the environment raises (the harness's data or perturbations), and
            an ``OSError`` of the adapter's own recording or export (a full disk): faults
            of the harness, not of the system.
    """
    from vio_gym.run.episode import run_episode

    obs, info = env.reset(seed=seed, options=options)
    error: BaseException | None = None
    traj = None

    def system(call: Callable[..., Any], *args: Any) -> Any:
        """``call(*args)``; an exception but an OSError is the system's failure (kept in ``error``)."""
        nonlocal error
        try:
            return call(*args)
        except OSError:
            raise
        except Exception as exc:
            error = exc
            return None

    try:
        system(estimator.reset, info["calibration"], seed)
        placeholder = Estimate(np.eye(4), Status.OK).to_action()  # keeps the recording pass alive
        while error is None:
            system(estimator.step, obs)
            if error is not None:
                break
            obs, _, terminated, truncated, _ = env.step(placeholder)
            if terminated or truncated:
                break
        if error is None:
            traj = system(estimator.final_trajectory)
    finally:
        run_info = dict(estimator.run_info)
        estimator.close()
    replay = TrajectoryReplay(traj, max_gap=estimator.spec.trajectory.max_gap, error=error)
    result = run_episode(env, replay, seed=seed, options=options)
    result.metrics["external"] = estimator.spec.name
    result.metrics["external_returncode"] = run_info.get("returncode")
    result.notes.append(f"external run: {run_info}")
    return dataclasses.replace(result, estimator=f"{type(estimator).__name__}:{estimator.spec.name}")


def _shipped(cls_name: str, name: str, doc: str) -> type[ExternalProcess]:
    def __init__(self, **kw: Any) -> None:
        ExternalProcess.__init__(self, name, **kw)

    def available() -> tuple[bool, str]:
        return ExternalProcess.available_for(name)

    return type(cls_name, (ExternalProcess,), {
        "__init__": __init__, "available": staticmethod(available), "__doc__": doc,
        "__module__": __name__})


OpenVinsRos = _shipped("OpenVinsRos", "openvins", "OpenVINS's ROS 1 serial node on an exported bag (estimator ``openvins_ros``), "
                       "spec specs/openvins.yaml.")
SchurVins = _shipped("SchurVins", "schurvins", "SchurVINS (ROS 1, bag played), spec specs/schurvins.yaml.")
AirSlam = _shipped("AirSlam", "airslam", "AirSLAM (ROS 1 launch on an EuRoC folder), spec specs/airslam.yaml.")
OrbSlam3Upstream = _shipped("OrbSlam3Upstream", "orbslam3_upstream",
                            "ORB-SLAM3's stereo_inertial_euroc binary, spec specs/orbslam3_upstream.yaml.")
