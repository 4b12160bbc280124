"""Output options replace only files vio_gym can prove it wrote (``run --save``,
``report --to``, ``card --out``, ``run --video``) unless ``--overwrite``, and make no
missing parent folder outside the current folder."""

from __future__ import annotations

import json

import pytest
import yaml

from vio_gym.cli import main
from vio_gym.output_folder import MANIFEST, read_manifest

RUN = ["run", "gt_replay", "synthetic/straight", "--duration", "0.2"]


def _one_error(capsys, *needles: str) -> str:
    cap = capsys.readouterr()
    err = cap.err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("vio-gym: error: "), err
    for n in needles:
        assert n in err, err
    return err


def test_run_save_keeps_a_users_result_json(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "result.json").write_text('{"my": "experiment"}')
    assert main([*RUN, "--save", str(out)]) == 2
    _one_error(capsys, "result.json", "--overwrite")
    assert (out / "result.json").read_text() == '{"my": "experiment"}'
    assert sorted(p.name for p in out.iterdir()) == ["result.json"]


def test_run_save_replaces_its_own_files_and_with_overwrite_the_users(tmp_path, capsys):
    out = tmp_path / "save"
    assert main([*RUN, "--save", str(out)]) == 0
    assert set(read_manifest(out)) >= {"result.json", "online.tum"}
    assert main([*RUN, "--seed", "1", "--save", str(out)]) == 0  # its own, unchanged: replaced
    assert json.loads((out / "result.json").read_text())["seed"] == 1
    (out / "online.tum").write_text("# my edited trajectory\n")  # the user's now
    capsys.readouterr()
    assert main([*RUN, "--save", str(out)]) == 2
    _one_error(capsys, "online.tum", "changed since")
    assert (out / "online.tum").read_text() == "# my edited trajectory\n"
    assert main([*RUN, "--save", str(out), "--overwrite"]) == 0
    assert (out / "online.tum").read_text() != "# my edited trajectory\n"
    assert main([*RUN, "--save", str(out)]) == 0  # listed again with its new hash


def test_a_manifest_of_another_folder_proves_nothing_for_run_save(tmp_path, capsys):
    out = tmp_path / "save"
    assert main([*RUN, "--save", str(out)]) == 0
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / MANIFEST).write_bytes((out / MANIFEST).read_bytes())  # same names listed, not these files
    (mine / "result.json").write_text('{"my": "experiment"}')
    capsys.readouterr()
    assert main([*RUN, "--save", str(mine)]) == 2
    _one_error(capsys, "result.json")
    assert (mine / "result.json").read_text() == '{"my": "experiment"}'


def test_run_video_keeps_a_users_file(tmp_path, capsys):
    pytest.importorskip("imageio_ffmpeg")
    video = tmp_path / "holiday.mp4"
    video.write_bytes(b"my holiday video")
    assert main([*RUN, "--video", str(video)]) == 2
    _one_error(capsys, "holiday.mp4", "--overwrite")
    assert video.read_bytes() == b"my holiday video"


@pytest.mark.parametrize("argv", [
    lambda far: [*RUN, "--save", str(far / "save")],
    lambda far: [*RUN, "--video", str(far / "v.mp4")],
    lambda far: ["export", "synthetic/straight", str(far / "euroc"), "-o", "duration=0.2"],
    lambda far: ["synth", "straight", "--out", str(far / "seq"), "--duration", "0.2", "-q"],
    lambda far: ["eval", "gt.tum", "est.tum", "--plot", str(far / "fig.png")],
    lambda far: ["compare", "base", "new", "--json", str(far / "c.json")],
    lambda far: ["results", "results", "--csv", str(far / "t.csv")],
    lambda far: ["sensitivity", "results", "--json", str(far / "s.json")],
    lambda far: ["sensitivity", "results", "--to", str(far / "plots")],
    lambda far: ["search", "threshold", "--estimator", "gt_replay", "--axis", "ExtrinsicRotationError.angle",
                 "--limit", "2", "--json", str(far / "th.json")],
], ids=["run-save", "run-video", "export", "synth", "eval-plot", "compare-json", "results-csv", "sensitivity-json",
        "sensitivity-to", "search-json"])
def test_no_missing_parent_is_made_outside_the_current_folder(tmp_path, monkeypatch, capsys, argv):
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    far = tmp_path / "elsewhere" / "deep"
    assert main(argv(far)) == 2
    _one_error(capsys, "create it first")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["here"] and list(here.iterdir()) == []


def test_a_missing_parent_inside_the_current_folder_is_made(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main([*RUN, "--save", "runs/today/a"]) == 0
    assert (tmp_path / "runs" / "today" / "a" / "result.json").is_file()


# -- report and cards of a tiny sweep ------------------------------------------------------

@pytest.fixture(scope="module")
def store(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ownership_sweep")
    scenario = tmp / "tiny.yaml"
    scenario.write_text(yaml.safe_dump({
        "name": "tiny", "sequences": [{"id": "synthetic/straight", "options": {"duration": 0.5}}],
        "estimators": ["gt_replay"], "seeds": [0], "failure_rule": {"lost_timeout": 1.0}, "timeout": 120,
        "baseline": True, "levels": "paper",
        "protocols": {"oat": {"kind": "oat", "parameters": {"b_a": {"levels": [0.0, 1.0]}}}}}))
    out = tmp / "results"
    assert main(["sweep", str(scenario), "--out", str(out), "--quiet"]) == 0
    return out


@pytest.mark.slow
def test_report_to_keeps_a_users_index_html(store, tmp_path, capsys):
    site = tmp_path / "site"
    site.mkdir()
    (site / "index.html").write_text("<h1>my homepage</h1>")
    assert main(["report", str(store), "--to", str(site)]) == 2
    _one_error(capsys, "index.html", "--overwrite")
    assert (site / "index.html").read_text() == "<h1>my homepage</h1>"
    assert sorted(p.name for p in site.iterdir()) == ["index.html"]
    # its own folder: written, written again, an edit of the user's stops it, --overwrite replaces
    rep = tmp_path / "rep"
    assert main(["report", str(store), "--to", str(rep)]) == 0
    assert {"index.html", "results.csv"} <= set(read_manifest(rep))
    assert main(["report", str(store), "--to", str(rep)]) == 0
    (rep / "results.csv").write_text("mine\n")
    capsys.readouterr()
    assert main(["report", str(store), "--to", str(rep)]) == 2
    _one_error(capsys, "results.csv")
    assert (rep / "results.csv").read_text() == "mine\n"
    assert main(["report", str(store), "--to", str(rep), "--overwrite"]) == 0
    assert (rep / "results.csv").read_text() != "mine\n"


@pytest.mark.slow
def test_card_out_keeps_a_users_files(store, tmp_path, capsys):
    site = tmp_path / "site"
    site.mkdir()
    (site / "index.html").write_text("<h1>my homepage</h1>")
    assert main(["card", str(store), "--out", str(site)]) == 2
    _one_error(capsys, "index.html", "--overwrite")
    assert sorted(p.name for p in site.iterdir()) == ["index.html"]  # nothing written before the refusal
    cards = tmp_path / "cards"
    assert main(["card", str(store), "--out", str(cards)]) == 0
    assert main(["card", str(store), "--out", str(cards)]) == 0
    assert "index.html" in read_manifest(cards)
    assert main(["card", str(store), "--out", str(site), "--overwrite"]) == 0
    assert (site / "index.html").read_text() != "<h1>my homepage</h1>"
