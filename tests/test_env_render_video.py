"""What the agent sees is what is drawn: render() of a perturbed environment, occluder
outlines, dropped frames marked, and videos recorded through gymnasium's RecordVideo."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vio_gym.cli import main
from vio_gym.env import VioEnv
from vio_gym.env.video import StreamingRecordVideo, count_frames
from vio_gym.wrappers import FrameDrop, ImageNoise, Occlusion, perturb
from vio_gym.wrappers.testing import tiny_sequence, truth_action

W, H = 96, 72


def env_of(**kw) -> VioEnv:
    return VioEnv(tiny_sequence(frames=30, width=W, height=H, constant=128), render_mode="rgb_array", **kw)


def play(env, steps=None):
    obs, _ = env.reset(seed=0)
    n = 0
    while steps is None or n < steps:
        obs, _, term, trunc, _ = env.step(truth_action(env, float(obs["t"])))
        n += 1
        if term or trunc:
            break
    return obs


def black_fraction(frame: np.ndarray) -> float:
    cams = frame[:, : 2 * W]  # the camera panel: both images
    return float((cams.max(axis=2) == 0).mean())


def test_render_of_a_black_occluder_shows_it():
    env = Occlusion(env_of(), rate=0.6, style="black")
    play(env, steps=5)
    frame = env.render()
    assert frame.shape == (H, 2 * W + H, 3)
    assert black_fraction(frame) >= 0.55  # the occluder is drawn (it covers 60 % of each image)
    assert black_fraction(env.unwrapped.render()) == 0.0  # the clean frame underneath


def test_a_60_percent_black_occluder_on_the_synthetic_tunnel():
    from vio_gym.env.factory import make_env

    env = perturb(make_env("synthetic/tunnel", duration=1.0, render_mode="rgb_array"),
                  [{"name": "Occlusion", "rate": "60 %", "style": "black"}])
    play(env, steps=8)
    frame = env.render()
    w = env.unwrapped.sequence.calibration.cameras[0].width
    assert float((frame[:, : 2 * w].max(axis=2) == 0).mean()) >= 0.55
    env.close()


def test_render_shows_exactly_the_observation_returned():
    env = ImageNoise(env_of(), sigma=10.0)
    obs = play(env, steps=3)
    frame = env.render()
    np.testing.assert_array_equal(frame[:, :W, 0], obs["cam0"])
    np.testing.assert_array_equal(frame[:, W:2 * W, 1], obs["cam1"])


def test_the_occluder_outline_is_drawn_around_it():
    env = Occlusion(env_of(), rate=0.3, style="black", dynamics=2.0)
    play(env, steps=4)
    frame = env.render()
    magenta = (frame[:, :W, 0] == 255) & (frame[:, :W, 1] == 0) & (frame[:, :W, 2] == 255)
    (outline,) = [o for o in env.outlines() if o.camera == 0]
    ys, xs = np.nonzero(magenta)
    assert ys.size > 20
    # every outline pixel lies on the mask's boundary box
    assert xs.min() >= outline.x0 and xs.max() < outline.x0 + outline.mask.shape[1]
    assert ys.min() >= max(outline.y0, 0) and ys.max() < outline.y0 + outline.mask.shape[0]


def test_dropped_frames_are_marked_on_the_timeline():
    env = FrameDrop(env_of(), rate=0.5)
    play(env)
    frame = env.render()
    bar = frame[-2:, 2 * W:]  # the timeline along the panel's bottom edge
    dropped = (bar[..., 0] == 255) & (bar[..., 1] == 0) & (bar[..., 2] == 255)
    assert len(env.unwrapped.record.dropped) > 0 and dropped.any()
    plain = env_of()
    play(plain)
    bar0 = plain.render()[-2:, 2 * W:]
    assert not ((bar0[..., 0] == 255) & (bar0[..., 1] == 0) & (bar0[..., 2] == 255)).any()


def test_a_recorded_video_decodes_to_one_frame_per_observation(tmp_path):
    env = StreamingRecordVideo(Occlusion(FrameDrop(env_of(), rate=0.3), rate=0.2), str(tmp_path / "v"),
                               episode_trigger=lambda i: i == 0, name_prefix="ep")
    play(env)
    record = env.unwrapped.record
    env.close()
    path = tmp_path / "v" / "ep-episode-0.mp4"
    assert path.exists() and not list((tmp_path / "v").glob("*.part"))
    # the reset observation and one per answered frame; dropped frames were never shown
    assert count_frames(path) == len(record) + 1
    assert len(record) + len(record.dropped) == 30


def test_cli_run_with_an_inline_perturbation_and_a_video(tmp_path, capsys):
    out = tmp_path / "run.mp4"
    code = main(["run", "gt_replay", "synthetic/tunnel", "--duration", "1",
                 "--perturb", "[{name: FrameDrop, rate: 30 %}, {Occlusion: {rate: 0.2, style: black}}]",
                 "--video", str(out), "--save", str(tmp_path / "save")])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "perturbed  [0] FrameDrop rate=0.3" in text and "[1] Occlusion rate=0.2" in text
    saved = json.loads((tmp_path / "save" / "result.json").read_text())
    frames = saved["metrics"]["frames"]
    assert saved["metrics"]["frames_dropped"] > 0 and saved["metrics"]["ate_rmse"] < 1e-9
    assert [e["name"] for e in saved["perturbations"]] == ["FrameDrop", "Occlusion"]
    assert count_frames(out) == frames + 1
    assert set(tmp_path.iterdir()) == {out, tmp_path / "save"}  # no recording folder left


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--perturb", "[{name: Occlusion, rate: 2}]"], "--perturb"),
        (["--perturb", "[{name: Ocllusion}]"], "did you mean 'Occlusion'"),
        (["--perturb", "missing.yaml"], "missing.yaml: cannot read spec"),
        (["--video", "out.avi"], "name it *.mp4"),
    ],
)
def test_cli_bad_perturbation_or_video_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    code = main(["run", "gt_replay", "synthetic/tunnel", "--duration", "0.5", *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.iterdir())  # nothing written


def test_cli_run_msckf_prints_the_perturbed_result(tmp_path, capsys):
    spec = tmp_path / "spec.yaml"
    spec.write_text("perturbations:\n  - {name: Occlusion, rate: 30 %, dynamics: 5, style: textured, depth: 2}\n")
    assert main(["run", "msckf", "synthetic/tunnel", "--duration", "5", "--perturb", str(spec),
                 "--save", str(tmp_path / "out")]) == 0
    text = capsys.readouterr().out
    saved = json.loads((tmp_path / "out" / "result.json").read_text())
    m = saved["metrics"]
    assert "perturbed  [0] Occlusion rate=0.3 dynamics=5" in text
    assert f"{m['ate_rmse']:.4f} m ({m['ate_pct_path']:.2f} % of path) online" in text
    assert saved["perturbations"] == [{"name": "Occlusion", "rate": 0.3, "dynamics": 5.0, "style": "textured",
                                       "depth": 2.0, "footprint": "auto", "speed": 4.0}]
    # the textured occluder from frame 0: msckf's robust initialiser and front end keep
    # the static scene (issue 19; it used to be poisoned to decimetres here)
    assert not m["failed"] and m["ate_rmse"] < 0.05
    if m["silent_divergence"]:
        assert "SILENTLY" in text
