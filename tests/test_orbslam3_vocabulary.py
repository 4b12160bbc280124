"""vio_gym's DBoW2 vocabulary: the text format ORB-SLAM3 loads, clustering, idf, cache, CLI."""

from __future__ import annotations

import numpy as np
import pytest
from vio_gym_adapters.orbslam3.vocabulary import (
    ENV_VAR,
    Vocabulary,
    VocabularyError,
    VocabularySource,
    build_vocabulary,
    resolve_vocabulary,
)


def clustered(n_centres: int = 6, per: int = 80, flips: int = 12, images: int = 5, seed: int = 0):
    """Descriptors around random centres (each member differs from its centre in `flips` bits)."""
    rng = np.random.default_rng(seed)
    centres = rng.integers(0, 2, size=(n_centres, 256), dtype=np.uint8)
    bits, label = [], []
    for c in range(n_centres):
        for _ in range(per):
            b = centres[c].copy()
            b[rng.choice(256, flips, replace=False)] ^= 1
            bits.append(b)
            label.append(c)
    desc = np.packbits(np.array(bits), axis=1)
    order = rng.permutation(len(desc))
    desc, label = desc[order], np.array(label)[order]
    return np.array_split(desc, images), np.array_split(label, images), centres


def test_text_format_is_what_orbslam3_loads(tmp_path):
    sets, _, _ = clustered()
    voc = Vocabulary.train(sets, k=6, levels=3, seed=0)
    text = voc.save(tmp_path / "v.txt").read_text()
    lines = text.split("\n")
    assert lines[0] == "6 3 0 0"  # k L scoring(L1) weighting(TF-IDF)
    assert not text.endswith("\n")  # a trailing newline would add a bogus node
    assert len(lines) == voc.n_nodes  # one line per node but the root
    for i, line in enumerate(lines[1:], start=1):
        f = line.split()
        assert len(f) == 35  # parent, is_leaf, 32 bytes, weight
        assert 0 <= int(f[0]) < i  # parents come first
        assert all(0 <= int(b) <= 255 for b in f[2:34])
        if f[1] == "1":
            assert float(f[34]) > 0  # DBoW2 drops words of weight 0
        else:
            assert float(f[34]) == 0


def test_load_round_trip(tmp_path):
    sets, _, _ = clustered()
    voc = Vocabulary.train(sets, k=5, levels=4, seed=1)
    back = Vocabulary.load(voc.save(tmp_path / "v.txt"))
    assert (back.k, back.levels, back.n_words) == (5, 4, voc.n_words)
    np.testing.assert_array_equal(back.parent, voc.parent)
    np.testing.assert_array_equal(back.descriptors, voc.descriptors)
    np.testing.assert_allclose(back.weight, voc.weight)


def test_first_level_clusters_are_the_true_centres():
    sets, labels, centres = clustered(n_centres=6)
    voc = Vocabulary.train(sets, k=6, levels=2, seed=0)
    level1 = np.flatnonzero(voc.parent == 0)
    assert len(level1) == 6
    node_bits = np.unpackbits(voc.descriptors[level1], axis=1)
    # each centre is recovered by the k-majority (within a few bits)
    d = (node_bits[:, None, :] != centres[None]).sum(axis=2)
    assert d.min(axis=0).max() <= 3
    # descriptors of one centre fall under one first-level node
    desc, lab = np.concatenate(sets), np.concatenate(labels)
    words = voc.transform(desc)
    top = np.array([_ancestor(voc, w) for w in words])
    for c in range(6):
        assert len(np.unique(top[lab == c])) == 1


def _ancestor(voc: Vocabulary, node: int) -> int:
    while voc.parent[node] != 0:
        node = int(voc.parent[node])
    return node


def test_idf_weights_rare_words_more_and_never_zero():
    rng = np.random.default_rng(3)
    common = rng.integers(0, 256, size=(1, 32), dtype=np.uint8)
    rare = rng.integers(0, 256, size=(1, 32), dtype=np.uint8)
    sets = [np.repeat(common, 3, axis=0) for _ in range(4)]
    sets[0] = np.vstack([sets[0], rare])
    voc = Vocabulary.train(sets, k=2, levels=1, seed=0)
    w_common, w_rare = voc.weight[voc.transform(common)[0]], voc.weight[voc.transform(rare)[0]]
    assert w_rare == pytest.approx(np.log(4 / 1))
    assert 0 < w_common < w_rare  # in every image: idf 0, floored so the word is kept


def test_bad_files_and_parameters_are_named(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("10 6 0\n")
    with pytest.raises(VocabularyError, match="k L scoring weighting") as err:
        Vocabulary.load(bad)
    assert err.value.line == 1
    with pytest.raises(VocabularyError, match="loader's limit"):
        Vocabulary.train([np.zeros((3, 32), np.uint8)], k=25)
    with pytest.raises(VocabularyError, match="no descriptors"):
        Vocabulary.train([np.zeros((0, 32), np.uint8)])


TINY = VocabularySource(sequences=("synthetic/straight",), seeds=(0,), frames_per_sequence=3,
                        sequence_options=(("duration", 2.0), ("width", 240), ("height", 180),
                                          ("focal", 117.0), ("cx", 119.2), ("cy", 90.4)))


def test_build_caches_by_options_and_resolve_prefers_the_users_file(tmp_path, monkeypatch):
    first = build_vocabulary(TINY, k=4, levels=3)
    stamp = first.stat().st_mtime_ns
    assert build_vocabulary(TINY, k=4, levels=3) == first and first.stat().st_mtime_ns == stamp
    assert Vocabulary.load(first).n_words > 10
    other = build_vocabulary(TINY, k=5, levels=3)
    assert other != first
    official = tmp_path / "ORBvoc.txt"
    official.write_text(first.read_text())
    assert resolve_vocabulary(official) == official
    monkeypatch.setenv(ENV_VAR, str(official))
    assert resolve_vocabulary() == official
    with pytest.raises(VocabularyError, match="not found") as err:
        resolve_vocabulary(tmp_path / "missing.txt")
    assert err.value.field == "vocabulary"


def test_cli_vocab_build_and_path(tmp_path, capsys):
    from vio_gym.cli import main

    out = tmp_path / "voc.txt"
    code = main(["vocab", "build", "--sequence", "synthetic/straight", "--frames", "2", "--duration", "2",
                 "-k", "4", "-L", "2", "--seed", "0", "-o", str(out)])
    assert code == 0 and out.is_file()
    assert out.read_text().split("\n")[0] == "4 2 0 0"
    assert main(["vocab", "path", "-k", "7", "-L", "2"]) == 2  # nothing cached: one line, exit 2
    assert "vio-gym vocab build" in capsys.readouterr().err
