"""``vio-gym run ESTIMATOR ENV_OR_SEQUENCE``: play one episode and print its scores.

``--perturb SPEC`` perturbs the run (a YAML/JSON file, or an inline list in
:func:`vio_gym.wrappers.perturb`'s format); ``--video out.mp4`` records what the agent
saw, frame by frame, beside the top-down paths. ``--save DIR`` and ``--video`` replace
only files vio-gym wrote (``--save``: listed in DIR's manifest, unchanged; a lone video:
never) unless ``--overwrite``, checked before the run; a missing parent folder is made
only inside the current folder (:mod:`vio_gym.output_folder`).
"""

from __future__ import annotations

import argparse
from typing import Any

COMMAND = "run"
HELP = "run one estimator on one environment or sequence; print ATE, coverage and timing"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("estimator", help="estimator name (see: vio-gym list estimators)")
    parser.add_argument(
        "env", metavar="ENV_OR_SEQUENCE",
        help="environment id (vio_gym/SyntheticTunnel-v0) or sequence id (synthetic/tunnel, bag:PATH)",
    )
    parser.add_argument("--seed", type=int, default=0, help="episode and estimator seed (default 0)")
    parser.add_argument("--duration", type=float, default=None, help="play only this many seconds")
    parser.add_argument(
        "--config", "-c", action="append", default=[], metavar="KEY=VALUE",
        help="estimator config entry (VALUE parsed as YAML); repeatable",
    )
    parser.add_argument(
        "--option", "-o", action="append", default=[], metavar="KEY=VALUE",
        help="sequence option (e.g. seed=3, noise_free=true); repeatable",
    )
    parser.add_argument(
        "--perturb", "-p", default=None, metavar="SPEC",
        help="perturbation stack: a YAML/JSON file, or inline, e.g. "
             "'[{name: Occlusion, rate: 30 %%, dynamics: 5}]'",
    )
    parser.add_argument("--lost-timeout", type=float, default=None, help="failure rule: s without a pose (default 1)")
    parser.add_argument("--init-timeout", type=float, default=None, help="failure rule: s to initialise (default 10)")
    parser.add_argument("--silent-divergence", type=float, default=None, metavar="FRACTION",
                        help="flag an OK estimate whose error passes this fraction of the distance "
                             "travelled (default 0.3)")
    parser.add_argument("--fail-on-silent-divergence", action=argparse.BooleanOptionalAction, default=None,
                        help="count a silent divergence as a failure of the run (the default; "
                             "--no-fail-on-silent-divergence only flags it, the rule before issue 27)")
    parser.add_argument("--realtime", "--cpu-scale", dest="realtime", type=float, default=None, metavar="CPU_SCALE",
                        help="play at the sensor clock on a CPU this many times slower than this one: "
                             "frames arriving while the estimator is busy are missed (0: every frame, "
                             "costs recorded)")
    parser.add_argument("--realtime-policy", choices=("drop", "latest"), default=None,
                        help="a busy estimator's frames: drop (never seen, the default) or latest (the "
                             "newest one is delivered when it is free)")
    parser.add_argument("--replay-costs", default=None, metavar="RESULT.json",
                        help="replay the per-frame CPU costs and real-time settings of a result.json "
                             "(run --save): the same frames are missed")
    parser.add_argument("--video", default=None, metavar="OUT.mp4",
                        help="record the episode (what the agent saw, beside the paths) as MP4")
    add_gt_arguments(parser)
    parser.add_argument("--allow-import", action="store_true",
                        help="allow a config value that names code (fail_if, a build or spec that is not "
                             "vio-gym's own) or a file outside the current folder and vio-gym's cache")
    parser.add_argument("--save", default=None, metavar="DIR",
                        help="write result.json and the online/final trajectories (TUM) into DIR")
    parser.add_argument("--overwrite", action="store_true",
                        help="let --save and --video replace files vio-gym cannot prove it wrote")


