"""Every perturbation wrapper honours a schedule: before onset the data are the
unperturbed data, after onset a measurement wrapper's are the constant wrapper's, a
belief wrapper scheduled mid-run changes the world (the data) under the nominal belief,
with the sign of the constant belief error; unscheduled wrappers are what they were."""

from __future__ import annotations

import numpy as np
import pytest

from vio_gym.data.memory import ArraySequence
from vio_gym.env import VioEnv
from vio_gym.errors import PerturbationError
from vio_gym.wrappers import PERTURBATIONS, perturb, perturbation_spec
from vio_gym.wrappers.schedule import LiveSchedule, events_of, schedule_of
from vio_gym.wrappers.testing import rollout, tiny_env, tiny_sequence

ONSET = 0.5  # s; tiny_env has 20 frames at 20 Hz, t = 0 ... 0.95 s
DT = 0.05

#: (name, level arguments, what after onset equals: "constant", or a spec entry)
CASES = [
    ("ImuBias", {"sensor": "accel", "x": 0.4, "axis": "z"}, "constant"),
    ("ImuNoise", {"sensor": "gyro", "x": 1.0}, "constant"),
    ("ImuNoise", {"sensor": "gyro", "x": -1.0, "target": "belief"}, "world"),
    ("TimeOffset", {"offset": 0.005}, "constant"),
    ("TimeOffset", {"offset": 0.005, "target": "belief"}, {"name": "TimeOffset", "offset": -0.005}),
    ("ImuGap", {"duration": 0.2}, "gap"),
    ("Photometric", {"brightness": -40.0, "gamma": 1.5}, "constant"),
    ("ImageNoise", {"sigma": 8.0}, "constant"),
    ("MotionBlur", {"length": 9.0}, "constant"),
    ("FrameDrop", {"rate": 0.5}, "drops"),
    ("Occlusion", {"rate": 0.3, "dynamics": 2.0, "style": "black"}, "constant"),
    ("Occlusion", {"rate": 0.3, "dynamics": 2.0, "style": "matched"}, "constant"),
    ("ExtrinsicRotationError", {"angle": 2.0, "axis": "y"}, "world"),
    ("FocalLengthError", {"scale": 1.05}, "world"),
    ("PrincipalPointError", {"offset": 3.0, "direction": "u"}, "world"),
    ("DistortionError", {"scale": 2.0}, "world"),
]


def _frames(spec, seed=3):
    env = perturb(tiny_env(), spec) if spec else tiny_env()
    obs, info = rollout(env, seed=seed)
    return obs, info


def _same(a, b) -> bool:
    return all(np.array_equal(a[k], b[k]) and a[k].dtype == b[k].dtype for k in ("cam0", "cam1", "imu", "t"))


def test_every_wrapper_has_a_case():
    assert {name for name, _, _ in CASES} | {"ExtrinsicTranslationError"} == set(PERTURBATIONS)


@pytest.mark.parametrize("name, args, after", CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)])
def test_step_at_onset(name, args, after):
    clean, clean_info = _frames(None)
    const, const_info = _frames([{"name": name, **args}])
    sched, info = _frames([{"name": name, **args, "at": f"{ONSET} s"}])
    # the belief is handed out once, nominal, when the error is scheduled
    assert info["calibration"] == clean_info["calibration"]
    if after == "drops":
        assert len(sched) < len(clean)
        assert all(_same(a, b) for a, b in zip(sched, clean) if float(a["t"]) < ONSET - DT)
        return
    assert len(sched) == len(clean)
    before = [k for k, o in enumerate(clean) if float(o["t"]) < ONSET - 1e-9]
    later = [k for k, o in enumerate(clean) if float(o["t"]) >= ONSET + 2 * DT - 1e-9][:-1]
    for k in before:
        assert _same(sched[k], clean[k]), (name, k)
    if after == "constant":
        for k in later:
            assert _same(sched[k], const[k]), (name, k)
    elif after == "gap":
        rows = np.concatenate([o["imu"] for o in sched])
        assert not np.any((rows[:, 0] >= ONSET) & (rows[:, 0] < ONSET + 0.2))
        assert np.any(rows[:, 0] >= ONSET + 0.2)
    elif after == "world":
        assert all(not _same(sched[k], clean[k]) for k in later), name
    else:
        other, _ = _frames([after])
        for k in later:
            assert _same(sched[k], other[k]), (name, k)


@pytest.mark.parametrize("name, args", [
    ("Photometric", {"brightness": 30.0}),
    ("Occlusion", {"rate": 0.2, "style": "textured"}), ("ImageNoise", {"sigma": 5.0}),
    ("ExtrinsicRotationError", {"angle": 1.0, "axis": "x", "mode": "per_camera"}),
])
def test_window_ends(name, args):
    clean, _ = _frames(None)
    sched, _ = _frames([{"name": name, **args, "at": 0.3, "for": "200 ms"}])
    for k, o in enumerate(clean):
        t = float(o["t"])
        inside = 0.3 - 1e-9 <= t < 0.5 - 1e-9
        assert _same(sched[k], o) != inside, (name, k, t)


