"""The occluder: how it compares with the scene, what it costs, and the paper's occlusion
grid measured with real systems beside the paper's envelopes.

Three parts, each writing its own section of ``bench/RESULTS.md``:

``realism``  (section ``occlusion-realism``)
    On the synthetic tunnel (20 s, seed 0) at p in {3.35, 10, 30, 60, 90} %, for the cut-out
    (``textured``, the paper's masks), the ``rendered`` actor and the frame-``matched`` one:
    the share of FAST corners (ORB-SLAM3's detection stage, vio_gym's thresholds 12 / 5)
    on the occluder over its area share p, averaged over frames 0, 40, 80, 120; the
    occluder's mean grey level and relative contrast (std / mean) over those of the scene
    at its depth (+-20 %) in the clean frame, and its saturated share. On the real EuRoC
    frames (``../shared/data``, when present) the matched style at 10 / 30 / 60 %. CPU per
    stereo frame of drawing the occluder, against stepping the unwrapped environment
    (the baseline, measured in the same run). The rendered actor drawn from its key views
    against the same actor cast exactly in every frame (``Occlusion.exact_actor``), on the
    same frames: every realism number of both, the outlines' IoU, the grey levels' difference,
    and the CPU per frame over a whole 20-s run (key views rendered as first needed).
``cost``  (section ``occlusion-cost``)
    CPU per stereo frame of drawing each occluder (``time.process_time`` over 30
    consecutive frames, OpenCV on one thread, frames cached first), per style and p, with
    the rendered actor's distance, and -- the "d meaningful, never aliases" rule -- per
    cut-out style and p in {30, 60, 90} % the share of camera 0's pixels that change from
    frame to frame at d in {0, 0.5, 5, 20} (on a flat grey image, so only the occluder
    changes) and the dominant period (frames) of the outline's sway at d = 20.
``mechanism``  (section ``occlusion-mechanism``)
    For each estimator and a few cells, one run with per-frame instrumentation: where the
    features go. FAST corners on the occluder (share of all); the shared stereo front end
    (``adapters/frontend``, what ``msckf`` and ``sliding_window`` track): share of its tracks
    on the occluder; ``msckf``'s chi-square outlier ratio (features rejected / used +
    rejected); ``sliding_window``'s inlier landmarks per frame; ORB-SLAM3's tracked inlier
    map points per frame and their share on the occluder (when its adapter reports them).
``grid RESULTS``  (section ``occlusion-grid``)
    The sweep of ``scenarios/occlusion_tunnel.yaml`` (``vio-gym sweep ... --out RESULTS``),
    read from its result store: per estimator, final ATE and penalised RMSE per cell, the
    envelopes (largest error, first failing rate per d), beside the paper's reported ones.

    python bench/bench_occlusion.py          # all three (make bench): realism, grid --run, mechanism
    python bench/bench_occlusion.py realism
    python bench/bench_occlusion.py cost
    python bench/bench_occlusion.py mechanism [--estimators orbslam3 msckf sliding_window openvins]
    python bench/bench_occlusion.py grid [results/occlusion_tunnel] [--run] [--estimators ...]

``grid --run`` runs (or resumes) the sweep itself, for the listed estimators that are
available (``openvins`` once built: ``vio-gym build openvins --source ...``); adding or
dropping a system is the ``--estimators`` list. Runs already in the store are not run
again: after an estimator's ``version`` changes, delete its runs from the store first.

CPU time of this process (``time.process_time``); the machine is shared, so wall time
measures the queue.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import time
from pathlib import Path

import numpy as np
from sections import ROOT, write_section

CLOCK = time.process_time
RATES = (0.0335, 0.1, 0.3, 0.6, 0.9)
FRAMES = (0, 40, 80, 120)
SHARED = ROOT.parent / "shared" / "data"
#: The paper's reported envelopes (Sec. V-C, Fig. "occlusion x dynamics", CERBERUS).
PAPER = {
    "openvins": "diverges from 30 % occlusion: ATE RMSE peaks at 5.54 m",
    "orbslam3": "0.04-0.15 m even at 90 % occlusion and d = 20",
    "airslam": "stable at 30 %; 2.80 m at >= 80 % and d = 20",
}


def tunnel_env(**occlusion):
    from vio_gym.env import VioEnv
    from vio_gym.wrappers import Occlusion

    return Occlusion(VioEnv("synthetic/tunnel", sequence_options={"duration": 20.0}), **occlusion)


def frame_of(env, k: int) -> tuple[dict, dict]:
    """(clean images, occluded images) of frame ``k``; the mask is ``env.occluder_mask``."""
    cam0, cam1 = env.unwrapped.sequence.images(k)
    clean = {"cam0": np.asarray(cam0), "cam1": np.asarray(cam1)}
    return clean, env.draw(k, clean)


def _fmt(x: float, nd: int = 2) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


# -- realism ----------------------------------------------------------------------------------
def realism_row(style: str, rate: float) -> dict:
    """The realism numbers of one style and rate (and, for ``rendered``, the same numbers of
    the actor cast exactly in every frame -- what the key views replaced -- on the same
    frames, with how much its pixels differ, and the cost over a whole run)."""
    env = tunnel_env(rate=rate, dynamics=1.0, style=style)
    t0 = CLOCK()
    env.reset(seed=0)
    setup = CLOCK() - t0
    row = {"style": style, "rate": rate, "distance": env.distance if style != "textured" else env.depth,
           "setup_s": setup, **_realism(env, style, "after")}
    if style == "rendered":  # the exact caster in every frame, on the same frames
        after = row.pop("layers")
        env.exact_actor = True
        try:
            before = _realism(env, style, "before")
        finally:
            env.exact_actor = False
        row.update({f"{k}_before": v for k, v in before.items() if k != "layers"})
        row.update(_compare(after, before["layers"]))
        row.update(run_cost(rate))
    row.pop("layers", None)
    return row


#: Frames of the run :func:`run_cost` draws (20 s at 20 Hz).
RUN_FRAMES = 400


def run_cost(rate: float, frames: int = RUN_FRAMES) -> dict:
    """CPU of drawing the rendered actor in every frame of a 20-s run (d = 1, from reset,
    the key views rendered as the frames first need them): mean and median per stereo frame
    (ms), the key views rendered, and their memory (MB). The key views start from a fresh
    store (none read back: see :func:`paper_run_cost` for runs that read them)."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="vio_gym_keys_") as tmp, cache_folder(Path(tmp) / "cache"):
        return _run_cost(rate, frames)


def _run_cost(rate: float, frames: int) -> dict:
    env = tunnel_env(rate=rate, dynamics=1.0, style="rendered")
    run = _whole_run(env, frames)
    mb = sum(a.nbytes for key in env._sprites._keys.values() for a in (key.signal, key.t, key.code, key.t_hi))
    return {"run_ms": run["mean"], "run_median_ms": run["median"], "keys": run["rendered"], "key_mb": mb / 1e6}


def _realism(env, style: str, which: str) -> dict:
    from vio_gym.wrappers.occluder_actor import camera_view
    from vio_gym.wrappers.realism import ORB_SLAM3_FAST, appearance, corner_share

    seq = env.unwrapped.sequence
    shares, bright, contrast, sat, covered, cost, layers = [], [], [], [], [], [], []
    for k in FRAMES:
        clean, _ = frame_of(env, k)  # (and the key views of frame k rendered, for sprites)
        t0 = CLOCK()
        out = env.draw(k, clean)
        cost.append(CLOCK() - t0)
        if style != "textured":
            layers.append([(h.index.copy(), v.copy()) for h, v in env.layers])
        mask = env.occluder_mask(0)
        share, _ = corner_share(out["cam0"], mask, **ORB_SLAM3_FAST)
        shares.append(share / mask.mean())
        covered.append(mask.mean())
        occ = appearance(out["cam0"], mask)
        sat.append(occ.saturated)
        if style != "textured":
            hits = env.layers[0][0]
            z = float(np.median(hits.t * camera_view(seq.calibration.cameras[0]).rays.reshape(3, -1)[2, hits.index]))
        else:
            z = env.depth
        band = (np.abs(seq.depth(k, 0) - z) < 0.2 * z) & ~mask
        if band.mean() > 0.01:
            scene = appearance(clean["cam0"], band)
            bright.append(occ.mean / scene.mean)
            contrast.append((occ.std / occ.mean) / (scene.std / scene.mean))
    return {"share_over_p": float(np.mean(shares)),
            "share_range": (float(np.min(shares)), float(np.max(shares))), "covered": float(np.mean(covered)),
            "brightness": float(np.mean(bright)) if bright else math.nan,
            "contrast": float(np.mean(contrast)) if contrast else math.nan,
            "saturated": float(np.mean(sat)), "draw_ms": 1000.0 * float(np.median(cost)), "layers": layers}