def spec_argument(text: str) -> Any:
    """``--perturb``'s value: inline YAML/JSON (it starts with ``[`` or ``{``) or a file path."""
    from vio_gym.errors import PerturbationError
    from vio_gym.yaml_input import load_yaml

    stripped = text.strip()
    if stripped.startswith(("[", "{")):
        return load_yaml(stripped, error=PerturbationError, field="--perturb")
    return text


def run(args: argparse.Namespace) -> int:
    import json
    import math
    from pathlib import Path

    from vio_gym.env.factory import make_env
    from vio_gym.errors import VioGymError, check_number
    from vio_gym.estimators import make_estimator
    from vio_gym.run import run_episode
    from vio_gym.yaml_input import parse_key_values

    if args.seed < 0:
        raise VioGymError(f"must be >= 0 (a NumPy seed), got {args.seed}", field="--seed")
    check_number(args.duration, "--duration", low=0.0, low_open=True, optional=True)
    check_number(args.lost_timeout, "--lost-timeout", low=0.0, low_open=True, optional=True)
    check_number(args.init_timeout, "--init-timeout", low=0.0, low_open=True, optional=True)
    check_number(args.silent_divergence, "--silent-divergence", low=0.0, low_open=True, optional=True)
    assoc = gt_association_of(args)
    realtime = realtime_of(args)
    save_guard = None
    if args.save:
        from vio_gym.output_folder import OwnedOutput

        save_guard = OwnedOutput(args.save, command="run", option="--save", overwrite=args.overwrite)
        save_guard.check_folder()
        for name in SAVED_FILES:  # a file of the user's in the way fails before the run
            save_guard.check(name)
        Path(args.save).mkdir(parents=True, exist_ok=True)  # an unusable folder fails before the run
    if args.video:
        from vio_gym.env.video import check_video_path

        check_video_path(args.video, overwrite=args.overwrite)  # a bad name fails before the run
    env_kwargs: dict[str, Any] = {}
    if args.lost_timeout is not None:
        env_kwargs["lost_timeout"] = args.lost_timeout
    if args.init_timeout is not None:
        env_kwargs["init_timeout"] = args.init_timeout
    if args.silent_divergence is not None:
        env_kwargs["silent_divergence"] = args.silent_divergence
    if args.fail_on_silent_divergence is not None:
        env_kwargs["silent_divergence_fails"] = args.fail_on_silent_divergence
    if args.video:
        env_kwargs["render_mode"] = "rgb_array"
    spec = None if args.perturb is None else spec_argument(args.perturb)
    config = parse_key_values(args.config, field="--config")
    from vio_gym.trust import check_trusted

    check_trusted(args.estimator, config, allow_import=args.allow_import, field="--config")
    estimator = make_estimator(args.estimator, **config)
    env = make_env(args.env, sequence_options=parse_key_values(args.option, field="--option"),
                   duration=args.duration, **env_kwargs)
    finish_video = None
    try:
        if spec is not None:
            from vio_gym.errors import PerturbationError
            from vio_gym.wrappers import perturb

            try:
                env = perturb(env, spec)
            except PerturbationError as exc:
                if exc.file is None:  # an inline spec: say where it came from
                    raise PerturbationError(exc.message, file="--perturb", field=exc.field) from None
                raise
        if args.video:
            from vio_gym.env.video import record_episode_video

            env, finish_video = record_episode_video(env, args.video, overwrite=args.overwrite)
        result = run_episode(env, estimator, seed=args.seed, ground_truth=assoc, realtime=realtime)
    finally:
        env.close()
        if finish_video is not None:
            video = finish_video()
    m = result.metrics
    seq = result.sequence

    def mm(v: float | None) -> str:
        return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.4f} m"

    def pct(v: float | None) -> str:
        return "" if v is None or (isinstance(v, float) and math.isnan(v)) else f" ({v:.2f} % of path)"

    dropped = f", {m['frames_dropped']} dropped" if m["frames_dropped"] else ""
    print(f"sequence   {seq['id']}  ({m['frames']} frames answered{dropped}, mission "
          f"{m['mission_end'] - m['mission_start']:.2f} s)")
    print(f"estimator  {args.estimator} ({result.estimator})")
    stack = perturbation_lines(env)
    for i, line in enumerate(stack):
        print(f"{'perturbed' if i == 0 else '':<10} {line}")
    if result.failed:
        f = result.failure
        print(f"outcome    FAILED: {f.reason} at t={f.time:.3f} s - {f.detail}")
    else:
        print(f"outcome    ok ({result.record.end})")
    sd = result.record.silent_divergence
    if sd is not None:
        print(f"diverged   SILENTLY at t={sd.time:.3f} s: error {sd.error:.3g} m after {sd.travelled:.3g} m "
              "travelled while reporting OK")
    print(f"ATE        {mm(m['ate_rmse'])}{pct(m['ate_pct_path'])} online, "
          f"{mm(m['final_ate_rmse'])}{pct(m['final_ate_pct_path'])} final ({m['final_source']})"
          + (f" over {m['final_poses']} poses, {100 * m['final_span_coverage']:.0f} % of the path "
             f"(penalised for the rest: {mm(m['final_penalised_rmse'])})" if m.get("final_partial") else ""))
    print(f"path       {m['path_length']:.2f} m measured" if math.isfinite(m["path_length"]) else "path       n/a")
    how = (f"interpolated at the estimate's stamps (gaps up to {m['gt_max_gap']:g} s)" if m["gt_interpolated"]
           else f"nearest stamp within {m['gt_max_diff']:g} s")
    print(f"truth      {how}")
    print(f"coverage   {m['coverage']:.3f}")
    print(f"penalised  {mm(m['penalised_rmse'])}")
    rt = m["realtime_factor"]
    print(f"timing     {1e3 * m['agent_time_mean']:.2f} ms/frame mean, {1e3 * m['agent_time_max']:.2f} ms max, "
          f"{rt:.1f}x real time; episode {result.wall_time:.2f} s wall")
    if "cpu_scale" in m:
        print(f"realtime   cpu_scale {m['cpu_scale']:g}, {m['realtime_policy']}: {m['frames_missed']} frames missed "
              f"({100 * m['missed_fraction']:.1f} %), {1e3 * m['cost_mean']:.2f} ms CPU/frame mean, latency "
              f"{1e3 * m['latency_mean']:.1f} ms mean" + (" (replayed costs)" if result.record.realtime.get("replay")
                                                          else ""))
    for e in getattr(result, "events", None) or []:
        print(f"event      {_event_line(e)}")
    for note in result.notes:
        print(f"note       {note}")
    if result.exception:
        print("exception  " + result.exception.strip().splitlines()[-1])
    if finish_video is not None:
        print(f"video      {video} ({result.metrics['frames'] + 1} frames: reset and every answer)")
    if save_guard is not None:
        from vio_gym.atomic import atomic_write

        out = Path(args.save)
        saved = result.to_dict()
        saved["perturbations"] = _spec_of(env)
        with save_guard:  # each file checked again as it replaces one, and listed in the manifest
            atomic_write(out / "result.json", json.dumps(saved, indent=1))
            result.online.to_tum(out / "online.tum")
            if result.final is not None:
                result.final.to_tum(out / "final.tum")
        print(f"saved      {out}")
    return 0