def test_an_imu_window_acts_on_the_samples_inside_it():
    clean, _ = _frames(None)
    sched, _ = _frames([{"name": "ImuBias", "sensor": "gyro", "magnitude": 0.1, "axis": "y", "at": 0.3,
                         "for": "200 ms"}])
    rows = np.concatenate([o["imu"] for o in sched])
    added = rows[:, 2] - np.concatenate([o["imu"] for o in clean])[:, 2]
    inside = (rows[:, 0] >= 0.3 - 1e-9) & (rows[:, 0] < 0.5 - 1e-9)
    assert np.all(added[inside] == 0.1) and np.all(added[~inside] == 0.0) and inside.sum() == 40


def test_ramps_are_monotone():
    clean, _ = _frames(None)
    up, _ = _frames([{"name": "ImuBias", "sensor": "accel", "magnitude": 1.0, "axis": "x", "ramp": [0.2, 0.7]}])
    added = np.concatenate([u["imu"][:, 4] - c["imu"][:, 4] for u, c in zip(up, clean)])
    assert added[0] == 0.0 and added[-1] == 1.0 and np.all(np.diff(added) >= 0) and 0 < added[len(added) // 2] < 1
    dark, _ = _frames([{"name": "Photometric", "brightness": -100.0,
                        "ramp": {"start": 0.0, "end": 0.9, "from": 1, "to": 0}}], seed=0)
    light, _ = _frames(None, seed=0)
    loss = [float(c["cam0"].mean()) - float(d["cam0"].mean()) for c, d in zip(light, dark)]
    assert loss[0] > 50 and loss[-1] == 0.0 and np.all(np.diff(loss) <= 1e-9)
    cover, _ = _frames([{"name": "Occlusion", "rate": 0.5, "style": "black", "ramp": [0.0, 0.95]}])
    frac = [float(((o["cam0"] == 0) & (c["cam0"] != 0)).mean()) for o, c in zip(cover, clean)]
    assert frac[0] == 0.0 and 0.45 < frac[-1] < 0.55 and np.all(np.diff(frac) >= -0.01)


def test_same_seed_same_scheduled_data_bit_for_bit():
    spec = [{"name": "ImuNoise", "sensor": "accel", "x": 1.0, "random_walk": 0.01, "ramp": [0.1, 0.6]},
            {"name": "Occlusion", "rate": 0.4, "style": "noise", "at": 0.2, "pulses": {"period": 0.2,
             "width": 0.1, "count": 3}},
            {"name": "ImageNoise", "sigma": 6.0, "steps": [[0.1, 0.5], [0.4, 1.0]]},
            {"name": "FrameDrop", "rate": 0.3, "at": 0.4}]
    a, _ = _frames(spec, seed=7)
    b, _ = _frames(spec, seed=7)
    assert len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    c, _ = _frames(spec, seed=8)
    assert not all(_same(x, y) for x, y in zip(a, c))


def test_unscheduled_wrappers_record_what_they_did():
    env = perturb(tiny_env(), [{"name": "ImuBias", "x": 0.2}, {"name": "Occlusion", "rate": 0.3}])
    assert all("schedule" not in w for w in perturbation_spec(env))
    assert "schedule" not in env._saved_kwargs and schedule_of(env).constant
    assert events_of(env) == []


def test_spec_grammar_round_trip_and_events():
    spec = [{"name": "ExtrinsicRotationError", "angle": 1.5, "at": "10 s"},
            {"Occlusion": {"rate": "60 %", "dynamics": 5, "at": "8 s", "for": "3 s"}},
            {"name": "ImuBias", "sensor": "accel", "x": 0.4, "ramp": ["5 s", "20 s"]},
            {"name": "ImageNoise", "sigma": 8, "profile": [["1 s", 0], ["2 s", "4 DN"], ["3 s", 1]]}]
    env = perturb(tiny_env(), spec)
    out = perturbation_spec(env)
    assert out[0]["at"] == 10.0 and out[1]["for"] == 3.0 and out[2]["ramp"] == [5.0, 20.0]
    assert out[3]["profile"] == [[1.0, 0.0], [2.0, 0.5], [3.0, 1.0]]
    again = perturb(tiny_env(), out)
    assert perturbation_spec(again) == out
    events = events_of(env)
    assert [(e.wrapper, e.position, e.kind, e.start, e.end, e.models) for e in events] == [
        ("ExtrinsicRotationError", 0, "step", 10.0, None, "world"),
        ("Occlusion", 1, "window", 8.0, 11.0, "measurement"),
        ("ImuBias", 2, "ramp", 5.0, None, "measurement"),
        ("ImageNoise", 3, "profile", 1.0, None, "measurement")]
    assert events[0].label() == "ExtrinsicRotationError angle 1.5 deg at 10 s"
    assert events[1].level == 0.6 and events[2].argument == "magnitude"
    # the schedule is a recorded constructor argument (gymnasium's env.spec rebuilds it)
    assert env._saved_kwargs["schedule"] == {"profile": [[1.0, 0.0], [2.0, 0.5], [3.0, 1.0]]}


@pytest.mark.parametrize("entry, field", [
    ({"name": "Occlusion", "rate": 0.3, "at": "soon"}, "[0] Occlusion.at"),
    ({"name": "ImuBias", "x": 0.2, "ramp": [5, 1]}, "[0] ImuBias.ramp"),
    ({"name": "Occlusion", "rate": 0.3, "pulses": {"period": "1 s", "width": "2 s", "count": 2}},
     "[0] Occlusion.pulses.width"),
    ({"name": "ImageNoise", "sigma": 8, "profile": [[0, "9 DN"]]}, "[0] ImageNoise.profile[0]"),
    ({"name": "ImageNoise", "sigma": 8, "profile": [[0, "4 px"]]}, "[0] ImageNoise.profile[0]"),
    ({"name": "ImageNoise", "sigma": 8, "at": 1, "schedule": {"at": 2}}, "[0] ImageNoise.schedule"),
    ({"name": "ImageNoise", "sigma": 8, "schedule": [1, 2]}, "[0] ImageNoise.schedule"),
    ({"name": "ImuNoise", "x": 1, "target": "belief", "at": 1}, "[0] ImuNoise.x"),
])
def test_grammar_errors_name_entry_and_key(entry, field):
    with pytest.raises(PerturbationError) as exc:
        perturb(tiny_env(), [entry])
    assert exc.value.field == field, str(exc.value)
    assert "\n" not in str(exc.value)


def test_yaml_file_and_cli_string(tmp_path):
    from vio_gym.cli.run import spec_argument

    path = tmp_path / "spec.yaml"
    path.write_text("perturbations:\n  - {name: Occlusion, rate: 60 %, dynamics: 5, at: 8 s, for: 3 s}\n"
                    "  - {name: ImuBias, sensor: accel, x: 0.4, ramp: [5 s, 20 s]}\n", encoding="utf-8")
    from_file = perturbation_spec(perturb(tiny_env(), str(path)))
    from_cli = perturbation_spec(perturb(tiny_env(), spec_argument(
        "[{name: Occlusion, rate: 60 %, dynamics: 5, at: 8 s, for: 3 s},"
        " {name: ImuBias, sensor: accel, x: 0.4, ramp: [5 s, 20 s]}]")))
    assert from_file == from_cli and from_file[0]["at"] == 8.0 and from_file[1]["ramp"] == [5.0, 20.0]
    bad = tmp_path / "bad.yaml"
    bad.write_text("- {name: Occlusion, rate: 0.3, for: -1 s}\n", encoding="utf-8")
    with pytest.raises(PerturbationError) as exc:
        perturb(tiny_env(), str(bad))
    assert exc.value.field == "[0] Occlusion.for" and exc.value.file == str(bad)


def test_live_schedule_sets_the_following_frames():
    live = LiveSchedule()
    env = PERTURBATIONS["ImuBias"](tiny_env(), sensor="accel", magnitude=0.5, axis="x", schedule=live)
    clean, _ = _frames(None)
    obs, _ = env.reset(seed=3)
    from vio_gym.wrappers.testing import truth_action

    seen = [obs]
    for k in range(1, 10):
        if k == 5:
            live.set(1.0, from_time=float(seen[-1]["t"]) + DT / 2)  # from the next frame's samples
        obs, *_ = env.step(truth_action(env, float(seen[-1]["t"])))
        seen.append(obs)
    added = [float((s["imu"][:, 4] - c["imu"][:, 4]).max()) for s, c in zip(seen, clean)]
    assert added[:5] == [0.0] * 5 and added[5] == 0.5 and added[9] == 0.5
    (ev,) = events_of(env)
    assert ev.kind == "profile" and ev.start == pytest.approx(0.225)
    assert perturbation_spec(env)[0]["steps"] == [[0.0, 0.0], [pytest.approx(0.225), 1.0]]


def test_translation_without_geometry_says_why():
    env = perturb(tiny_env(), [{"name": "ExtrinsicTranslationError", "offset": 2.0, "at": 0.5}])
    with pytest.raises(PerturbationError, match="re-rendered from the scene.*no geometry") as exc:
        env.reset(seed=0)
    assert exc.value.field == "[0] ExtrinsicTranslationError"


# -- the sign of a belief error scheduled as a change of the world ------------------------


def _blob_env(u0: float, v0: float) -> VioEnv:
    """tiny_sequence at 320 x 240 whose images are one bright Gaussian spot at (u0, v0)."""
    seq = tiny_sequence(frames=6, width=320, height=240)
    v, u = np.mgrid[0:240, 0:320]
    spot = np.rint(250.0 * np.exp(-((u - u0) ** 2 + (v - v0) ** 2) / (2 * 3.0**2))).astype(np.uint8)
    frames = np.broadcast_to(spot, (6, 2, 240, 320)).copy()
    return VioEnv(ArraySequence(seq.frame_times, frames, seq.imu, seq.calibration, seq.ground_truth))


def _centroid(img: np.ndarray) -> np.ndarray:
    w = img.astype(np.float64)
    w[w < 40] = 0
    v, u = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    return np.array([(u * w).sum() / w.sum(), (v * w).sum() / w.sum()])


def _bearing(cam, uv: np.ndarray) -> np.ndarray:
    """The unit body-frame bearing ``cam`` gives pixel ``uv`` (as an estimator unprojects)."""
    xy = cam.undistort_points(uv[None])[0]
    b = cam.T_B_C[:3, :3] @ np.array([xy[0], xy[1], 1.0])
    return b / np.linalg.norm(b)


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


@pytest.mark.parametrize("entry, exact", [
    ({"name": "ExtrinsicRotationError", "angle": 2.0, "axis": "y", "mode": "per_camera"}, True),
    ({"name": "ExtrinsicRotationError", "angle": -1.5, "axis": [1, 1, 0]}, True),
    ({"name": "FocalLengthError", "scale": 1.06}, True),
    ({"name": "PrincipalPointError", "offset": 6.0, "direction": "v"}, True),
    ({"name": "DistortionError", "scale": 1.5}, False),
])
def test_a_world_change_shows_the_estimator_the_inconsistency_of_the_belief_error(entry, exact):
    """The bearing an estimator gives the spot it sees (unprojecting with what it
    believes) must be the same under the constant belief error (a true image, a wrong
    calibration) and under the scheduled world change after onset (a changed image, the
    nominal calibration): the sign and size of the error are the belief error's."""
    u0 = np.array([250.0, 60.0])  # off-centre, so distortion and focal errors show
    const = perturb(_blob_env(*u0), [entry])
    _, info = const.reset(seed=0)
    true_cam = const.true_calibration.cameras[0]
    truth = _bearing(true_cam, u0)
    believed = _bearing(info["calibration"].cameras[0], u0)

    world = perturb(_blob_env(*u0), [{**entry, "at": 0.1}])
    obs, info = world.reset(seed=0)
    assert info["calibration"].cameras[0] == true_cam  # the belief stays nominal
    from vio_gym.wrappers.testing import truth_action

    for _ in range(3):
        obs, *_ = world.step(truth_action(world, float(obs["t"])))
    seen = _bearing(true_cam, _centroid(obs["cam0"]))
    error = _angle(believed, truth)
    assert error > 0.3
    # the spot's centroid is good to ~0.05 px (0.02 deg at 160 px focal)
    assert _angle(seen, believed) < (0.03 if exact else 0.03 + 0.1 * error), (error, _angle(seen, believed))


def test_a_scheduled_occluder_reports_where_it_drew():
    env = perturb(tiny_env(), [{"name": "Occlusion", "rate": 0.4, "style": "black",
                                "steps": [[0.2, 0.5], [0.4, 1.0], [0.6, 0.0]]}])
    obs, _ = env.reset(seed=0)
    from vio_gym.wrappers.testing import truth_action

    shares = []
    for _ in range(15):
        shares.append((float(obs["t"]), float(env.occluder_mask(0).mean()), len(env.outlines())))
        obs, *_ = env.step(truth_action(env, float(obs["t"])))
    for t, share, outlines in shares:
        want = 0.0 if t < 0.2 - 1e-9 or t >= 0.6 - 1e-9 else (0.2 if t < 0.4 - 1e-9 else 0.4)
        assert abs(share - want) < 0.01, (t, share)
        assert outlines == (2 if want else 0)


def test_vio_gym_run_prints_each_scheduled_event_with_its_outcome(capsys):
    """The run summary has one ``event`` line per scheduled event: the ground-truth replay
    is untouched by a bias step, so the event is unaffected with no error growth."""
    from vio_gym.cli import main

    spec = '{"name": "ImuBias", "sensor": "accel", "magnitude": 0.3, "at": "0.5 s"}'
    assert main(["run", "gt_replay", "synthetic/tunnel", "--duration", "3.0", "--perturb", spec]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("event")]
    assert len(lines) == 1
    assert "ImuBias magnitude 0.3 m/s^2 at 0.5 s: unaffected; error growth 0.0000 m after 2 s" in lines[0]
