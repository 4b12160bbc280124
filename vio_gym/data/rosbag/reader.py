"""Opening bags through rosbags' AnyReader, with every failure turned into a BagError.

Accepted paths: a ROS 1 ``.bag`` file, several of them (a split recording), a folder
of ``.bag`` files, a glob, a ROS 2 bag folder (``metadata.yaml`` + sqlite3 or mcap
files, split or not) or a bare ``.mcap`` file.
"""

from __future__ import annotations

import glob
import hashlib
from collections.abc import Iterable
from os import PathLike
from pathlib import Path
from typing import Any

from vio_gym.errors import BagError

PathSpec = str | PathLike[str] | Iterable[str | PathLike[str]]


def resolve_paths(path: PathSpec) -> list[Path]:
    """The bag file(s) or ROS 2 folder that ``path`` names, in recording order."""
    if isinstance(path, (str, PathLike)):
        s = str(path)
        if any(c in s for c in "*?["):
            paths = [Path(p) for p in sorted(glob.glob(s))]
            if not paths:
                raise BagError("no file matches this pattern", file=s)
            return paths
        p = Path(s).expanduser()
        if not p.exists():
            raise BagError("bag not found", file=p)
        if p.is_dir() and not (p / "metadata.yaml").exists():
            bags = sorted(p.glob("*.bag"))
            if not bags:
                raise BagError("folder holds neither a ROS 2 bag (metadata.yaml) nor .bag files", file=p)
            return bags
        return [p]
    paths = [Path(x).expanduser() for x in path]
    if not paths:
        raise BagError("no bag path given", field="path")
    for p in paths:
        if not p.exists():
            raise BagError("bag not found", file=p)
    return paths


def describe_paths(paths: list[Path]) -> str:
    return str(paths[0]) if len(paths) == 1 else f"{paths[0]} (+{len(paths) - 1} split files)"


def _ros2_alias(path: Path) -> tuple[Path, Any]:
    """A name without the ``.bag`` suffix for a ROS 2 bag folder that has it (CERBERUS's
    ``gt_ros2.bag``): rosbags tells ROS 1 from ROS 2 by that suffix. Returns the alias (a
    symbolic link in a private temporary folder) and its remover."""
    return _alias(path, path.name[: -len(".bag")] or "bag")


def _alias(path: Path, name: str) -> tuple[Path, Any]:
    import shutil
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="vio_gym_bag_"))
    alias = tmp / name
    alias.symlink_to(path.resolve(), target_is_directory=path.is_dir())
    return alias, lambda: shutil.rmtree(tmp, ignore_errors=True)


#: The suffix rosbags needs for a file, by its first bytes.
_MAGIC_SUFFIX = ((b"#ROSBAG V2.0", ".bag"), (b"\x89MCAP", ".mcap"))


def file_kind(path: Path) -> str | None:
    """``.bag`` (ROS 1) or ``.mcap`` for a file that starts like one, whatever its name."""
    if not path.is_file():
        return None
    try:
        with open(path, "rb") as fh:
            head = fh.read(16)
    except OSError:
        return None
    return next((suffix for magic, suffix in _MAGIC_SUFFIX if head.startswith(magic)), None)


def open_reader(paths: list[Path]) -> Any:
    """An opened ``rosbags.highlevel.AnyReader``; unreadable bags raise BagError naming the file."""
    import weakref

    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    # a ROS 2 bag is a folder (even one named ``gt_ros2.bag``), an .mcap or a .db3 file;
    # a file is told by its first bytes, as rosbags needs the suffix to match them
    kinds = [file_kind(p) for p in paths]
    for p, k in zip(paths, kinds):
        if k is None and p.is_file() and p.suffix in (".bag", ".mcap") and _is_text(p):
            raise BagError("not a ROS bag: the file holds text, not a bag header (a trajectory file? "
                           "vio-gym eval reads those)", file=p)
    is2 = any(p.is_dir() or (k or p.suffix) in (".mcap", ".db3") for p, k in zip(paths, kinds))
    store = get_typestore(Stores.ROS2_HUMBLE if is2 else Stores.ROS1_NOETIC)
    where = describe_paths(paths)
    open_paths, removers = list(paths), []
    for k, p in enumerate(paths):
        if p.is_dir() and p.suffix == ".bag" and (p / "metadata.yaml").is_file():
            open_paths[k], remove = _ros2_alias(p)
            removers.append(remove)
        elif kinds[k] is not None and p.suffix != kinds[k]:  # a bag named otherwise
            open_paths[k], remove = _alias(p, p.stem + kinds[k])
            removers.append(remove)
    try:
        reader = AnyReader(open_paths, default_typestore=store)
        for remove in removers:
            weakref.finalize(reader, remove)
        reader.open()
    except Exception as exc:  # rosbags raises several unrelated types for broken files
        for remove in removers:
            remove()
        why = _why(exc)
        if is2 and len(paths) == 1 and paths[0].is_dir():
            files = sorted(p.name for p in paths[0].iterdir() if p.suffix in (".mcap", ".db3"))
            where = f"{paths[0]} (storage: {', '.join(files) or 'none'})"
        hint = "; if the recording was cut, `rosbag reindex` may repair it" if "index" in why.lower() and not is2 else ""
        raise BagError(f"cannot open bag ({why}); is the file truncated or not a bag?{hint}", file=where) from None
    return reader


def _is_text(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)
        head.decode("utf-8")
    except UnicodeDecodeError as exc:  # a character cut by the 4096-byte read is still text
        return exc.start >= len(head) - 3 and b"\x00" not in head
    except OSError:
        return False
    return bool(head) and b"\x00" not in head


def _why(exc: BaseException) -> str:
    text = " ".join(str(a) for a in exc.args) or type(exc).__name__
    return text.strip().rstrip(".")


def content_digest(paths: list[Path], *, sample: int = 1 << 20) -> str:
    """A digest of the bag's files: names, sizes and the first and last ``sample`` bytes.

    Cheap for multi-GB bags, and it changes when a file is re-recorded, cut or re-indexed.
    """
    h = hashlib.sha1()
    files: list[Path] = []
    for p in paths:
        files.extend(sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p])
    for f in files:
        size = f.stat().st_size
        h.update(f"{f.name}:{size}\n".encode())
        with open(f, "rb") as fh:
            h.update(fh.read(sample))
            if size > 2 * sample:
                fh.seek(size - sample)
                h.update(fh.read(sample))
    return h.hexdigest()