#: What ``--save DIR`` writes into DIR (besides vio-gym's manifest).
SAVED_FILES = ("result.json", "online.tum", "final.tum")


def _spec_of(env: Any) -> list[dict[str, Any]]:
    from vio_gym.wrappers import perturbation_spec

    return perturbation_spec(env)


def perturbation_lines(env: Any) -> list[str]:
    """One line per perturbation of ``env``, innermost first: ``[i] Name arg=value ...``."""
    return [
        f"[{i}] {e['name']} " + " ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                                         for k, v in e.items() if k != "name")
        for i, e in enumerate(_spec_of(env))
    ]


def realtime_of(args: argparse.Namespace) -> Any:
    """The :class:`~vio_gym.run.realtime.RealTime` of ``--realtime``, ``--realtime-policy`` and
    ``--replay-costs`` (None: no real-time playback); a bad value names its option."""
    import json
    from dataclasses import replace
    from pathlib import Path

    from vio_gym.errors import VioGymError
    from vio_gym.run.realtime import RealTime

    if args.replay_costs is not None:
        path = Path(args.replay_costs)
        try:
            data = json.loads(path.read_text())
            rt = RealTime.replay(data)
        except (OSError, ValueError) as exc:
            raise VioGymError(f"cannot read: {exc}", file=str(path), field="--replay-costs") from None
        except VioGymError as exc:
            raise VioGymError(exc.message, file=str(path), field=exc.field) from None
        try:
            if args.realtime is not None:
                rt = replace(rt, cpu_scale=args.realtime)
            if args.realtime_policy is not None:
                rt = replace(rt, policy=args.realtime_policy)
        except VioGymError as exc:
            raise VioGymError(exc.message, field="--realtime") from None
        return rt
    if args.realtime is None:
        if args.realtime_policy is not None:
            raise VioGymError("needs --realtime CPU_SCALE", field="--realtime-policy")
        return None
    try:
        return RealTime(cpu_scale=args.realtime, policy=args.realtime_policy or "drop")
    except VioGymError as exc:
        raise VioGymError(exc.message, field="--realtime") from None