def _compare(after: list, before: list, width: int = 720, height: int = 540) -> dict:
    """How two renderings of the same frames differ: whether every frame's outline is the
    same pixel for pixel in both cameras (``same_outline``), how many pixels (summed over
    frames and cameras) one drew and the other did not (``outline_px``), and the mean and
    largest grey-level difference where the outline is the same (elsewhere the sensor noise,
    drawn in pixel order, is shifted past a differing pixel: a difference of noise, not of look);
    ``outline_border_px``: how many of the differing pixels lie in the image's first or last
    row or column."""
    same, xor, border, diffs = True, 0, 0, []
    for frame_a, frame_b in zip(after, before, strict=True):
        for (ia, va), (ib, vb) in zip(frame_a, frame_b, strict=True):
            if np.array_equal(ia, ib):
                diffs.append(np.abs(va.astype(np.int16) - vb.astype(np.int16)))
            else:
                same = False
                differ = np.setxor1d(ia, ib)
                xor += differ.size
                row, col = differ // width, differ % width
                border += int(np.count_nonzero((row == 0) | (row == height - 1) | (col == 0) | (col == width - 1)))
    d = np.concatenate(diffs) if diffs else np.zeros(0, np.int16)
    ious, pos = [], []
    for frame_a, frame_b in zip(after, before, strict=True):
        for (ia, va), (ib, vb) in zip(frame_a, frame_b, strict=True):
            both, a_at, b_at = np.intersect1d(ia, ib, assume_unique=True, return_indices=True)
            ious.append(both.size / max(np.union1d(ia, ib).size, 1))
            pos.append(np.abs(va[a_at].astype(np.int16) - vb[b_at].astype(np.int16)))
    p = np.concatenate(pos) if pos else np.zeros(0, np.int16)
    return {"iou_min": float(min(ious)) if ious else 1.0, "iou_mean": float(np.mean(ious)) if ious else 1.0,
            "grey_pos_mean": float(p.mean()) if p.size else 0.0,
            "same_outline": bool(same), "outline_px": xor, "outline_border_px": border,
            "grey_mean": float(d.mean()) if d.size else 0.0, "grey_max": int(d.max()) if d.size else 0,
            "bit_identical": bool(same) and (not d.size or int(d.max()) == 0)}


def baseline_step_ms(steps: int = 60) -> float:
    """CPU per step of the unwrapped environment answered with true poses (frames cached)."""
    from vio_gym.env import VioEnv
    from vio_gym.wrappers.testing import truth_action

    env = VioEnv("synthetic/tunnel", sequence_options={"duration": 20.0})
    actions = [truth_action(env, t) for t in env.frame_times[:steps]]
    env.reset(seed=0)
    for a in actions[:-1]:  # warm the frame cache
        env.step(a)
    best = math.inf
    for _ in range(3):
        env.reset(seed=0)
        t0 = CLOCK()
        for a in actions[:-1]:
            env.step(a)
        best = min(best, (CLOCK() - t0) / (len(actions) - 1))
    return 1000.0 * best


def euroc_rows() -> list[dict]:
    from vio_gym.env import VioEnv
    from vio_gym.wrappers import Occlusion
    from vio_gym.wrappers.occluder_actor import local_contrast
    from vio_gym.wrappers.realism import appearance, corner_share

    root = SHARED / "euroc_v1_01_micro"
    if not root.is_dir():
        return []
    rows = []
    for rate in (0.1, 0.3, 0.6):
        env = Occlusion(VioEnv(f"euroc:{root}"), rate=rate, dynamics=1.0)
        env.reset(seed=0)
        seq = env.unwrapped.sequence
        shares, dm, dc = [], [], []
        for k in (0, 30, 60, 90):
            cam0, cam1 = seq.images(k)
            clean = {"cam0": np.asarray(cam0), "cam1": np.asarray(cam1)}
            out = env.draw(k, clean)
            mask = env.occluder_mask(0)
            shares.append(corner_share(out["cam0"], mask)[0] / mask.mean())
            dm.append(appearance(out["cam0"], mask).mean - appearance(clean["cam0"], mask).mean)
            dc.append(local_contrast(out["cam0"], mask) / local_contrast(clean["cam0"], mask))
        rows.append({"rate": rate, "share_over_p": float(np.mean(shares)), "mean_diff": float(np.mean(dm)),
                     "contrast_ratio": float(np.mean(dc)), "distance": env.distance, "drawn": env.drawn})
    return rows


