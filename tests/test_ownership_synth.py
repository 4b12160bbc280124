"""``vio-gym synth --force`` deletes only the files its manifest lists with their hashes:
a user's additions and edits stay, a copied manifest makes no folder deletable, and no
missing parent folder is made outside the current folder."""

from __future__ import annotations

import json
import shutil

from vio_gym.cli import main
from vio_gym.output_folder import MANIFEST, read_manifest, remove_owned, survey

SYNTH = ["synth", "straight", "--duration", "0.2", "-q"]


def _one_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("vio-gym: error: "), err
    return err


def test_the_manifest_lists_every_file_with_its_hash(tmp_path):
    out = tmp_path / "seq"
    assert main([*SYNTH, "--out", str(out)]) == 0
    listed = read_manifest(out)
    files = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file() and p.name != MANIFEST)
    assert sorted(listed) == files and "cam0/000000.png" in listed and "calibration.yaml" in listed
    assert all(len(r["sha256"]) == 64 for r in listed.values())


def test_force_keeps_a_file_the_user_added_to_a_folder_synth_wrote(tmp_path, capsys):
    out = tmp_path / "seq"
    assert main([*SYNTH, "--out", str(out)]) == 0
    capsys.readouterr()
    (out / "notes.txt").write_text("my notes")
    (out / "cam0" / "mine.png").write_bytes(b"not vio-gym's")
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    assert main([*SYNTH, "--out", str(out), "--force"]) == 2
    assert "not written by vio-gym" in _one_error(capsys)
    assert (out / "notes.txt").read_text() == "my notes" and (out / "cam0" / "mine.png").read_bytes() == b"not vio-gym's"
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before  # nothing deleted, nothing left beside
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


def test_force_keeps_a_file_the_user_edited(tmp_path, capsys):
    out = tmp_path / "seq"
    assert main([*SYNTH, "--out", str(out)]) == 0
    capsys.readouterr()
    (out / "calibration.yaml").write_text("# my own rig\n")
    assert main([*SYNTH, "--out", str(out), "--force"]) == 2
    assert "changed since vio-gym wrote it" in _one_error(capsys)
    assert (out / "calibration.yaml").read_text() == "# my own rig\n"


def test_a_copied_manifest_makes_no_folder_deletable(tmp_path, capsys):
    seq = tmp_path / "seq"
    assert main([*SYNTH, "--out", str(seq)]) == 0
    capsys.readouterr()
    mine = tmp_path / "mine"
    (mine / "cam0").mkdir(parents=True)
    (mine / "cam0" / "000000.png").write_bytes(b"my photo")  # a listed name, the user's content
    (mine / "thesis.tex").write_text("chapter 1")
    shutil.copy(seq / MANIFEST, mine / MANIFEST)
    assert main([*SYNTH, "--out", str(mine), "--force"]) == 2
    _one_error(capsys)
    assert (mine / "cam0" / "000000.png").read_bytes() == b"my photo" and (mine / "thesis.tex").is_file()
    # the one deletion vio_gym has deletes nothing of them either
    found = remove_owned(mine)
    assert found.owned == [] and (mine / "cam0" / "000000.png").is_file() and (mine / "thesis.tex").is_file()


def test_an_old_style_marker_proves_nothing(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "data.csv").write_text("1,2,3\n")
    (mine / MANIFEST).write_text(json.dumps({"written_by": "vio-gym synth", "version": "0.1"}))
    assert main([*SYNTH, "--out", str(mine), "--force"]) == 2
    assert "was not written by vio-gym" in _one_error(capsys)
    assert (mine / "data.csv").read_text() == "1,2,3\n"


def test_force_replaces_its_own_untouched_output_and_a_file_it_lost(tmp_path):
    out = tmp_path / "seq"
    assert main([*SYNTH, "--out", str(out)]) == 0
    (out / "imu.csv").unlink()  # a file of vio-gym's gone: nothing of the user's is at stake
    assert main(["synth", "straight", "--duration", "0.3", "-q", "--out", str(out), "--force"]) == 0
    assert len(list((out / "cam0").glob("*.png"))) == 7 and (out / "imu.csv").is_file()
    s = survey(out)
    assert s.users == [] and len(s.owned) == len(read_manifest(out))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


def test_remove_owned_deletes_its_files_and_leaves_the_users_in_their_folder(tmp_path):
    out = tmp_path / "seq"
    assert main([*SYNTH, "--out", str(out)]) == 0
    (out / "cam1" / "note.txt").write_text("mine")
    found = remove_owned(out)
    assert found.foreign == ["cam1/note.txt"] and "cam0/000000.png" in found.owned
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == ["cam1", "cam1/note.txt"]
    (out / "cam1" / "note.txt").unlink()
    remove_owned(out)  # nothing listed left, empty: the folder goes
    assert not out.exists()


def test_a_missing_parent_outside_the_current_folder_is_not_made(tmp_path, monkeypatch, capsys):
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    target = tmp_path / "not" / "there" / "seq"
    assert main([*SYNTH, "--out", str(target)]) == 2
    assert "create it first" in _one_error(capsys)
    assert not (tmp_path / "not").exists()
    assert main([*SYNTH, "--out", "sub/dir/seq"]) == 0  # inside the current folder: made
    assert (here / "sub" / "dir" / "seq" / MANIFEST).is_file()