def add_gt_arguments(parser: argparse.ArgumentParser) -> None:
    """``--gt-association``, ``--gt-max-gap``, ``--gt-max-diff`` (shared by run and search)."""
    parser.add_argument("--gt-association", choices=("auto", "nearest", "interpolate"), default="auto",
                        help="pairing of ground truth and estimate: auto (default) interpolates ground "
                        "truth that has no sample at every frame (CERBERUS: LiDAR times), nearest "
                        "pairs by stamp within --gt-max-diff, interpolate always interpolates")
    parser.add_argument("--gt-max-gap", type=float, default=None, metavar="S",
                        help="interpolation never bridges ground-truth gaps longer than this (default 1 s)")
    parser.add_argument("--gt-max-diff", type=float, default=None, metavar="S",
                        help="largest stamp difference of a nearest-stamp pair (default 0.01 s)")


_GT_OPTIONS = {"mode": "--gt-association", "max_gap": "--gt-max-gap", "max_diff": "--gt-max-diff"}


def gt_association_of(args: argparse.Namespace):
    """The :class:`~vio_gym.metrics.GroundTruthAssociation` of the ``--gt-*`` options; a bad
    value raises :class:`~vio_gym.errors.VioGymError` naming the option."""
    from vio_gym.errors import VioGymError
    from vio_gym.metrics import GroundTruthAssociation

    fields = {"mode": args.gt_association}
    for key in ("max_gap", "max_diff"):
        if getattr(args, f"gt_{key}") is not None:
            fields[key] = getattr(args, f"gt_{key}")
    try:
        return GroundTruthAssociation(**fields)
    except VioGymError as exc:
        key = (exc.field or "").rsplit(".", 1)[-1]
        raise VioGymError(exc.message, field=_GT_OPTIONS.get(key, exc.field)) from None


def _event_line(e: dict) -> str:
    """One scored event of the run (:mod:`vio_gym.metrics.events`) as a summary line."""
    from vio_gym.metrics.events import event_label

    def num(key: str, fmt: str, unit: str = "s") -> str:
        v = e.get(key)
        return "n/a" if v is None else f"{format(float(v), fmt)} {unit}"

    out = e.get("outcome") or "not scored"
    if out == "recovered":
        out += f" after {num('recovery_time', '.2f')}"
    elif out == "failed":
        out += f" {num('failure_after', '.2f')} after onset ({e.get('failure_reason')})"
    return (f"{event_label(e)}: {out}; error growth {num('growth_2s', '.4f', 'm')} after 2 s, "
            f"{num('growth_5s', '.4f', 'm')} after 5 s; {e.get('reinitialisations', 0)} re-initialisations")
