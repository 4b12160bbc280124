"""DBoW2 vocabularies of ORB descriptors, built by vio_gym (ORB-SLAM3 needs one to run).

The official ``ORBvoc.txt`` cannot be downloaded at run time, so vio_gym trains its own:
ORB descriptors (OpenCV's ORB, the same 256-bit rBRIEF pattern on a 7x7 Gaussian blur as
ORB-SLAM3's extractor) from training images, hierarchical k-majority clustering (k-means
with Hamming distance; a centre's bit is the majority bit of its members; k-means++
seeding, as DBoW2 does), then idf word weights ``ln(N / n_i)`` over the training images.

Text format (ORB-SLAM3's ``TemplatedVocabulary::loadFromTextFile``)::

    k L scoring weighting                     (ORBvoc.txt: "10 6 0 0"; 0 0 = L1 norm, TF-IDF)
    parent is_leaf b0 b1 ... b31 weight       one line per node but the root, parents first

Node ids are line numbers (the root, id 0, has no line). No trailing newline: the loader
reads until EOF and would add a bogus node for an empty last line. No zero weights: DBoW2
drops words of weight 0 from bag-of-words vectors, so their features could never match.
ORB-SLAM3 matches by bag-of-words at 4 levels above the leaves, so ``L >= 5`` keeps that
bucketing meaningful (with ``L = 4`` it degenerates into one bucket: correct, but slow).

Example:
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> desc = rng.integers(0, 256, size=(500, 32), dtype=np.uint8)
    >>> voc = Vocabulary.train([desc[:250], desc[250:]], k=4, levels=3, seed=0)
    >>> voc.k, voc.levels, 0 < voc.n_words <= 64
    (4, 3, True)
"""

from __future__ import annotations

import hashlib
import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from vio_gym.atomic import atomic_write
from vio_gym.errors import VioGymError

#: Bumped when training changes what a (config, images) pair produces.
BUILDER_VERSION = 1
ENV_VAR = "VIO_GYM_ORBVOC"
DESCRIPTOR_BYTES = 32


class VocabularyError(VioGymError):
    """A vocabulary file that cannot be read, or a build that cannot run."""


@dataclass(frozen=True)
class OrbConfig:
    """ORB extraction for training, matched to ORB-SLAM3's defaults (EuRoC settings)."""

    n_features: int = 1200
    scale_factor: float = 1.2
    n_levels: int = 8
    fast_threshold: int = 20
    edge_threshold: int = 19  # ORB-SLAM3's EDGE_THRESHOLD; also the patch border

    def extractor(self) -> Any:
        import cv2

        return cv2.ORB_create(
            nfeatures=self.n_features, scaleFactor=self.scale_factor, nlevels=self.n_levels,
            edgeThreshold=self.edge_threshold, patchSize=31, fastThreshold=self.fast_threshold,
        )


def orb_descriptors(image: np.ndarray, config: OrbConfig | None = None, *, extractor: Any = None) -> np.ndarray:
    """ORB descriptors (n, 32) uint8 of a grayscale uint8 image (n may be 0)."""
    orb = extractor if extractor is not None else (config or OrbConfig()).extractor()
    img = np.ascontiguousarray(np.asarray(image, dtype=np.uint8))
    if img.ndim != 2:
        raise VocabularyError(f"expected a grayscale (H, W) image, got shape {img.shape}", field="image")
    _, desc = orb.detectAndCompute(img, None)
    return np.zeros((0, DESCRIPTOR_BYTES), np.uint8) if desc is None else desc


# -- clustering -----------------------------------------------------------------------------
def _signs(bits: np.ndarray) -> np.ndarray:
    return bits.astype(np.float32) * 2.0 - 1.0


def _hamming_to(signs: np.ndarray, centre_signs: np.ndarray) -> np.ndarray:
    """Hamming distances (n, k) from +-1 codes: d = (256 - s_a . s_b) / 2."""
    return (signs.shape[1] - signs @ centre_signs.T) * 0.5