def realism(args) -> str:
    from threadpoolctl import threadpool_limits

    from vio_gym.wrappers.occluder_actor import ACTOR_VERSION

    with threadpool_limits(limits=1, user_api="blas"):  # as a sweep runs (vio_gym/sweep/isolation.py)
        base = baseline_step_ms()
        rows = [realism_row(style, rate) for style in ("textured", "rendered", "matched") for rate in RATES]
    eu = euroc_rows()
    load = os.getloadavg()
    lines = [
        "## Occluder realism (`bench/bench_occlusion.py realism`)", "",
        "Synthetic tunnel, 20 s, seed 0, d = 1; frames 0, 40, 80, 120. *Corner share* = share of",
        "the FAST corners of ORB-SLAM3's detection stage (pyramid of 8 levels x 1.2, cells of 30 px,",
        "thresholds 12 / 5 as vio_gym configures it; before its quadtree keeps a subset) that lie on",
        "the occluder, over its area share p: 1 is as feature-rich as the scene it hides. *Brightness*",
        "and *relative contrast* (std / mean) are the occluder's over those of the scene at its depth",
        "(+-20 %) in the clean frame (walls and floor at the image's edges; n/a where the scene has",
        "no surface at that depth). *Draw* = CPU to draw the occluder into one stereo pair (median;",
        "BLAS on one thread, as a sweep runs; for the rendered actor with the key views that frame",
        "uses already in memory, the run's cost below); *before*: the rendered actor cast exactly in",
        "every frame (`Occlusion.exact_actor`, what the key views replaced) on the same frames.",
        "",
        "| style | p | covered | distance | corner share / p (range) | brightness | rel. contrast | saturated | draw "
        "| draw before |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['style']} | {100 * r['rate']:g} % | {100 * r['covered']:.1f} % | {r['distance']:.2f} m | "
            f"**{r['share_over_p']:.2f}** ({r['share_range'][0]:.2f}-{r['share_range'][1]:.2f}) | "
            f"{_fmt(r['brightness'])} | {_fmt(r['contrast'])} | {100 * r['saturated']:.1f} % | "
            f"{r['draw_ms']:.1f} ms | {_fmt(r.get('draw_ms_before', math.nan), 1) + ' ms' if 'draw_ms_before' in r else '—'} |")
    ren_rows = [r for r in rows if r["style"] == "rendered"]
    lines += ["", f"Baseline, measured in the same run: one step of the unwrapped environment (frames "
              f"cached, true poses as answers) {base:.2f} ms of CPU; drawing the rendered occluder costs "
              + ", ".join(f"{r['run_ms'] / base:.0f}x" for r in ren_rows)
              + f" that at p = {', '.join(f'{100 * x:g}' for x in RATES)} % (per frame over a run, key views "
              f"included). Load average at the end {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} on "
              f"{os.cpu_count()} cores.", ""]
    cut = {r["rate"]: r["share_over_p"] for r in rows if r["style"] == "textured"}
    ren = {r["rate"]: r["share_over_p"] for r in rows if r["style"] == "rendered"}
    lines += ["The rendered actor before (cast exactly in every frame) and after (drawn from key views, "
              "`ActorSprites` in `vio_gym/wrappers/occluder_actor.py`; actor version "
              f"{ACTOR_VERSION}), on the same frames: every realism number of both, and how their pixels "
              "differ (*IoU*: the pixels both drew over those either drew, per camera and frame, smallest "
              "/ mean; *grey*: mean absolute difference of grey levels where both drew, sensor noise "
              "included -- each draws its own); *run*: CPU per stereo frame over all 400 frames of a "
              "20-s run from reset (mean / median), the key views rendered as frames first need them "
              "(*keys*: how many, both cameras, and their memory):", "",
              "| p | corner share / p | brightness | rel. contrast | saturated | covered | IoU | grey "
              "| draw | run (mean / median) | keys |",
              "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]

    def arrow(r: dict, key: str, fmt) -> str:
        return f"{fmt(r[key + '_before'])} -> {fmt(r[key])}"

    for r in ren_rows:
        lines.append(
            f"| {100 * r['rate']:g} % | {arrow(r, 'share_over_p', lambda x: f'{x:.2f}')} | "
            f"{arrow(r, 'brightness', _fmt)} | {arrow(r, 'contrast', _fmt)} | "
            f"{arrow(r, 'saturated', lambda x: f'{100 * x:.1f} %')} | {arrow(r, 'covered', lambda x: f'{100 * x:.2f} %')} | "
            f"{r['iou_min']:.3f} / {r['iou_mean']:.3f} | {r['grey_pos_mean']:.1f} | "
            f"{arrow(r, 'draw_ms', lambda x: f'{x:.1f} ms')} | {r['run_ms']:.1f} / {r['run_median_ms']:.1f} ms | "
            f"{r['keys']} ({r['key_mb']:.0f} MB) |")
    upto = [r for r in ren_rows if r["rate"] <= 0.6]

    def moved(key: str) -> float:
        vals = [abs(r[key] - r[key + "_before"]) for r in upto if math.isfinite(r[key]) and math.isfinite(r[key + "_before"])]
        return max(vals) if vals else 0.0

    met = [r for r in ren_rows if r["draw_ms"] <= 5.0]
    draws = ", ".join(f"{r['draw_ms']:.1f}" for r in ren_rows)
    rates = ", ".join(f"{100 * r['rate']:g}" for r in ren_rows)
    met_at = ", ".join(f"{100 * r['rate']:g} %" for r in met)
    lines += ["", f"Up to 60 % every realism number moves by at most {moved('share_over_p'):.2f} in corner share / p, "
              f"{moved('brightness'):.2f} in brightness, {moved('contrast'):.2f} in relative contrast, "
              f"{100 * moved('saturated'):.1f} points of saturated share and {100 * moved('covered'):.2f} points of "
              f"coverage; the outlines agree to an IoU of {min(r['iou_min'] for r in upto):.3f} at worst (a swinging "
              "foot sits where the key view's phase, within 1/64 of a stride, puts it; the warp alone, against the "
              "exact cast at the key's phase, is within a pixel: `tests/test_occluder_sprites.py`). At 90 % the key "
              "views cover more than the exact caster: at 0.28 m the caster's per-primitive pixel boxes cut the "
              "loader's counterweight along the image's lower edge (its rays there do hit it, checked by "
              "intersecting every primitive), while the key views, cast in a camera widened by 32 px, draw it; "
              "corner share, saturated share and coverage move with it there.", "",
              f"Draw (median, key views in memory): {draws} ms at p = {rates} %: the 5 ms target "
              + ("met at every p." if len(met) == len(ren_rows) else
                 f"met at {met_at}, not at the others." if met else "not met at any p under this load.")
              + " Over a run the key views add their rendering (30-60 ms per key view and stereo pair, each "
              "rendered once) in the first run of an actor at a p: in the 20-s runs above, from a fresh store, "
              "that is most of the mean. Every later run of that p, at any d and with any estimator, reads them "
              "back from the store (the frame cache's `actor_keys` entries): whole paper runs of both kinds are in "
              "section `occlusion-cost`. Where a frame's time goes (line profile of 200 frames at 60 %, key views "
              "in memory): the depth test against the drift 42 % (the drift cast at one pixel in 64 near the actor, "
              "then exactly from each pixel's ray where it comes near: the feet on the floor; the casts are half "
              "of it), the sensor on the pixel box 21 %, the warp's map 16 %, the nearest-pixel lookup 12 %, the "
              "rest (the followed frame, the key's box, two noise streams) 9 %: a dozen NumPy / OpenCV passes over "
              "the actor's pixel box.", ""]
    lines += [
        f"The cut-out takes {cut[0.1]:.1f}x / {cut[0.3]:.1f}x / {cut[0.6]:.1f}x its area share of the corners at "
        f"10 / 30 / 60 % (bright random blocks at 2 m in a dim drift); the rendered actor "
        f"{ren[0.1]:.2f}x / {ren[0.3]:.2f}x / {ren[0.6]:.2f}x. The rendered actor is brighter than the walls "
        "and floor at its depth because it faces the headlamp on its beam axis while they are seen "
        "40-50 deg off-axis at grazing incidence and vignetted (same lamp, fall-off and sensor); its "
        "relative contrast is the scene's within the factor shown. Its materials are drawn with the "
        "rock's albedo statistics. At 90 % the loader's back is 0.3 m from the lens, in the lamp's hot "
        "spot, and saturates.", ""]
    if eu:
        lines += ["Matched style on the real EuRoC frames (`../shared/data/euroc_v1_01_micro`, frames 0, 30, 60, "
                  "90):", "",
                  "| p | distance | corner share / p | mean - covered mean | fine contrast / covered |",
                  "|---:|---:|---:|---:|---:|"]
        for r in eu:
            lines.append(f"| {100 * r['rate']:g} % | {r['distance']:.2f} m | **{r['share_over_p']:.2f}** | "
                         f"{r['mean_diff']:+.2f} | {r['contrast_ratio']:.3f} |")
        lines += ["", "At 10 % the person covers V1_01's nearly textureless white wall and window: its outline "
                  "and limbs carry most of its corners.", ""]
    return "\n".join(lines)


# -- cost and dynamics ------------------------------------------------------------------------
COST_FRAMES = 30


def draw_cost(style: str, rate: float, frames: int = COST_FRAMES) -> dict:
    """CPU (ms) per stereo frame of drawing the occluder, over ``frames`` consecutive
    frames from frame 10 (the clean frames rendered and cached first), d = 1."""
    env = tunnel_env(rate=rate, dynamics=1.0, style=style)
    env.reset(seed=0)
    clean = [frame_of(env, k)[0] for k in range(10, 10 + frames)]
    env.draw(9, clean[0])  # warm: materials, rays
    t0 = CLOCK()
    for i, c in enumerate(clean):
        env.draw(10 + i, c)
    ms = 1000.0 * (CLOCK() - t0) / frames
    return {"style": style, "rate": rate, "ms": ms,
            "distance": env.distance if env.distance is not None else env.depth}


@contextlib.contextmanager
def renderer(which: str):
    """The rendered actor drawn by the renderer now (``after``) or by the one it replaced
    (``before``: ``bench/actors_reference.py``, kept for this bench and
    the equality test) inside the block."""
    import actors_reference as reference  # bench/, beside this script

    from vio_gym.data.synthetic.render import Renderer

    fast = Renderer.render_actor
    if which == "before":
        Renderer.render_actor = reference.render_actor
    try:
        yield
    finally:
        Renderer.render_actor = fast


#: Frames per cell of the rendered actor's before/after table (each drawn by both renderers).
ACTOR_FRAMES = 15


def rendered_cost(rate: float, footprint: str, frames: int = ACTOR_FRAMES) -> dict:
    """CPU (ms) per stereo frame of drawing the rendered actor (``footprint``), by the
    renderer before and after issue 30, on the same ``frames`` clean frames (from frame
    10, d = 1; interleaved frame by frame, which renderer goes first alternating, so both
    see the same load; each draw timed alone, its pixels kept outside the timing), and how
    their pixels differ (:func:`_compare`)."""
    from vio_gym.errors import PerturbationError

    env = tunnel_env(rate=rate, dynamics=1.0, style="rendered", footprint=footprint)
    env.exact_actor = True  # the two exact casters compared (not the key views drawn from them)
    try:
        env.reset(seed=0)
    except PerturbationError:  # a person cannot cover this much of the image
        return {"rate": rate, "footprint": footprint, "before": math.nan, "after": math.nan, "same_outline": None,
                "distance": math.nan}
    clean = [frame_of(env, k)[0] for k in range(10, 10 + frames)]
    out = {"rate": rate, "footprint": footprint, "distance": env.distance}
    drawn = {"before": [], "after": []}
    spent = {"before": 0.0, "after": 0.0}
    for which in ("before", "after"):
        with renderer(which):
            env.draw(9, clean[0])  # warm: materials, rays
    # interleaved frame by frame, alternating which goes first: both see the same load
    for i, c in enumerate(clean):
        for which in (("before", "after") if i % 2 == 0 else ("after", "before")):
            with renderer(which):
                t0 = CLOCK()
                env.draw(10 + i, c)
                spent[which] += CLOCK() - t0
                drawn[which].append([(h.index.copy(), v.copy()) for h, v in env.layers])
    for which in ("before", "after"):
        out[which] = 1000.0 * spent[which] / frames
    out.update(_compare(drawn["after"], drawn["before"]))
    out["exact_share"] = _exact_share(env, clean[0])
    return out


def _exact_share(env, clean: dict) -> float:
    """Share of the actor's pixels (both cameras, frame 10) that the renderer now casts
    exactly from their own rays: all of them on the exact path (a small actor), those at
    outlines, part boundaries, creases, seams and near the drift on the half-resolution one."""
    import vio_gym.data.synthetic.actors as actors

    calls: list[list[int]] = []
    cast_layer, nearest_at = actors._cast_layer, actors._nearest_at

    def counting_cast(*args):
        calls.append([])
        return cast_layer(*args)

    def counting_at(prims, rays, pixels, boxes):
        calls[-1].append(pixels.size)
        return nearest_at(prims, rays, pixels, boxes)

    actors._cast_layer, actors._nearest_at = counting_cast, counting_at
    try:
        env.draw(10, clean)
    finally:
        actors._cast_layer, actors._nearest_at = cast_layer, nearest_at
    drawn = [h.index.size for h, _ in env.layers]
    exact = sum(sum(c) if c else n for c, n in zip(calls, drawn))
    return exact / max(sum(drawn), 1)


def changed_share(style: str, rate: float, d: float, frames: int = 100) -> float:
    from vio_gym.wrappers import Occlusion
    from vio_gym.wrappers.testing import rollout, tiny_env

    env = Occlusion(tiny_env(frames=frames + 1, width=720, height=540, constant=128), rate=rate, dynamics=d,
                    style=style)
    out, _ = rollout(env, seed=0, steps=frames)
    return float(np.mean([np.mean(a["cam0"] != b["cam0"]) for a, b in zip(out, out[1:])]))


def sway_period(style: str, rate: float, d: float = 20.0, frames: int = 400) -> tuple[float, int]:
    """Dominant period (frames) of the outline's sway at ``d`` and its amplitude (px)."""
    from vio_gym.wrappers import Occlusion
    from vio_gym.wrappers.testing import tiny_env

    env = Occlusion(tiny_env(width=720, height=540), rate=rate, dynamics=d, style=style)
    env.reset(seed=0)
    x = np.array([env.state(k)[1] for k in range(frames)], dtype=np.float64)
    power = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(x.size))) ** 2
    freq = np.fft.rfftfreq(x.size)
    return 1.0 / freq[1 + int(np.argmax(power[1:]))], int(env.sway_amplitude)


