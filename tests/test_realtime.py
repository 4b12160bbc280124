"""Real-time playback (issue 29, item 3): frames at the sensor clock, a busy estimator misses them.

Semantics on a scripted cost (a known cost per step gives known missed frames), on an
estimator that really burns CPU (the cost is measured), the replay of a record bit for
bit (msckf, sliding_window), the record's round trip, the native worker's CPU report and
the ``vio-gym run --realtime`` option.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from multiprocessing.connection import Connection

import numpy as np
import pytest

from vio_gym.errors import VioGymError
from vio_gym.estimators import make_estimator
from vio_gym.run import run_episode
from vio_gym.run.realtime import RealTime, cpu_clock
from vio_gym.wrappers.testing import tiny_env


class Recording:
    """gt_replay that keeps what it was shown (frame times, IMU rows)."""

    def __init__(self, burn: float = 0.0) -> None:
        self.inner = make_estimator("gt_replay")
        self.burn = burn
        self.seen: list[float] = []
        self.imu: list[np.ndarray] = []
        self.burned: list[float] = []

    def bind_ground_truth(self, gt, calibration) -> None:
        self.inner.bind_ground_truth(gt, calibration)

    def reset(self, calibration, seed=None) -> None:
        self.inner.reset(calibration, seed)

    def step(self, obs):
        c = time.process_time()
        while time.process_time() - c < self.burn:  # a slow estimator: CPU, not sleep
            pass
        self.burned.append(time.process_time() - c)
        self.seen.append(float(obs["t"]))
        self.imu.append(np.array(obs["imu"]))
        return self.inner.step(obs)

    def close(self) -> None:
        self.inner.close()


def _expected(times: np.ndarray, costs: list[float], scale: float, policy: str) -> tuple[list[int], list[int]]:
    """(answered, missed) frame indices, worked out frame by frame from the definitions."""
    answered, missed, free, c = [], [], -np.inf, iter(costs)
    for k, t in enumerate(times):
        if t < free:
            newer = k + 1 < len(times) and times[k + 1] < free
            if policy == "drop" or newer:
                missed.append(k)
                continue
        start = max(t, free)
        free = start + next(c) * scale
        answered.append(k)
    return answered, missed


@pytest.mark.parametrize("policy", ["drop", "latest"])
def test_known_costs_give_known_missed_frames(policy):
    env = tiny_env(frames=30)
    times = env.unwrapped.frame_times  # 20 Hz
    costs = [0.03, 0.12, 0.01, 0.07, 0.26, 0.0, 0.049, 0.051] * 10
    est = Recording()
    r = run_episode(env, est, seed=0, realtime=RealTime(cpu_scale=2.0, policy=policy, costs=tuple(costs)))
    answered, missed = _expected(times, costs, 2.0, policy)
    assert r.record.frame_index.tolist() == answered
    assert r.record.missed.tolist() == missed
    assert r.record.dropped.tolist() == missed  # the env's dropped frames: nothing recorded for them
    assert missed  # the costs do make it miss frames
    assert r.metrics["frames_missed"] == len(missed)
    assert r.metrics["missed_fraction"] == pytest.approx(len(missed) / 30)
    assert r.record.cost.tolist() == costs[: len(answered)]
    assert np.allclose(est.seen, times[answered])
    # the IMU of missed frames reaches the estimator with the next frame it sees
    imu = np.concatenate(est.imu)
    rows = env.unwrapped.sequence.imu
    assert np.array_equal(imu, rows[(rows[:, 0] > times[0] - 0.05) & (rows[:, 0] <= times[answered[-1]])])
    # every answered frame scored as usual (gt_replay: perfect motion between answered frames)
    assert not r.failed and np.nanmax(r.record.error_translation) < 1e-9


def test_latest_delivers_the_newest_frame_late():
    env = tiny_env(frames=12)
    # frame 0 keeps it busy until 0.12 s: frames 1 and 2 arrive meanwhile; 2 is the newest
    r = run_episode(env, Recording(), seed=0, realtime=RealTime(cpu_scale=1.0, policy="latest",
                                                                  costs=(0.12,) + (0.0,) * 11))
    assert r.record.missed.tolist() == [1]
    assert r.record.frame_index.tolist()[:3] == [0, 2, 3]
    # frame 2 arrived at 0.10 s, answered at 0.12 s (its cost is 0): 20 ms late
    assert r.record.latency[1] == pytest.approx(0.02)
    assert r.record.latency[0] == pytest.approx(0.12)
    drop = run_episode(tiny_env(frames=12), Recording(), seed=0,
                       realtime=RealTime(cpu_scale=1.0, policy="drop", costs=(0.12,) + (0.0,) * 11))
    assert drop.record.missed.tolist() == [1, 2]


def test_scale_zero_plays_every_frame_and_records_costs():
    r = run_episode(tiny_env(frames=10), Recording(burn=0.002), seed=0, realtime=RealTime(cpu_scale=0))
    assert r.record.missed.size == 0 and len(r.record) == 10
    assert np.all(r.record.cost >= 0.002 - 1e-4)
    assert r.metrics["cpu_scale"] == 0.0 and r.metrics["frames_missed"] == 0


def test_a_slow_estimator_pays_for_its_measured_cpu_time():
    """A step that burns 80 ms of CPU at 20 Hz cannot see the next frame (drop)."""
    est = Recording(burn=0.08)
    r = run_episode(tiny_env(frames=12), est, seed=0, realtime=RealTime(cpu_scale=1.0))
    cost = r.record.cost
    assert np.all(cost >= np.array(est.burned) - 1e-6)  # the cost is at least the CPU burnt
    answered = r.record.frame_index
    assert np.all(np.diff(answered) >= 2)  # 80 ms > one frame interval: the next frame is missed
    assert r.record.missed.size == 12 - len(r.record)
    # the same estimator without real time sees everything (and pays nothing)
    fast = run_episode(tiny_env(frames=12), Recording(burn=0.08), seed=0)
    assert len(fast.record) == 12 and fast.record.missed.size == 0 and fast.record.realtime is None
    assert np.all(np.isfinite(fast.record.cost))


def test_record_round_trip_and_replay_from_json():
    costs = (0.07, 0.0, 0.11, 0.02) * 8
    r = run_episode(tiny_env(frames=30), Recording(), seed=0, realtime=RealTime(cpu_scale=1.5, policy="latest",
                                                                                  costs=costs))
    d = json.loads(json.dumps(r.to_dict()))
    rec = d["record"]
    assert rec["realtime"] == {"cpu_scale": 1.5, "policy": "latest", "replay": True}
    assert rec["missed"] == r.record.missed.tolist() and rec["cost"] == r.record.cost.tolist()
    assert len(rec["latency"]) == len(rec["t"])
    for source in (d, rec, r, r.record):
        rt = RealTime.replay(source)
        assert (rt.cpu_scale, rt.policy, rt.costs) == (1.5, "latest", tuple(r.record.cost.tolist()))
    again = run_episode(tiny_env(frames=30), Recording(), seed=0, realtime=RealTime.replay(d))
    assert again.record == r.record
    assert again.record.missed.tolist() == r.record.missed.tolist()


def _tunnel():
    from vio_gym.env import VioEnv

    return VioEnv("synthetic/tunnel", sequence_options={"duration": 2.5})


@pytest.mark.parametrize("name", [pytest.param("msckf", marks=pytest.mark.slow), "sliding_window"])
def test_replay_reproduces_a_run_bit_for_bit(name):
    """Measured costs make the run miss frames; their replay from record.json misses the same
    frames and gives the same poses, bit for bit (a deterministic estimator)."""
    first = run_episode(_tunnel(), make_estimator(name), seed=0, realtime=RealTime(cpu_scale=6.0))
    assert first.record.missed.size > 0, "cpu_scale 6 should make it miss frames"
    assert first.record.realtime == {"cpu_scale": 6.0, "policy": "drop", "replay": False}
    saved = json.loads(json.dumps(first.to_dict()))
    again = run_episode(_tunnel(), make_estimator(name), seed=0, realtime=RealTime.replay(saved))
    assert again.record.realtime["replay"] is True
    assert np.array_equal(again.record.missed, first.record.missed)
    assert np.array_equal(again.record.frame_index, first.record.frame_index)
    assert np.array_equal(again.record.status, first.record.status)
    assert np.array_equal(again.record.pose, first.record.pose, equal_nan=True)  # every pose, bit for bit
    assert again.record.cost.tolist() == first.record.cost.tolist()
    assert again.record == first.record
    assert again.metrics["ate_rmse"] == first.metrics["ate_rmse"] or (
        np.isnan(again.metrics["ate_rmse"]) and np.isnan(first.metrics["ate_rmse"]))


def test_bad_settings_are_named():
    with pytest.raises(VioGymError) as e:
        RealTime(cpu_scale=-1)
    assert e.value.field == "realtime.cpu_scale"
    with pytest.raises(VioGymError) as e:
        RealTime(policy="skip")
    assert e.value.field == "realtime.policy"
    with pytest.raises(VioGymError) as e:
        RealTime.from_any({"cpu_scale": 2, "speed": 1})
    assert e.value.field == "realtime.speed"
    assert RealTime.from_any(4) == RealTime(cpu_scale=4.0)
    assert RealTime.from_any({"cpu_scale": 2, "policy": "latest"}).policy == "latest"
    assert RealTime.from_any(None) is None
    with pytest.raises(VioGymError) as e:
        RealTime.replay(run_episode(tiny_env(frames=5), Recording(), seed=0))
    assert e.value.field == "realtime"


def test_whole_recording_estimators_refuse_real_time():
    class Whole:
        def play(self, env, seed=None, options=None):  # pragma: no cover - never called
            raise AssertionError

    with pytest.raises(VioGymError) as e:
        run_episode(tiny_env(frames=5), Whole(), seed=0, realtime=2.0)
    assert e.value.field == "realtime"


class _Burner:
    """A worker handler whose request burns CPU."""

    def burn(self, seconds: float) -> float:
        c = time.process_time()
        while time.process_time() - c < seconds:
            pass
        return seconds


def test_native_worker_reports_its_cpu_time_with_every_answer():
    from vio_gym_adapters.native.worker import serve

    a, b = socket.socketpair()
    parent, child = Connection(a.detach()), Connection(b.detach())
    server = threading.Thread(target=serve, args=(child, _Burner()), daemon=True)
    server.start()
    parent.send(("burn", 0.0))
    status, payload, cpu0 = parent.recv()
    parent.send(("burn", 0.05))
    status, payload, cpu1 = parent.recv()
    assert status == "ok" and payload == 0.05
    assert cpu1 - cpu0 >= 0.05 - 1e-6  # the process's CPU time: the burn is in it
    parent.send(("nope",))
    status, _, cpu2 = parent.recv()
    assert status == "error" and cpu2 >= cpu1
    parent.send(("quit",))
    assert parent.recv()[0] == "ok"
    server.join(5)
    parent.close()
    child.close()


def test_cpu_clock_adds_the_childs_reported_time():
    class Child:
        child_cpu_seconds = 100.0

    assert cpu_clock(Child()) - cpu_clock(object()) == pytest.approx(100.0, abs=0.01)


def test_cli_realtime_option_and_replay(tmp_path, capsys):
    from vio_gym.cli import main

    out = tmp_path / "rt"
    args = ["run", "gt_replay", "synthetic/tunnel", "--duration", "1.0", "--realtime", "3000", "--save", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "realtime   cpu_scale 3000, drop:" in text
    saved = json.loads((out / "result.json").read_text())
    rec = saved["record"]
    assert rec["realtime"]["cpu_scale"] == 3000.0 and rec["missed"]
    assert saved["metrics"]["frames_missed"] == len(rec["missed"])
    again = tmp_path / "again"
    assert main(["run", "gt_replay", "synthetic/tunnel", "--duration", "1.0", "--replay-costs",
                 str(out / "result.json"), "--save", str(again)]) == 0
    assert "(replayed costs)" in capsys.readouterr().out
    rec2 = json.loads((again / "result.json").read_text())["record"]
    assert rec2["missed"] == rec["missed"] and rec2["pose"] == rec["pose"]
    # a policy without a scale, and a negative scale, are refused with the option's name
    assert main(["run", "gt_replay", "synthetic/tunnel", "--realtime-policy", "latest"]) == 2
    assert "--realtime-policy" in capsys.readouterr().err
    assert main(["run", "gt_replay", "synthetic/tunnel", "--cpu-scale", "-2"]) == 2
    assert "--realtime" in capsys.readouterr().err


def test_scenario_key_plays_every_run_in_real_time(tmp_path):
    from vio_gym.errors import ScenarioError
    from vio_gym.sweep.execute import execute_run
    from vio_gym.sweep.scenario import load_scenario

    path = tmp_path / "rt.yaml"
    text = """name: rt