def _kmeanspp(signs: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    n = signs.shape[0]
    idx = [int(rng.integers(n))]
    d2 = _hamming_to(signs, signs[idx[0]][None])[:, 0] ** 2
    for _ in range(1, k):
        total = float(d2.sum())
        if total <= 0:
            break  # every member equals a chosen centre
        i = int(rng.choice(n, p=d2 / total))
        idx.append(i)
        d2 = np.minimum(d2, _hamming_to(signs, signs[i][None])[:, 0] ** 2)
    return np.array(idx)


def _kmajority(bits: np.ndarray, k: int, rng: np.random.Generator, max_iter: int) -> tuple[np.ndarray, np.ndarray]:
    """Cluster binary codes (n, 256) into <= k groups; (centre bits (m, 256), labels (n,))."""
    signs = _signs(bits)
    bitsf = bits.astype(np.float32)
    centres = bits[_kmeanspp(signs, k, rng)]
    labels = np.full(bits.shape[0], -1)
    for _ in range(max_iter):
        new = np.argmin(_hamming_to(signs, _signs(centres)), axis=1)
        if np.array_equal(new, labels):
            break
        labels = new
        used = np.unique(labels)
        # majority bit per cluster (ties -> 1, as DBoW2's FORB::meanValue)
        remap = np.full(len(centres), -1)
        remap[used] = np.arange(len(used))
        lab = remap[labels]
        onehot = np.zeros((len(used), len(lab)), np.float32)
        onehot[lab, np.arange(len(lab))] = 1.0
        counts = onehot @ bitsf
        sizes = onehot.sum(axis=1)
        centres = (2 * counts >= sizes[:, None]).astype(np.uint8)
        labels = lab
    return centres, labels


@dataclass(frozen=True, eq=False)
class Vocabulary:
    """A DBoW2 tree: node 0 is the root; ``parent[i] < i`` for every other node.

    Attributes:
        k, levels: branching factor and depth.
        parent: (n_nodes,) parent ids (root: -1).
        descriptors: (n_nodes, 32) uint8 node centres (root: zeros).
        is_leaf: (n_nodes,) bool; leaves are the words.
        weight: (n_nodes,) idf weight of each word (0 for inner nodes).
        scoring, weighting: DBoW2 enums (0 = L1 norm, 0 = TF-IDF).
    """

    k: int
    levels: int
    parent: np.ndarray
    descriptors: np.ndarray
    is_leaf: np.ndarray
    weight: np.ndarray
    scoring: int = 0
    weighting: int = 0

    @property
    def n_words(self) -> int:
        return int(np.count_nonzero(self.is_leaf))

    @property
    def n_nodes(self) -> int:
        return int(len(self.parent))

    # -- training -------------------------------------------------------------------------
    @classmethod
    def train(cls, images: Sequence[np.ndarray], *, k: int = 10, levels: int = 5, seed: int = 0,
              max_iter: int = 10) -> Vocabulary:
        """Train on per-image descriptor sets ``images`` ((n_i, 32) uint8 each)."""
        if not 2 <= k <= 20:
            raise VocabularyError(f"k must be in [2, 20] (the loader's limit), got {k}", field="k")
        if not 1 <= levels <= 10:
            raise VocabularyError(f"levels must be in [1, 10], got {levels}", field="levels")
        sets = [np.asarray(d, dtype=np.uint8).reshape(-1, DESCRIPTOR_BYTES) for d in images]
        sets = [d for d in sets if len(d)]
        if not sets:
            raise VocabularyError("no descriptors to train on (are the training images blank?)",
                                  field="images")
        desc = np.concatenate(sets)
        image_of = np.concatenate([np.full(len(d), i) for i, d in enumerate(sets)])
        bits = np.unpackbits(desc, axis=1)
        rng = np.random.default_rng(seed)
        parent, centre, leaf_of_desc = [-1], [np.zeros(256, np.uint8)], np.full(len(desc), -1)
        is_leaf = [False]
        # breadth first: (node id, member indices, level of the node)
        frontier = [(0, np.arange(len(desc)), 0)]
        while frontier:
            nxt = []
            for node, members, level in frontier:
                if len(members) <= k:
                    groups = [(bits[m], np.array([m])) for m in members]
                else:
                    cbits, labels = _kmajority(bits[members], k, rng, max_iter)
                    groups = [(cbits[j], members[labels == j]) for j in range(len(cbits))]
                for cb, mem in groups:
                    if len(mem) == 0:
                        continue
                    nid = len(parent)
                    parent.append(node)
                    centre.append(cb)
                    leaf = level + 1 >= levels or len(mem) <= 1
                    is_leaf.append(leaf)
                    if leaf:
                        leaf_of_desc[mem] = nid
                    else:
                        nxt.append((nid, mem, level + 1))
            frontier = nxt
        parent_a = np.array(parent)
        is_leaf_a = np.array(is_leaf)
        # idf over training images; every word has >= 1 member so n_i >= 1
        n_img = len(sets)
        pairs = np.unique(np.stack([leaf_of_desc, image_of], axis=1), axis=0)
        n_i = np.bincount(pairs[:, 0], minlength=len(parent_a))
        weight = np.zeros(len(parent_a))
        words = np.flatnonzero(is_leaf_a)
        # a word seen in every image has idf 0, which DBoW2 would drop: keep a small floor
        weight[words] = np.maximum(np.log(n_img / np.maximum(n_i[words], 1)), 1e-3)
        return cls(k=k, levels=levels, parent=parent_a,
                   descriptors=np.packbits(np.array(centre, np.uint8), axis=1),
                   is_leaf=is_leaf_a, weight=weight)

    # -- files ----------------------------------------------------------------------------
    def to_text(self) -> str:
        lines = [f"{self.k} {self.levels} {self.scoring} {self.weighting}"]
        for i in range(1, self.n_nodes):
            d = " ".join(str(int(b)) for b in self.descriptors[i])
            w = repr(float(self.weight[i])) if self.is_leaf[i] else "0"
            lines.append(f"{int(self.parent[i])} {int(self.is_leaf[i])} {d} {w}")
        return "\n".join(lines)  # no trailing newline: the loader would add a bogus node

    def save(self, path: str | PathLike[str]) -> Path:
        """Write the text format atomically; returns the path."""
        atomic_write(path, self.to_text())
        return Path(path)

    @classmethod
    def load(cls, path: str | PathLike[str]) -> Vocabulary:
        """Read a DBoW2 text vocabulary (vio_gym's or ORBvoc.txt)."""
        try:
            with open(path, encoding="utf-8") as fh:
                header = fh.readline().split()
                rows = [line.split() for line in fh if line.strip()]
        except FileNotFoundError:
            raise VocabularyError("file not found", file=path) from None
        except UnicodeDecodeError:
            raise VocabularyError("not a text vocabulary (binary file?)", file=path) from None
        if len(header) != 4:
            raise VocabularyError("line 1 must be 'k L scoring weighting'", file=path, line=1)
        try:
            k, levels, scoring, weighting = (int(x) for x in header)
        except ValueError:
            raise VocabularyError("line 1 must hold four integers", file=path, line=1) from None
        n = len(rows) + 1
        parent = np.full(n, -1)
        is_leaf = np.zeros(n, bool)
        desc = np.zeros((n, DESCRIPTOR_BYTES), np.uint8)
        weight = np.zeros(n)
        for i, r in enumerate(rows, start=1):
            if len(r) != DESCRIPTOR_BYTES + 3:
                raise VocabularyError(f"expected {DESCRIPTOR_BYTES + 3} fields, got {len(r)}",
                                      file=path, line=i + 1)
            try:
                parent[i], is_leaf[i] = int(r[0]), int(r[1]) > 0
                desc[i] = [int(x) for x in r[2:2 + DESCRIPTOR_BYTES]]
                weight[i] = float(r[-1])
            except ValueError:
                raise VocabularyError("malformed node line", file=path, line=i + 1) from None
            if not 0 <= parent[i] < i:
                raise VocabularyError(f"parent {parent[i]} must precede node {i}", file=path, line=i + 1)
        return cls(k=k, levels=levels, parent=parent, descriptors=desc, is_leaf=is_leaf,
                   weight=weight, scoring=scoring, weighting=weighting)

    # -- use --------------------------------------------------------------------------------
    def transform(self, descriptors: np.ndarray) -> np.ndarray:
        """Word ids (node ids of leaves) of descriptors (n, 32), descending greedily like DBoW2."""
        children: dict[int, list[int]] = {}
        for i in range(1, self.n_nodes):
            children.setdefault(int(self.parent[i]), []).append(i)
        signs = _signs(np.unpackbits(self.descriptors, axis=1))
        q = _signs(np.unpackbits(np.asarray(descriptors, np.uint8).reshape(-1, DESCRIPTOR_BYTES), axis=1))
        out = np.zeros(len(q), np.int64)
        for j in range(len(q)):
            node = 0
            while node in children:
                ch = children[node]
                node = ch[int(np.argmin(_hamming_to(q[j:j + 1], signs[ch])[0]))]
            out[j] = node
        return out


# -- building and caching ----------------------------------------------------------------------
@dataclass(frozen=True)
class VocabularySource:
    """Where training images come from: synthetic presets (and seeds), or a user's sequence.

    Args:
        sequences: sequence ids (``synthetic/tunnel``, ``bag:/path``, ``euroc:/path``).
        sequence_options: options for every sequence (e.g. ``{"duration": 30}``).
        seeds: seeds of synthetic sequences (ignored for others). Seeds other than the
            evaluation seed keep the vocabulary from being trained on the test frames.
        frames_per_sequence: frames taken evenly over each sequence.
        both_cameras: use cam1 as well as cam0.
    """

    sequences: tuple[str, ...] = ("synthetic/tunnel", "synthetic/winding")
    sequence_options: tuple[tuple[str, Any], ...] = (("duration", 60.0),)
    seeds: tuple[int, ...] = (101,)
    frames_per_sequence: int = 60
    both_cameras: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {"sequences": list(self.sequences), "sequence_options": dict(self.sequence_options),
                "seeds": list(self.seeds), "frames_per_sequence": self.frames_per_sequence,
                "both_cameras": self.both_cameras}

    def images(self) -> Iterable[np.ndarray]:
        from vio_gym.data import open_sequence

        opts = dict(self.sequence_options)
        for sid in self.sequences:
            synthetic = sid.startswith("synthetic/")
            for seed in self.seeds if synthetic else (None,):
                # the options (duration...) are the synthetic generator's; a user's sequence opens as is
                seq = open_sequence(sid, **({"seed": seed, **opts} if synthetic else {}))
                try:
                    n = len(seq.frame_times)
                    for i in np.unique(np.linspace(0, n - 1, min(n, self.frames_per_sequence)).astype(int)):
                        cam0, cam1 = seq.images(int(i))
                        yield cam0
                        if self.both_cameras:
                            yield cam1
                finally:
                    seq.close()


def vocabulary_cache_dir() -> Path:
    from vio_gym.data.frame_cache import cache_root

    return cache_root() / "vocabulary"


def build_vocabulary(
    source: VocabularySource | None = None,
    *,
    k: int = 10,
    levels: int = 5,
    orb: OrbConfig | None = None,
    seed: int = 0,
    out: str | PathLike[str] | None = None,
    progress: Callable[[str], None] | None = None,
) -> Path:
    """Train a vocabulary from ``source`` and write it; returns its path.

    Without ``out`` it goes to the cache (``<cache root>/vocabulary/<key>.txt``, the key
    hashing source, k, L, ORB settings and builder version) and an existing cached file is
    returned at once.
    """
    source = source or VocabularySource()
    orb = orb or OrbConfig()
    key = _key(source, k, levels, orb, seed)
    target = Path(out) if out is not None else vocabulary_cache_dir() / f"orbvoc-k{k}L{levels}-{key}.txt"
    if out is None and target.is_file():
        return target
    say = progress or (lambda _msg: None)
    t0 = time.perf_counter()
    extractor = orb.extractor()
    sets = [orb_descriptors(img, extractor=extractor) for img in source.images()]
    n_desc = sum(len(s) for s in sets)
    say(f"{n_desc} descriptors from {len(sets)} images in {time.perf_counter() - t0:.1f} s")
    t1 = time.perf_counter()
    voc = Vocabulary.train(sets, k=k, levels=levels, seed=seed)
    say(f"{voc.n_words} words ({voc.n_nodes} nodes, k={k}, L={levels}) in {time.perf_counter() - t1:.1f} s")
    target.parent.mkdir(parents=True, exist_ok=True)
    return voc.save(target)


def _key(source: VocabularySource, k: int, levels: int, orb: OrbConfig, seed: int) -> str:
    import json

    from vio_gym.data.synthetic.sequence import GENERATOR_VERSION

    # the synthetic tunnel's generator version is part of the key: a vocabulary trained on
    # an older texture must not be served after the renderer changed
    blob = json.dumps({"v": BUILDER_VERSION, "source": source.to_dict(), "k": k, "L": levels,
                       "orb": orb.__dict__, "seed": seed, "synthetic": GENERATOR_VERSION},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def resolve_vocabulary(path: str | PathLike[str] | None = None, *, build: bool = True, **build_options: Any) -> Path:
    """The vocabulary to use: ``path`` if given, else ``$VIO_GYM_ORBVOC`` (e.g. the official
    ``ORBvoc.txt``), else vio_gym's cached default (built now if ``build`` and missing).

    Raises:
        VocabularyError: the given file does not exist, or none is cached and ``build`` is off.
    """
    chosen = path if path is not None else os.environ.get(ENV_VAR) or None
    if chosen is not None:
        p = Path(chosen).expanduser()
        if not p.is_file():
            raise VocabularyError("vocabulary file not found", file=p, field="vocabulary")
        return p
    if not build:
        cached = default_vocabulary_path(**build_options)
        if not cached.is_file():
            raise VocabularyError("no vocabulary cached; run `vio-gym vocab build`", file=cached,
                                  field="vocabulary")
        return cached
    return build_vocabulary(**build_options)


def default_vocabulary_path(source: VocabularySource | None = None, *, k: int = 10, levels: int = 5,
                            orb: OrbConfig | None = None, seed: int = 0) -> Path:
    """Where :func:`build_vocabulary` caches the vocabulary for these options."""
    source = source or VocabularySource()
    key = _key(source, k, levels, orb or OrbConfig(), seed)
    return vocabulary_cache_dir() / f"orbvoc-k{k}L{levels}-{key}.txt"


def expected_words(k: int, levels: int) -> int:
    """Upper bound on the number of words, ``k ** L``."""
    return int(math.pow(k, levels))