#: The paper's occlusion rates (3.35 %, 10 %, 20 % .. 90 %).
GRID_RATES = (0.0335, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
#: Rates of the rendered actor's cost over whole paper runs (the paper grid's physical column
#: stops at 70 %: a body covers at most 77.6 % of the Alphasense rig's image).
PAPER_RUN_RATES = (0.0335, 0.1, 0.3, 0.5, 0.7)
#: Frames of a paper run the exact caster (the baseline) is timed on, spread over the run.
PAPER_EXACT_FRAMES = 12


@contextlib.contextmanager
def cache_folder(path: Path):
    """``VIO_GYM_CACHE`` set to ``path`` inside the block (a fresh store of key views)."""
    old = os.environ.get("VIO_GYM_CACHE")
    os.environ["VIO_GYM_CACHE"] = str(path)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("VIO_GYM_CACHE", None)
        else:
            os.environ["VIO_GYM_CACHE"] = old


def paper_env(rate: float):
    """The paper's mission (``scenarios/paper.yaml``: 60 s, standstill 2 s, the Alphasense
    rig) with the rendered actor at ``rate``, d = 1."""
    from vio_gym.env import VioEnv
    from vio_gym.wrappers import Occlusion

    opts = {"duration": 60.0, "standstill": 2.0,
            "calibration": str(ROOT / "scenarios" / "rigs" / "alphasense_core.yaml")}
    return Occlusion(VioEnv("synthetic/tunnel", sequence_options=opts), rate=rate, dynamics=1.0, style="rendered")


def _whole_run(env, frames: int | None = None) -> dict:
    """CPU per stereo frame of drawing the actor in the first ``frames`` frames of a run from
    reset (None: every frame; mean and median, ms), and the key views it rendered and read
    from the store."""
    env.reset(seed=0)
    seq = env.unwrapped.sequence
    cam0, cam1 = seq.images(0)
    clean = {"cam0": np.asarray(cam0), "cam1": np.asarray(cam1)}  # the cost does not depend on it
    per = []
    for k in range(len(seq.frame_times) if frames is None else frames):
        t1 = CLOCK()
        env.draw(k, clean)
        per.append(CLOCK() - t1)
    sp = env._sprites
    return {"mean": 1000.0 * float(np.mean(per)), "median": 1000.0 * float(np.median(per)), "frames": len(per),
            "rendered": sp.rendered, "loaded": sp.loaded}


def paper_run_cost(rate: float, store: Path) -> dict:
    """The rendered actor over a whole paper run at ``rate``: the first run of its kind
    (key views rendered as frames first need them, and stored in a fresh store), a second
    run (key views read from the store: every later run of that p, whatever its d or
    estimator), and the exact caster (``Occlusion.exact_actor``, the baseline) on
    :data:`PAPER_EXACT_FRAMES` frames spread over the run."""
    with cache_folder(store):
        first = _whole_run(paper_env(rate))
        later = _whole_run(paper_env(rate))
        env = paper_env(rate)
        env.reset(seed=0)
        env.exact_actor = True
        seq = env.unwrapped.sequence
        clean = dict(zip(("cam0", "cam1"), seq.images(0)))
        n = len(seq.frame_times)
        per = []
        for k in np.linspace(0, n - 1, PAPER_EXACT_FRAMES).astype(int):
            t1 = CLOCK()
            env.draw(int(k), clean)
            per.append(CLOCK() - t1)
    return {"rate": rate, "distance": env.distance, "footprint": env.footprint, "first": first, "later": later,
            "exact": 1000.0 * float(np.median(per))}


def cost(args) -> str:
    import cv2
    from threadpoolctl import threadpool_limits

    cv2.setNumThreads(1)
    styles = ("paper", "black", "textured", "matched", "rendered")
    with threadpool_limits(limits=1, user_api="blas"):  # as a sweep runs (vio_gym/sweep/isolation.py)
        rows = [draw_cost(style, rate) for style in styles for rate in RATES]
        actor = [rendered_cost(rate, footprint) for footprint in ("person", "machine") for rate in GRID_RATES]
        import tempfile

        with tempfile.TemporaryDirectory(prefix="vio_gym_keys_") as tmp:
            runs = [paper_run_cost(rate, Path(tmp) / "cache") for rate in PAPER_RUN_RATES]
    lines = ["## Occluder cost and dynamics (`bench/bench_occlusion.py cost`)", "",
             f"CPU per stereo frame of drawing the occluder (`time.process_time` over {COST_FRAMES} consecutive "
             "frames of the synthetic tunnel, 20 s, seed 0, d = 1, frames 10 on, clean frames cached first; "
             "OpenCV and BLAS on one thread, as a sweep's runs are; `rendered`: drawn from its key views, "
             "those the frames need rendered as they first need them, within the timing).", "",
             "| style | " + " | ".join(f"{100 * r:g} %" for r in RATES) + " |",
             "|---|" + "---:|" * len(RATES)]
    for style in styles:
        cells = [r for r in rows if r["style"] == style]
        lines.append(f"| {style} | " + " | ".join(f"{r['ms']:.1f} ms" for r in cells) + " |")
    cut = [r["ms"] for r in rows if r["style"] in ("paper", "black", "textured")]

    def ms(x: float) -> str:
        return "n/a" if not math.isfinite(x) else f"{x:.1f} ms"

    lines += ["", "The rendered actor's exact caster (what renders its key views; `Occlusion.exact_actor` "
              "draws every frame with it) at the paper's rates, as a person and as a machine "
              "(`auto` draws a person below 25 %, a machine from 25 %): *before*, the renderer issue 30 "
              "replaced (`bench/actors_reference.py`), *after*, the exact renderer now, on the "
              f"same {ACTOR_FRAMES} frames (from frame 10) in the same run, interleaved frame by frame (which goes "
              "first alternating) and each draw timed alone, sensor noise drawn alike; *outline*: whether both drew "
              "the same pixels in both cameras in every frame, or how many pixels (over all frames and both "
              "cameras) one drew and the other did not; *grey*: mean / largest difference of grey levels where "
              "the outline is the same (elsewhere the sensor noise, drawn in pixel order, is shifted past the "
              "differing pixel). Target: <= 5 ms.", "",
              "| actor | " + " | ".join(f"{100 * r:g} %" for r in GRID_RATES) + " |",
              "|---|" + "---:|" * len(GRID_RATES)]
    for footprint in ("person", "machine"):
        cells = [r for r in actor if r["footprint"] == footprint]
        lines.append(f"| {footprint}, distance | " + " | ".join(
            "n/a" if not math.isfinite(r["distance"]) else f"{r['distance']:.2f} m" for r in cells) + " |")
        for which in ("before", "after"):
            lines.append(f"| {footprint}, {which} | " + " | ".join(ms(r[which]) for r in cells) + " |")
        lines.append(f"| {footprint}, speed-up | " + " | ".join(
            "n/a" if not math.isfinite(r["after"]) else f"{r['before'] / r['after']:.2f}x" for r in cells) + " |")
        lines.append(f"| {footprint}, outline | " + " | ".join(
            "n/a" if r["same_outline"] is None else ("same" if r["same_outline"] else
                                                     f"{r['outline_px']} px differ") for r in cells) + " |")
        lines.append(f"| {footprint}, cast exactly | " + " | ".join(
            "n/a" if r["same_outline"] is None else f"{100 * r['exact_share']:.0f} %" for r in cells) + " |")
        lines.append(f"| {footprint}, grey | " + " | ".join(
            "n/a" if r["same_outline"] is None else f"{r['grey_mean']:.3f} / {r['grey_max']}" for r in cells) + " |")
    done = [r for r in actor if math.isfinite(r["after"])]
    lo, hi = min(r["after"] for r in done), max(r["after"] for r in done)
    met = [r for r in done if r["after"] <= 5.0]
    same = all(r["same_outline"] for r in done)
    grey = max(r["grey_mean"] for r in done)
    lines += ["", f"After: {lo:.1f}-{hi:.1f} ms per stereo frame, {lo / 5:.1f}-{hi / 5:.1f}x the 5 ms target: "
              + ("met at every rate." if len(met) == len(done) else
                 f"not met in any of the {len(done)} cells." if not met else
                 f"met in {len(met)} of {len(done)} cells, not met in the others.")
              + f" Before: {min(r['before'] for r in done):.1f}-{max(r['before'] for r in done):.1f} ms. "
              + (f"Both renderers drew the same outline, pixel for pixel, in every frame of every cell, with grey "
                 f"levels {grey:.3f} apart on average at most. " if same else
                 f"The outlines are the same but for {sum(r['outline_px'] for r in done)} pixels over "
                 f"{len(done)} cells x {ACTOR_FRAMES} frames x 2 cameras, {sum(r['outline_border_px'] for r in done)} "
                 "of them in the image's first or last row or column (beyond the outermost half-resolution samples: "
                 "the new renderer casts them exactly, the old one interpolated them); "
                 f"grey levels {grey:.3f} apart on average at most. ")
              + "*Cast exactly*: the share of the actor's pixels cast from their own rays now (all of them for a "
              "small actor, below 150,000 pixels of part boxes; for a larger one the pixels at outlines, part "
              "boundaries, creases, seams and near the drift: every other pixel is interpolated from the "
              "half-resolution cast where its four samples lie on one smooth surface; before, a band about "
              "twice as wide was cast exactly). Where the time goes now (per camera, NumPy): per primitive, "
              "the ray intersections and surfaces of the half-resolution samples and of the exact pixels, "
              "the lighting and depth test against the drift, then texture (trilinear), vignetting and sensor "
              "per full-resolution pixel; each step a few NumPy passes, each pass ~0.05-0.2 ms per 400k pixels, "
              "and for a small actor the per-primitive calls themselves. "
              f"The cut-outs cost {max(cut):.1f} ms at most.", ""]
    lines += ["The rendered actor over whole runs of the paper's mission (`scenarios/paper.yaml`: 60 s, "
              "the Alphasense rig, d = 1, seed 0; every frame drawn from reset, CPU per stereo frame, mean / "
              "median). *First run*: the key views rendered as frames first need them (and stored); *later "
              "runs*: the same actor read back from the store, as every later run of that p is (the key views "
              "do not depend on d or the estimator; `actor_keys` entries of the frame cache, read back bit for "
              "bit: `tests/test_occluder_sprites.py`); *exact caster*: the baseline, the same actor cast exactly "
              f"(`Occlusion.exact_actor`), median of {PAPER_EXACT_FRAMES} frames spread over the run, in the "
              "same bench run. Target: <= 5 ms.", "",
              "| p | actor, distance | key views | first run | later runs | exact caster | later runs vs target |",
              "|---:|---|---:|---:|---:|---:|---:|"]
    for r in runs:
        f, later = r["first"], r["later"]
        lines.append(f"| {100 * r['rate']:g} % | {r['footprint']}, {r['distance']:.2f} m | {f['rendered']} | "
                     f"{f['mean']:.1f} / {f['median']:.1f} ms | {later['mean']:.1f} / {later['median']:.1f} ms | "
                     f"{r['exact']:.1f} ms | {later['mean'] / 5.0:.2f}x |")
    met = [r for r in runs if r["later"]["mean"] <= 5.0]
    met_rates = ", ".join(f"{100 * r['rate']:g} %" for r in met)
    lines += ["", f"Later runs: {min(r['later']['mean'] for r in runs):.1f}-{max(r['later']['mean'] for r in runs):.1f}"
              " ms per stereo frame over the whole run, "
              + ("within the 5 ms target at every p." if len(met) == len(runs) else
                 "over the 5 ms target at every p." if not met else
                 f"within the 5 ms target at {met_rates}, over it at the others.")
              + f" Every later run read all its key views from the store ({sum(r['later']['loaded'] for r in runs)} "
              f"read, {sum(r['later']['rendered'] for r in runs)} rendered). A paper grid column shares one store "
              "entry: 9 d x 5 estimators = 45 runs, one of them first.", ""]
    ds = (0.0, 0.5, 5.0, 20.0)
    lines += ["Share of camera 0's pixels changing from one frame to the next (100 frames, 720 x 540, flat "
              "grey scene, seed 0) and the outline's sway at d = 20 (dominant period over 400 frames, "
              "amplitude):", "",
              "| style | p | " + " | ".join(f"d = {d:g}" for d in ds) + " | sway period at d = 20 | amplitude |",
              "|---|---:|" + "---:|" * len(ds) + "---:|---:|"]
    for style in ("paper", "black", "textured"):
        for rate in (0.3, 0.6, 0.9):
            shares = [changed_share(style, rate, d) for d in ds]
            period, amp = sway_period(style, rate)
            lines.append(f"| {style} | {100 * rate:g} % | " + " | ".join(f"{100 * x:.2f} %" for x in shares)
                         + f" | {period:.1f} frames | {amp} px |")
    load = os.getloadavg()
    lines += ["", "d = 0 leaves every pixel as it was; the share grows with d at every p (`textured` saturates at "
              "p from d = 5, every covered pixel changing as its content scrolls); the sway's dominant period at "
              "d = 20 is longer than 4 frames for every style (no component of 4 frames or less is drawn).", "",
              f"Load average at the end {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} on {os.cpu_count()} "
              "cores.", ""]
    return "\n".join(lines)


# -- mechanism ----------------------------------------------------------------------------
def mechanism_run(estimator: str, rate: float, dynamics: float, config: dict, duration: float = 20.0,
                  style: str = "rendered") -> dict:
    """One instrumented episode: per frame, where the features go."""
    from vio_gym_adapters.frontend import StereoTracker, TrackerConfig

    from vio_gym.env import VioEnv
    from vio_gym.estimator import diagnostics_of
    from vio_gym.estimators import make_estimator
    from vio_gym.wrappers import Occlusion
    from vio_gym.wrappers.realism import corner_share

    base = VioEnv("synthetic/tunnel", sequence_options={"duration": duration})
    env = Occlusion(base, rate=rate, dynamics=dynamics, style=style) if rate > 0 else base
    est = make_estimator(estimator, **config)
    obs, info = env.reset(seed=0)
    est.reset(info["calibration"], seed=0)
    tracker = StereoTracker(info["calibration"], TrackerConfig())
    cal = info["calibration"]
    stats = {"fast": [], "tracks": [], "used": 0.0, "rejected": 0.0, "landmarks": [], "orb_points": [],
             "orb_share": [], "ov_msckf": [], "ov_slam": []}
    t0 = CLOCK()
    while True:
        est_out = est.step(obs)
        mask = env.occluder_mask(0) if rate > 0 else np.zeros(obs["cam0"].shape, bool)
        k = env.unwrapped.frame_index
        if k % 5 == 0 and rate > 0:
            stats["fast"].append(corner_share(obs["cam0"], mask)[0])
        feats = tracker.track(float(obs["t"]), obs["cam0"], obs["cam1"])
        if len(feats) and rate > 0:
            uv = np.rint(feats.uv0).astype(int)
            h, w = mask.shape
            ok = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
            stats["tracks"].append(float(mask[uv[ok, 1], uv[ok, 0]].mean()) if ok.any() else 0.0)
        diag = diagnostics_of(est) or {}
        for key, name in (("features_used", "used"), ("features_rejected", "rejected")):
            v = diag.get(key)
            if v is not None and math.isfinite(v):
                stats[name] += float(v)
        if diag.get("tracked_landmarks") is not None:
            stats["landmarks"].append(float(diag["tracked_landmarks"]))
        for key, name in (("num_msckf", "ov_msckf"), ("num_slam", "ov_slam")):  # OpenVINS's state
            if diag.get(key) is not None and est_out.status == 0:
                stats[name].append(float(diag[key]))
        points = getattr(est, "tracked_map_points", None)
        if callable(points):
            P_W, T_C_W = points()
            if P_W is not None and len(P_W) and T_C_W is not None:
                stats["orb_points"].append(len(P_W))
                if rate > 0:
                    P_C = P_W @ T_C_W[:3, :3].T + T_C_W[:3, 3]
                    uv, valid = cal.cameras[0].project(P_C)
                    uv = np.rint(uv[valid]).astype(int)
                    stats["orb_share"].append(float(mask[uv[:, 1], uv[:, 0]].mean()) if len(uv) else 0.0)
        obs, _, term, trunc, info = env.step(est_out.to_action())
        if term or trunc:
            break
    cpu = CLOCK() - t0
    est.close()
    env.close()
    out = {"estimator": estimator, "rate": rate, "dynamics": dynamics, "style": style, "cpu_s": cpu,
           "fast_share": float(np.mean(stats["fast"])) if stats["fast"] else 0.0,
           "track_share": float(np.mean(stats["tracks"])) if stats["tracks"] else 0.0}
    if stats["used"] + stats["rejected"] > 0:
        out["outlier_ratio"] = stats["rejected"] / (stats["used"] + stats["rejected"])
    if stats["landmarks"]:
        out["landmarks"] = float(np.mean(stats["landmarks"]))
    if stats["ov_msckf"]:
        out["ov_features"] = float(np.mean(stats["ov_msckf"])) + float(np.mean(stats["ov_slam"]))
    if stats["orb_points"]:
        out["orb_points"] = float(np.mean(stats["orb_points"]))
        out["orb_share"] = float(np.mean(stats["orb_share"])) if stats["orb_share"] else 0.0
    return out


MECHANISM_CACHE = ROOT / "results" / "occlusion_mechanism"


def _cached(args, estimator: str, rate: float, d: float, style: str, config: dict) -> dict:
    """A mechanism row from ``results/occlusion_mechanism`` when it was measured under the
    current versions (synthetic generator, atlas, the estimator's ``version``), else measured
    (:func:`mechanism_run`) and stored there: the part can be run estimator by estimator (``--fresh`` ignores the cache)."""
    import json

    from sections import current_versions

    from vio_gym.atomic import atomic_write

    path = MECHANISM_CACHE / f"{estimator}_{100 * rate:g}_{d:g}_{style}.json"
    versions = current_versions([estimator])
    if path.is_file() and not getattr(args, "fresh", False):
        doc = json.loads(path.read_text(encoding="utf-8"))
        if doc.get("versions") == versions:
            return doc["row"]
    row = mechanism_run(estimator, rate, d, config, style=style)
    atomic_write(path, json.dumps({"versions": versions, "row": row}, indent=1, sort_keys=True))
    return row


def mechanism(args) -> str:
    cells = []
    for c in args.cells:
        parts = c.split(":")
        cells.append((float(parts[0]) / 100.0, float(parts[1]), parts[2] if len(parts) > 2 else "rendered"))
    rows = []
    for name in args.estimators:
        config = {}
        if name == "orbslam3":
            from vio_gym.vocabulary import resolve_vocabulary

            config = {"vocabulary": str(resolve_vocabulary(None))}
        for rate, d, style in [(0.0, 1.0, "rendered"), *cells]:
            rows.append(_cached(args, name, rate, d, style, config))
            print(rows[-1], flush=True)
    load = os.getloadavg()
    lines = ["## Where the features go under occlusion (`bench/bench_occlusion.py mechanism`)", "",
             "One instrumented run per estimator and cell (synthetic tunnel, 20 s, seed 0, the rendered "
             "occluder unless the cell names the cut-out). "
             "*FAST on occ.*: share of the detected corners (ORB-SLAM3's detection stage) on the occluder, every "
             "5th frame; *front-end tracks on occ.*: share of the tracks of the shared stereo front end "
             "(`adapters/frontend`, KLT + RANSAC: what `msckf` and `sliding_window` consume) on the occluder; "
             "*outlier ratio*: `msckf`'s features rejected by its chi-square gate over features offered to "
             "updates; *inlier landmarks*: `sliding_window`'s landmarks passing its gate per frame; "
             "*map points (on occ.)*: ORB-SLAM3's tracked inlier map points per frame and the share of them "
             "that project onto the occluder; *OpenVINS features*: MSCKF + SLAM features in its last update "
             "per tracked frame.", "",
             "| estimator | p, d | FAST on occ. | front-end tracks on occ. | outlier ratio | inlier landmarks | "
             "map points (on occ.) | OpenVINS features |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        cell = "nominal" if r["rate"] == 0 else f"{100 * r['rate']:g} %, {r['dynamics']:g}"
        if r["rate"] and r["style"] != "rendered":
            cell += f" ({r['style']} cut-out)"
        occ = "—" if r["rate"] == 0 else f"{100 * r['fast_share']:.1f} %"
        trk = "—" if r["rate"] == 0 else f"{100 * r['track_share']:.1f} %"
        orb = "—"
        if "orb_points" in r:
            orb = f"{r['orb_points']:.0f}" + ("" if r["rate"] == 0 else f" ({100 * r['orb_share']:.1f} %)")
        lines.append(f"| {r['estimator']} | {cell} | {occ} | {trk} | "
                     f"{_fmt(100 * r['outlier_ratio'], 1) + ' %' if 'outlier_ratio' in r else '—'} | "
                     f"{_fmt(r['landmarks'], 0) if 'landmarks' in r else '—'} | {orb} | "
                     f"{_fmt(r['ov_features'], 0) if 'ov_features' in r else '—'} |")
    lines += ["", *mechanism_reading(rows),
              f"Load average at the end {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} on {os.cpu_count()} cores.", ""]
    return "\n".join(lines)


def mechanism_reading(rows: list[dict]) -> list[str]:
    """Sentences read off the rows: how feature-rich the occluder is for the detector and the
    front end, and what each system lets through of it."""
    out = []
    occ = [r for r in rows if r["rate"] > 0]
    seen = set()
    for r in occ:
        key = (r["rate"], r["dynamics"], r["style"])
        if key in seen:
            continue
        seen.add(key)
        tag = "" if r["style"] == "rendered" else f" ({r['style']} cut-out)"
        out.append(f"- {100 * r['rate']:g} %, d = {r['dynamics']:g}{tag}: {100 * r['fast_share']:.1f} % of the "
                   f"corners ({r['fast_share'] / r['rate']:.2f} p) and {100 * r['track_share']:.1f} % of the "
                   f"front end's tracks ({r['track_share'] / r['rate']:.2f} p) lie on the occluder.")
    nominal = {r["estimator"]: r for r in rows if r["rate"] == 0}
    for r in occ:
        n = nominal.get(r["estimator"], {})
        tag = "" if r["style"] == "rendered" else f" ({r['style']} cut-out)"
        cell = f"{100 * r['rate']:g} %, d = {r['dynamics']:g}{tag}"
        if "orb_share" in r:
            out.append(f"- `{r['estimator']}` at {cell}: {100 * r['orb_share']:.1f} % of its tracked inlier map "
                       f"points project onto the occluder (against {100 * r['fast_share']:.1f} % of the corners), "
                       f"{r['orb_points']:.0f} per frame (unoccluded {_fmt(n.get('orb_points'), 0)}).")
        if "outlier_ratio" in r:
            out.append(f"- `{r['estimator']}` at {cell}: chi-square outlier ratio {100 * r['outlier_ratio']:.1f} % "
                       f"(unoccluded {_fmt(100 * n['outlier_ratio'], 1) if 'outlier_ratio' in n else 'n/a'} %).")
        if "landmarks" in r:
            out.append(f"- `{r['estimator']}` at {cell}: {r['landmarks']:.0f} inlier landmarks per frame "
                       f"(unoccluded {_fmt(n.get('landmarks'), 0)}).")
        if "ov_features" in r:
            out.append(f"- `{r['estimator']}` at {cell}: {r['ov_features']:.0f} features per update while tracking "
                       f"(unoccluded {_fmt(n.get('ov_features'), 0)}).")
    return ["Read off the rows:", "", *out, ""] if out else []


# -- grid ---------------------------------------------------------------------------------
def _failed(r: dict) -> str:
    """`` **F** (t N %)`` for a failed run (the share of frames it answered with a tracked
    pose), `` **D**`` for a diverged one (declared or silent), and a partial final
    trajectory's span (``final over N poses, P % of path``)."""
    tag = ""
    if r["status"] == "failed":
        ok, n = r.get("frames_ok"), r.get("frames")
        tag = " **F**" + (f" (t {100 * ok / n:.0f} %)" if ok is not None and n else "")
    if r.get("diverged") is True or r.get("silent_divergence") is True:
        tag += " **D**"
    span = r.get("final_span_coverage")
    if r.get("final_partial") is True and isinstance(span, (int, float)):
        tag += f" (final over {int(r.get('final_poses') or 0)} poses, {100 * span:.0f} % of path)"
    return tag


def grid(args) -> str:
    from vio_gym.sweep.store import ResultStore

    store = ResultStore(Path(args.results))
    rows = store.rows()
    cells = [r for r in rows if r.get("protocol") == "occlusion" and isinstance(r.get("axes"), dict)]
    base = {r["estimator"]: r for r in rows if r.get("protocol") in ("baseline", None) and not r.get("axes")}
    estimators = [e for e in args.estimators if any(r["estimator"] == e for r in cells)]
    rates = sorted({r["axes"]["rate"] for r in cells})
    dyn = sorted({r["axes"]["dynamics"] for r in cells})
    errors = sum(r["status"] == "error" for r in cells)
    lines = ["## Occlusion x dynamics with real systems (`bench/bench_occlusion.py grid`)", "",
             f"`vio-gym sweep scenarios/occlusion_tunnel.yaml --out {args.results}`: the rendered occluder "
             "(a walking person below 25 %, a loader from 25 %; `vio_gym/wrappers/occlusion.py`) on 20 s "
             "of the synthetic tunnel, seed 0, one run per cell. Cells: *final ATE* (m, SE(3)-aligned, "
             "the estimator's final trajectory: ORB-SLAM3's saved one, the filters' own poses) / "
             "*penalised RMSE* (m, online poses with the 0.025 m/s drift penalty after a failure, over the "
             "whole mission); **F** = failed by the rule (lost > 1 s, never initialised within 10 s, "
             f"diverged, or the estimator itself crashed: a failed cell with no number), **D** = diverged "
             f"(declared or silent), *t* = share of the frames "
             f"answered with a tracked pose, *err* = harness error ({errors} in this store).", ""]
    absent = [e for e in args.estimators if e not in estimators]
    why = dict(u.split(" ", 1) for u in getattr(args, "unavailable", []))
    if absent:
        lines += ["Not in this store: " + "; ".join(f"`{e}`" + (f" {why[e]}" if e in why else " (not run)")
                                               for e in absent) + ".", ""]
    if getattr(args, "note", None):
        lines += [args.note, ""]
    n_cells = len(rates) * len(dyn)
    for est in estimators:
        b = base.get(est)
        done = sum(r["estimator"] == est for r in cells)
        if done < n_cells:
            lines += [f"`{est}`: {done} of {n_cells} cells measured (the sweep was stopped; it resumes).", ""]
        lines.append(f"### {est}" + (f" (unoccluded: final ATE {_fmt(b.get('final_ate_rmse'), 3)} m, "
                                     f"penalised {_fmt(b.get('penalised_rmse'), 3)} m)" if b else ""))
        lines += ["", "| p \\ d | " + " | ".join(f"{d:g}" for d in dyn) + " |",
                  "|---|" + "---:|" * len(dyn)]
        worst, first_fail = 0.0, {}
        for p in rates:
            cols = []
            for d in dyn:
                r = next((r for r in cells if r["estimator"] == est and r["axes"] == {"rate": p, "dynamics": d}),
                         None)
                if r is None:
                    cols.append("—")
                    continue
                if r["status"] == "error":
                    cols.append("err")
                    continue
                fa, pen = r.get("final_ate_rmse"), r.get("penalised_rmse")
                tag = _failed(r)
                cols.append(f"{_fmt(fa, 3)} / {_fmt(pen, 3)}{tag}")
                if fa is not None and math.isfinite(fa):
                    worst = max(worst, fa)
                bad = r["status"] == "failed" or (pen is not None and math.isfinite(pen) and pen > 1.0)
                if bad and d not in first_fail:
                    first_fail[d] = p
            lines.append(f"| {p:g} % | " + " | ".join(cols) + " |")
        env = ", ".join(f"d = {d:g}: {first_fail[d]:g} %" for d in dyn if d in first_fail) or "none"
        paper = PAPER.get(est, PAPER.get("openvins") if est in ("msckf", "sliding_window") else "")
        mine = [r for r in cells if r["estimator"] == est]
        failed = sum(r["status"] == "failed" for r in mine)
        held = [r["final_ate_rmse"] for r in mine if r["status"] == "ok"
                and r.get("final_ate_rmse") is not None and math.isfinite(r["final_ate_rmse"])]
        hard = next((r for r in mine if r["axes"] == {"rate": max(rates), "dynamics": max(dyn)}), None)
        hard_txt = "not measured" if hard is None else (
            (f"{_fmt(hard.get('final_ate_rmse'), 3)} m" if hard.get("final_ate_rmse") is not None
             else "no final trajectory") + (" (failed: " + str(hard.get("reason") or "").split(":")[0] + ")"
                                                           if hard["status"] != "ok" else ""))
        lines += ["", f"Envelope: {failed} of {len(mine)} cells failed; largest final ATE {worst:.3f} m "
                  f"({_fmt(max(held, default=math.nan), 3)} m over the cells that did not fail); at {max(rates):g} %, d = {max(dyn):g}: "
                  f"{hard_txt}; first rate with a failure or penalised RMSE "
                  f"> 1 m, per d: {env}. The paper's (CERBERUS): "
                  + (f"{paper}." if est in PAPER else f"filter-based OpenVINS {PAPER['openvins']}; "
                     f"ORB-SLAM3 {PAPER['orbslam3']}."), ""]
    cut = [r for r in rows if r.get("protocol") == "cutout" and isinstance(r.get("axes"), dict)]
    if cut:
        lines += ["### The same cells with the cut-out (`style: textured`)", "",
                  "Final ATE / penalised RMSE (m) with the rendered actor and with the paper-style cut-out "
                  "(corner-rich blocks at 2 m, its content scrolling 4 px per update).", "",
                  "| estimator | p, d | rendered | cut-out |", "|---|---|---:|---:|"]
        for est in estimators:
            for r in sorted((r for r in cut if r["estimator"] == est),
                            key=lambda r: (r["axes"]["rate"], r["axes"]["dynamics"])):
                a = r["axes"]
                ren = next((x for x in cells if x["estimator"] == est and x["axes"] == a), None)

                def cell(x):
                    if x is None:
                        return "—"
                    if x["status"] == "error":
                        return "err"
                    tag = _failed(x)
                    return f"{_fmt(x.get('final_ate_rmse'), 3)} / {_fmt(x.get('penalised_rmse'), 3)}{tag}"

                lines.append(f"| {est} | {a['rate']:g} %, {a['dynamics']:g} | {cell(ren)} | {cell(r)} |")
        lines.append("")
    load = os.getloadavg()
    lines += [f"Table written from the store on a machine at load {load[0]:.1f} on {os.cpu_count()} cores "
              "(the runs' own timing is in their records).", ""]
    return "\n".join(lines)


SCENARIO = ROOT / "scenarios" / "occlusion_tunnel.yaml"
HEATMAP = ROOT / "bench" / "occlusion_heatmap.png"


def heatmap(results: Path) -> str:
    """Write the store's ``vio-gym report`` (into RESULTS/report) and keep its occlusion
    heatmap beside bench/RESULTS.md; returns the markdown that shows it."""
    from vio_gym.atomic import atomic_write
    from vio_gym.report.page import write_report
    from vio_gym.sweep.store import ResultStore

    with ResultStore(results) as store:
        page = write_report(store)
    png = Path(page).parent / "heatmap_occlusion.png"
    if not png.is_file():
        return ""
    atomic_write(HEATMAP, png.read_bytes())
    return (f"The occlusion heatmap of `vio-gym report` on this store (penalised RMSE, the scenario's "
            f"metric; written to `{HEATMAP.relative_to(ROOT)}`):\n\n![occlusion heatmap]({HEATMAP.name})\n")
SYSTEMS = ["orbslam3", "openvins", "msckf", "sliding_window"]
#: p %: d [: style] of the instrumented runs (besides the unoccluded one): where OpenVINS and
#: the filters fail on the grid, the paper's hardest cell, and the cut-out at 60 % beside the actor
MECHANISM_CELLS = ["60:5", "90:20", "60:5:textured"]


def run_grid(results: Path, estimators: list[str], workers: int, run: bool = True) -> list[str]:
    """Run (or resume, with ``run``) the sweep of ``scenarios/occlusion_tunnel.yaml`` for the
    available ones of ``estimators``; returns the requested estimators that are not
    available, with why."""
    import dataclasses

    from vio_gym.estimators import estimator_status
    from vio_gym.sweep.runner import run_sweep
    from vio_gym.sweep.scenario import load_scenario

    status = estimator_status()
    missing = [f"{e} ({status.get(e, (False, 'not registered'))[1]})" for e in estimators
               if not status.get(e, (False, ""))[0]]
    scenario = load_scenario(SCENARIO, check_estimators=False)
    keep = tuple(x for x in scenario.estimators if x[0] in estimators and status.get(x[0], (False, ""))[0])
    if keep and run:
        run_sweep(dataclasses.replace(scenario, estimators=keep), results, workers=workers)
    # the store's plan is the whole scenario again (a sweep of a subset records the subset's):
    # its table and `vio-gym report` show every system of the grid that has runs in it
    from vio_gym.sweep.scenario import scenario_summary
    from vio_gym.sweep.store import ResultStore

    if not results.is_dir():
        return missing
    with ResultStore(results, create=True) as store, store.lock():
        store.begin(scenario.name, SCENARIO.read_text(encoding="utf-8"), scenario_summary(scenario),
                    scenario.expand())
    return missing


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="part")
    sub.add_parser("realism")
    sub.add_parser("cost")
    m = sub.add_parser("mechanism")
    m.add_argument("--estimators", nargs="+", default=SYSTEMS)
    m.add_argument("--cells", nargs="+", default=MECHANISM_CELLS, help="p%%:d[:style] (style: rendered by default)")
    m.add_argument("--fresh", action="store_true", help="measure again the rows cached in results/occlusion_mechanism")
    g = sub.add_parser("grid")
    g.add_argument("results", nargs="?", default="results/occlusion_tunnel")
    g.add_argument("--estimators", nargs="+", default=SYSTEMS)
    g.add_argument("--run", action="store_true",
                   help="run (resume) the sweep of scenarios/occlusion_tunnel.yaml into RESULTS first")
    g.add_argument("--workers", type=int, default=2)
    g.add_argument("--note", help="a sentence for the section (why a system is missing, what ran alongside)")
    args = ap.parse_args()
    parts = [args.part] if args.part else ["realism", "cost", "grid", "mechanism"]  # make bench: everything
    if args.part is None:  # the defaults of each part
        args = argparse.Namespace(estimators=SYSTEMS, cells=MECHANISM_CELLS, fresh=False,
                                  results="results/occlusion_tunnel", run=True, workers=2, note=None)
    for part in parts:
        if part == "realism":
            write_section("occlusion-realism", realism(args), script=__file__, estimators=[])
        elif part == "cost":
            write_section("occlusion-cost", cost(args), script=__file__, estimators=[])
        elif part == "mechanism":
            from vio_gym.estimators import estimator_status

            status = estimator_status()
            args.estimators = [e for e in args.estimators if status.get(e, (False, ""))[0]]
            write_section("occlusion-mechanism", mechanism(args), script=__file__, estimators=args.estimators)
        else:
            from vio_gym.sweep.store import ResultStore

            results = Path(args.results)
            if not results.is_absolute():
                results = ROOT / results
            args.unavailable = run_grid(results, args.estimators, args.workers, run=args.run)
            args.results = str(results.relative_to(ROOT)) if results.is_relative_to(ROOT) else str(results)
            present = sorted({r["estimator"] for r in ResultStore(results).rows()})
            text = grid(args) + heatmap(results)
            write_section("occlusion-grid", text, script=__file__,
                          estimators=[e for e in args.estimators if e in present])
    print((ROOT / "bench" / "RESULTS.md").relative_to(ROOT))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