sequences: [{id: synthetic/tunnel, options: {duration: 1.0}}]
estimators: [gt_replay]
realtime: {cpu_scale: 3000, policy: latest}
protocols:
  l: {kind: list, runs: [{label: none, perturbations: []}]}
"""
    path.write_text(text)
    specs = load_scenario(path).expand()
    assert {dict(s.realtime)["policy"] for s in specs} == {"latest"}
    assert specs[0].to_dict()["realtime"] == {"cpu_scale": 3000.0, "policy": "latest"}
    rec = execute_run(specs[0])
    assert rec.status == "ok" and rec.metrics["cpu_scale"] == 3000.0 and rec.metrics["frames_missed"] > 0
    path.write_text(text.replace("policy: latest", "policy: late"))
    with pytest.raises(ScenarioError) as e:
        load_scenario(path)
    assert e.value.field == "realtime.policy"
    path.write_text(text.replace("{cpu_scale: 3000, policy: latest}", "{cpu_scale: 2, costs: [0.1]}"))
    with pytest.raises(ScenarioError) as e:
        load_scenario(path)
    assert e.value.field == "realtime.costs"


def test_a_padded_imu_block_carries_the_missed_frames_samples():
    from vio_gym.env import PaddedImu

    class Counting(Recording):
        def step(self, obs):
            self.imu.append(np.array(obs["imu"])[: int(obs["imu_count"])])
            self.seen.append(float(obs["t"]))
            return self.inner.step({**obs, "imu": self.imu[-1]})

    env = PaddedImu(tiny_env(frames=12), max_n=40)
    est = Counting()
    r = run_episode(env, est, seed=0, realtime=RealTime(cpu_scale=1.0, costs=(0.12,) * 12))
    assert r.record.missed.tolist() == [1, 2, 4, 5, 7, 8, 10, 11]
    rows = env.unwrapped.sequence.imu
    last = env.unwrapped.frame_times[r.record.frame_index[-1]]
    assert np.array_equal(np.concatenate(est.imu), rows[(rows[:, 0] > -0.05) & (rows[:, 0] <= last)])
    small = PaddedImu(tiny_env(frames=12), max_n=14)  # one frame's 10 samples fit, three do not
    with pytest.raises(VioGymError) as e:
        run_episode(small, Counting(), seed=0, realtime=RealTime(cpu_scale=1.0, costs=(0.12,) * 12))
    assert e.value.field == "realtime"
