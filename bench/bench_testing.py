"""What property-based testing of an estimator costs (the numbers of ``docs/testing.md``).

1. One run: CPU time of one ``assert_tracks`` episode per estimator on the synthetic tunnel
   (frames from the warm frame cache), against the bare environment stepped with
   ground-truth actions in the same process (the harness's floor).
2. One property test with a known boundary: ``ScriptedReplay`` loses track past a 0.7 deg
   extrinsic rotation error; hypothesis draws stacks of a rotation error (up to 2 deg) and
   an accelerometer bias (up to 0.3 m/s^2, which the estimator ignores) and shrinks the
   first failure. Counted: episodes run (run-cache misses), repeats served from the cache,
   CPU time, and where shrinking stopped.
3. The same property on ``msckf`` (the ``examples/test_my_estimator.py`` claim: 0.8 deg and
   0.2 m/s^2 on 10 s), where every example is a real run.

CPU time of this process (``time.process_time``): the machine is shared, so wall time
measures the queue. Run: ``.venv/bin/python bench/bench_testing.py [--examples 20] [--msckf-examples 10] [--dry-run]``
"""

from __future__ import annotations

import argparse
import os
import time

from sections import bench_arguments, publish

CLOCK = time.process_time
SCRIPTED = "vio_gym.testing.scripted:ScriptedReplay"
QUIET = {"imu_noise": False, "imu_bias": False}


def warm(duration: float) -> None:
    from vio_gym.data import open_sequence

    seq = open_sequence("synthetic/tunnel", duration=duration)
    for i in range(len(seq.frame_times)):
        seq.images(i)
    seq.close()


def bare_episode(duration: float, repeats: int = 2) -> float:
    """CPU of stepping the environment alone (reset, one step per frame, scoring) with the
    true poses as answers, computed beforehand: the harness's share of any episode."""
    from vio_gym.env.factory import make_env
    from vio_gym.wrappers.testing import truth_action

    env = make_env("synthetic/tunnel", duration=duration)
    actions = [truth_action(env, t) for t in env.unwrapped.frame_times]
    best = float("inf")
    for _ in range(repeats):
        t0 = CLOCK()
        env.reset(seed=0)
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
        best = min(best, CLOCK() - t0)
    env.close()
    return best


def one_run(estimator: str, duration: float, config: dict | None = None, options: dict | None = None) -> float:
    from vio_gym.testing import assert_tracks

    t0 = CLOCK()
    assert_tracks(estimator, "synthetic/tunnel", [], max_rmse=None, min_coverage=None, allow_failure=True,
                  estimator_config=config or {}, sequence_options={"duration": duration, **(options or {})},
                  cache=False)
    return CLOCK() - t0


def property_test(estimator: str, config: dict, options: dict, max_angle: float, max_bias: float,
                  max_rmse: float, examples: int) -> dict:
    """Run one hypothesis property test; what it cost and what it found."""
    from hypothesis import given

    from vio_gym.search import RunCache
    from vio_gym.testing import TrackingError, assert_tracks, estimator_settings
    from vio_gym.testing import strategies as vst

    cache = RunCache()
    found: list = []

    @estimator_settings(max_examples=examples, derandomize=True, database=None)
    @given(stack=vst.perturbations(vst.extrinsic_rotation(max_angle=max_angle),
                                   vst.imu_bias("accel", max_magnitude=max_bias)))
    def prop(stack):
        assert_tracks(estimator, "synthetic/tunnel", stack, max_rmse=max_rmse, estimator_config=config,
                      sequence_options=options, cache=cache)

    t0 = CLOCK()
    try:
        prop()
    except TrackingError as err:
        found.append(err.trial.perturbations)
    return {"cpu": CLOCK() - t0, "episodes": cache.misses, "cache_hits": cache.hits,
            "found": found[0] if found else None}


def describe(stack) -> str:
    if stack is None:
        return "none (the property held)"
    return ", ".join(f"{e['name']} " + " ".join(f"{k}={v}" for k, v in e.items()
                                                if k not in ("name", "mode", "axis")) for e in stack)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--examples", type=int, default=30, help="hypothesis examples, scripted property")
    ap.add_argument("--msckf-examples", type=int, default=10, help="hypothesis examples, msckf property")
    bench_arguments(ap)
    args = ap.parse_args()
    load0 = os.getloadavg()

    warm(10.0)
    warm(2.0)
    rows = []
    bare = bare_episode(10.0)
    rows.append(("bare environment (precomputed true poses as answers)", bare))
    for name, config, opts in (("gt_replay", {}, {}), (SCRIPTED, {"max_rotation_deg": 0.7}, QUIET),
                               ("msckf", {}, {}), ("sliding_window", {}, {})):
        one_run(name, 2.0, config, opts)  # imports, first-call setup
        rows.append((name.rsplit(":", 1)[-1], one_run(name, 10.0, config, opts)))
    scripted = property_test(SCRIPTED, {"max_rotation_deg": 0.7}, {"duration": 2.0, **QUIET}, 2.0, 0.3,
                             0.05, args.examples)
    msckf = property_test("msckf", {}, {"duration": 10.0}, 0.8, 0.2, 0.3, args.msckf_examples)
    load1 = os.getloadavg()

    lines = [
        "## Testing: what a property test costs (`bench/bench_testing.py`)",
        "",
        f"CPU seconds of this process; load average {load0[0]:.1f} at the start, {load1[0]:.1f} at the end.",
        "",
        "One episode of 10 s of the synthetic tunnel (201 frames, 720x540 stereo, warm frame cache):",
        "",
        "An episode through `assert_tracks` also scores the run (ATE, penalised RMSE, coverage) and "
        "builds the estimator.",
        "",
        "| run | CPU s | × bare environment |",
        "|---|---:|---:|",
    ]
    lines += [f"| {label} | {cpu:.2f} | {cpu / bare:.1f} |" for label, cpu in rows]
    lines += [
        "",
        "Property tests (derandomised, hypothesis's own database off; an *episode* is a run that "
        "was executed, a *cache hit* a repeat that shrinking or the final replay asked for):",
        "",
        "| property | examples | episodes run | cache hits | CPU s | shrunk counterexample |",
        "|---|---:|---:|---:|---:|---|",
        f"| ScriptedReplay (loses track past 0.7 deg), 2 s, rotation <= 2 deg + bias <= 0.3 m/s^2 | "
        f"{args.examples} | {scripted['episodes']} | {scripted['cache_hits']} | {scripted['cpu']:.1f} | "
        f"{describe(scripted['found'])} |",
        f"| msckf, 10 s, rotation <= 0.8 deg + bias <= 0.2 m/s^2, ATE <= 0.3 m | {args.msckf_examples} | "
        f"{msckf['episodes']} | {msckf['cache_hits']} | {msckf['cpu']:.1f} | {describe(msckf['found'])} |",
    ]
    text = "\n".join(lines) + "\n"
    publish("testing", text, args, script=__file__, estimators=["gt_replay", "msckf", "sliding_window"])


if __name__ == "__main__":
    main()
