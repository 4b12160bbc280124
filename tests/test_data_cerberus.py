"""CERBERUS: segment cutting by ground-truth speed, the seq0..seq7 catalog over an archive layout."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from data_helpers import T0_NS, tiny_sequence
from scipy.spatial.transform import Rotation

from vio_gym.data import cerberus, open_sequence
from vio_gym.data.cerberus import SegmentRule, cut_segments, select_sequences
from vio_gym.data.export import export_bag
from vio_gym.data.sevensense import write_sevensense
from vio_gym.errors import SequenceError
from vio_gym.geometry import make_T
from vio_gym.trajectory import Trajectory


def mission_gt(pattern: list[tuple[float, float]], t0: float = 1000.0, rate: float = 10.0) -> Trajectory:
    """A walk along x: ``[(duration s, speed m/s), ...]`` sampled at ``rate`` Hz (LiDAR-like)."""
    t = [t0]
    x = [0.0]
    for dur, v in pattern:
        n = int(round(dur * rate))
        for _ in range(n):
            t.append(t[-1] + 1 / rate)
            x.append(x[-1] + v / rate)
    t = np.array(t)
    T = np.stack([make_T(Rotation.identity(), [xi, 0.0, 0.0]) for xi in x])
    return Trajectory(t, T)


def test_cut_segments_bridges_pauses_and_drops_short_runs():
    gt = mission_gt([(30, 0.0), (100, 0.5), (3, 0.0), (50, 0.5), (40, 0.0), (20, 0.6), (30, 0.0), (90, 0.4)])
    segs = cut_segments(gt, SegmentRule(min_speed=0.15, smooth=2.0, max_gap=5.0, min_duration=60.0, max_duration=None))
    assert len(segs) == 2
    a, b = segs
    assert a.t0 == pytest.approx(1030, abs=1.5) and a.t1 == pytest.approx(1183, abs=1.5)  # 3 s pause bridged
    assert b.duration == pytest.approx(90, abs=2.0)  # the 20 s burst is dropped
    assert a.mean_speed == pytest.approx(150 * 0.5 / 153, rel=0.03)
    capped = cut_segments(gt, SegmentRule(max_duration=120.0))
    assert capped[0].duration == pytest.approx(120.0)


def test_select_sequences_takes_two_longest_per_robot_in_time_order():
    from vio_gym.data.cerberus import Segment

    segs = {"r2": [Segment(0, 70, 1, 1, "r2"), Segment(100, 300, 1, 1, "r2"), Segment(400, 480, 1, 1, "r2")],
            "r1": [Segment(5, 100, 1, 1, "r1")]}
    chosen = select_sequences(segs)
    assert [(s.robot, s.t0) for s in chosen] == [("r1", 5), ("r2", 100), ("r2", 400)]


def test_archive_not_configured_says_how(monkeypatch, tmp_path):
    monkeypatch.delenv("VIO_GYM_CERBERUS", raising=False)
    monkeypatch.setenv("VIO_GYM_CONFIG", str(tmp_path / "none.yaml"))
    with pytest.raises(SequenceError, match="VIO_GYM_CERBERUS"):
        open_sequence("cerberus/seq0")
    assert cerberus.sequence_names() == [f"seq{i}" for i in range(8)]


@pytest.fixture
def archive(tmp_path):
    """A two-robot archive in the discovered layout: sensor bag, CompSLAM_post TUM, Sevensense YAML."""
    root = tmp_path / "cerberus"
    for k, robot in enumerate(("anymal_c1", "anymal_c2")):
        d = root / robot
        d.mkdir(parents=True)
        seq = tiny_sequence(n=40, seed=k)
        export_bag(seq, d / f"{robot}_alphasense.bag", sidecar=False, ground_truth_topic=None)
        write_sevensense(seq.calibration, d / "alphasense_calibration.yaml")
        t0 = T0_NS / 1e9
        # still 0.4 s, walk 1.2 s, still 0.3 s (scaled-down mission; the rule is scaled to match)
        mission_gt([(0.4, 0.0), (1.2, 0.5), (0.4, 0.0)], t0=t0 - 0.3, rate=50).to_tum(d / "compslam_post_gt.tum")
    return root


def test_catalog_opens_segments_from_the_archive(archive, monkeypatch):
    monkeypatch.setenv("VIO_GYM_CERBERUS", str(archive))
    rule = {"min_speed": 0.2, "smooth": 0.1, "max_gap": 0.1, "min_duration": 0.5, "max_duration": None}
    seq = open_sequence("cerberus/seq1", rule=rule)
    assert seq.id == "cerberus/seq1"
    entries = cerberus.catalog(rule=SegmentRule(**rule))
    assert [m.robot for m, _ in entries] == ["anymal_c1", "anymal_c2"]
    seg = entries[1][1]
    assert seq.frame_times[0] >= seg.t0 - 1e-9 and seq.frame_times[-1] <= seg.t1 + 1e-9
    assert 15 <= len(seq) <= 26  # ~1.2 s of 20 Hz frames
    assert seq.calibration.cameras[0].distortion_model == "radtan"
    with pytest.raises(SequenceError, match="only 2 active segments"):
        open_sequence("cerberus/seq5", rule=rule)


def test_cli_segments(archive, tmp_path):
    gt = archive / "anymal_c1" / "compslam_post_gt.tum"
    out = subprocess.run([sys.executable, "-m", "vio_gym.cli", "cerberus", "segments", "--gt", str(gt),
                          "--min-speed", "0.2", "--smooth", "0.1", "--max-gap", "0.1", "--min-duration", "0.5", "--json"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    assert len(rep["catalog"]) == 1 and rep["catalog"][0]["name"] == "cerberus/seq0"
    assert rep["catalog"][0]["duration"] == pytest.approx(1.2, abs=0.1)
    table = subprocess.run([sys.executable, "-m", "vio_gym.cli", "cerberus", "segments", "--archive", str(archive),
                            "--min-speed", "0.2", "--smooth", "0.1", "--max-gap", "0.1", "--min-duration", "0.5"],
                           capture_output=True, text=True, timeout=120)
    assert table.returncode == 0 and "2 sequences" in table.stdout and "anymal_c2" in table.stdout


def test_unknown_segment_rule_key_is_named():
    with pytest.raises(SequenceError) as exc:
        open_sequence("cerberus/seq0", rule={"min_sped": 0.2})
    assert exc.value.field == "rule" and "min_sped" in exc.value.message and "min_speed" in exc.value.message


def test_a_rule_that_cuts_nothing_says_the_longest_stretch_and_how_to_scale_it(archive, monkeypatch):
    """The 60 s rule on a short recording: `segments` prints no sequence and says why (the
    longest active stretch against min_duration); opening seq0 is one error saying the same."""
    monkeypatch.setenv("VIO_GYM_CERBERUS", str(archive))
    table = subprocess.run([sys.executable, "-m", "vio_gym.cli", "cerberus", "segments", "--archive", str(archive),
                            "--smooth", "0.1", "--max-gap", "0.1"], capture_output=True, text=True, timeout=120)
    assert table.returncode == 0, table.stderr
    assert "0 sequences" in table.stdout
    note = table.stdout.splitlines()[-1]
    assert note.startswith("no segment: the longest active stretch is 1.") and "min_duration is 60 s" in note
    assert "--min-duration" in note
    rep = json.loads(subprocess.run([sys.executable, "-m", "vio_gym.cli", "cerberus", "segments", "--archive",
                                     str(archive), "--smooth", "0.1", "--max-gap", "0.1", "--json"],
                                    capture_output=True, text=True, timeout=120).stdout)
    assert rep["catalog"] == [] and rep["note"] == note
    with pytest.raises(SequenceError) as exc:
        open_sequence("cerberus/seq0", rule={"smooth": 0.1, "max_gap": 0.1})
    msg = exc.value.message
    assert "only 0 active segments" in msg and "longest active stretch is 1." in msg and "rule=" in msg
    assert exc.value.field == "sequence"
    # a rule nothing moves under says that instead
    from vio_gym.data.cerberus import shortfall

    gt = mission_gt([(10, 0.0)])
    assert "no ground-truth pose moves at 0.15 m/s" in shortfall({"r": gt})
    assert shortfall({"r": mission_gt([(5, 0.0), (20, 0.5)])}, SegmentRule(min_duration=30)).startswith(
        "the longest active stretch is 2")
