"""The native plug-in kit's build helper: tools check, content key, cache, lock, log.

Every C++ system under vio_gym (OpenVINS, SchurVINS, a plug-in's estimator) is built the
same way: the Debian packages it needs are checked first (one line naming the
``apt-get install`` to run), each build folder is named by a content key (sources,
compiler, dependency versions, flags), a lock makes a second process building the same key
wait, CMake's and make's output goes to a log on disk with a progress line per step, a
failed step names its log, and ``manifest.json`` is written last, so a second call finds it
and builds nothing.

A plug-in whose bridge needs no separately built library calls :func:`build_bridge` with
its bridge folder (its ``CMakeLists.txt`` uses :data:`CMAKE_MODULE`'s
``vio_gym_add_bridge``); systems with a library of their own (OpenVINS, SchurVINS) use the
pieces: :func:`check_requirements`, :func:`compiler_identity`, :func:`content_key`,
:func:`locked`, :func:`run_logged` and :func:`cmake_bridge`, with :class:`SourceTree` (a
source folder or tarball read as files, content-hashed and copied) and :class:`ManifestFile`
(a build record as ``manifest.json``).
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from os import PathLike
from pathlib import Path, PurePosixPath
from typing import Any, ClassVar

from vio_gym.atomic import atomic_write
from vio_gym.errors import BuildError

#: The kit's own folder: ``vio_gym_native.hpp`` (the bridge header) and ``VioGymNative.cmake``.
KIT_DIR = Path(__file__).resolve().parent
#: The C++ header every bridge includes (``#include "vio_gym_native.hpp"``).
HEADER = KIT_DIR / "vio_gym_native.hpp"
#: The CMake file that defines ``vio_gym_add_bridge(TARGET SOURCES ...)``.
CMAKE_MODULE = KIT_DIR / "VioGymNative.cmake"
#: Build tools: executable -> the Debian package that provides it.
TOOLS = {"cmake": "cmake", "make": "make", "c++": "g++"}
#: Bumped when :func:`build_bridge` builds differently in a way no hashed file shows.
KIT_BUILDER_VERSION = 1

SKIP = re.compile(r"(^|/)(\.[^/]*|build[^/]*|__pycache__)(/|$)")
_PROGRESS = re.compile(r"^\[\s*(\d+)%\]\s*(.*)$")
_SAFE_NAME = re.compile(r"^[a-z][a-z0-9_]{0,63}$")


# -- requirements --------------------------------------------------------------------------
def missing_requirements(packages: Sequence[str] = ()) -> list[str]:
    """Debian packages to install before building: missing tools and ``-dev`` packages.

    Tools are looked up on ``PATH``; packages through ``dpkg-query`` (honouring
    ``DPKG_ADMINDIR``). On a system without dpkg only the tools are checked and CMake
    reports what it cannot find.
    """
    missing = [pkg for tool, pkg in TOOLS.items() if shutil.which(tool) is None]
    if shutil.which("dpkg-query") is None or not packages:
        return missing
    out = subprocess.run(["dpkg-query", "-W", "-f=${Package}\t${db:Status-Status}\n", *packages],
                         capture_output=True, text=True, check=False).stdout
    installed = {name.split(":")[0] for name, _, status in
                 (line.partition("\t") for line in out.splitlines()) if status.strip() == "installed"}
    return missing + [p for p in packages if p not in installed]


def check_requirements(packages: Sequence[str] = ()) -> None:
    """Raise one :class:`BuildError` line naming the ``apt-get install`` to run, if any is missing."""
    missing = missing_requirements(packages)
    if missing:
        raise BuildError(f"missing Debian packages {', '.join(missing)}; run: "
                         f"apt-get install -y {' '.join(missing)}", field="packages")


def package_versions(packages: Sequence[str]) -> dict[str, str]:
    """``{package: version}`` of the installed Debian packages (part of cache keys)."""
    if shutil.which("dpkg-query") is None or not packages:
        return {}
    out = subprocess.run(["dpkg-query", "-W", "-f=${Package}\t${Version}\n", *packages],
                         capture_output=True, text=True, check=False).stdout
    return dict(line.split("\t", 1) for line in out.splitlines() if "\t" in line)


def compiler_identity() -> str:
    """First line of ``$CXX --version`` (default ``c++``): part of every cache key."""
    cxx = os.environ.get("CXX", "c++")
    try:
        out = subprocess.run([cxx, "--version"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        raise BuildError(f"no C++ compiler {cxx!r}; run: apt-get install -y g++", field="CXX") from None
    first = out.strip().splitlines()[0] if out.strip() else cxx
    return f"{shutil.which(cxx) or cxx}: {first}"


def pybind11_version() -> str:
    """The installed pybind11's version (the bridges bind with it; part of their keys)."""
    try:
        import pybind11
    except ImportError:
        raise BuildError("the bridge needs pybind11; run: pip install pybind11", field="pybind11") from None
    return pybind11.__version__


# -- keys ----------------------------------------------------------------------------------
def content_key(params: object) -> str:
    """20 hex digits of SHA-256 over ``params`` as canonical JSON: a build folder's name."""
    blob = json.dumps(params, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def folder_hash(folder: Path, suffixes: Sequence[str] = (".cpp", ".h", ".hpp", ".txt", ".cmake")) -> str:
    """Content hash of the files directly in ``folder`` with these suffixes (names and bytes)."""
    h = hashlib.sha256()
    for p in sorted(Path(folder).iterdir()):
        if p.is_file() and p.suffix in suffixes:
            h.update(p.name.encode() + b"\0" + hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def kit_hash() -> str:
    """Content hash of the kit's header and CMake file: a bridge's key includes it."""
    h = hashlib.sha256()
    for p in (HEADER, CMAKE_MODULE):
        h.update(p.name.encode() + b"\0" + hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def bridge_hash(bridge_dir: Path) -> str:
    """Content hash of a system's bridge folder (its ``.cpp``, ``.h`` and CMake files) and the
    kit's header and CMake file: part of the bridge's key and its manifest's ``bridge_hash``."""
    h = hashlib.sha256()
    for p in sorted(Path(bridge_dir).iterdir()):
        if p.is_file() and p.suffix in (".cpp", ".h", ".txt"):
            h.update(p.name.encode() + b"\0" + hashlib.sha256(p.read_bytes()).digest())
    h.update(b"kit\0" + kit_hash().encode())
    return h.hexdigest()


def system_bridge_key(lib_key: str, bridge_source: str, compiler: str, builder: int) -> str:
    """Cache key of a system's bridge build: its library's key, its own source hash
    (:func:`bridge_hash`), the compiler, the Python ABI, pybind11 and the builder's version."""
    return content_key({"library": lib_key, "bridge": bridge_source, "compiler": compiler,
                        "python": python_abi(), "pybind11": pybind11_version(), "builder": builder})


def python_abi() -> str:
    return sysconfig.get_config_var("EXT_SUFFIX") or sys.version


# -- running CMake ---------------------------------------------------------------------------
def run_logged(cmd: Sequence[str], log: Path, *, what: str,
               progress: Callable[[str], None] | None, cwd: Path | None = None) -> None:
    """Run ``cmd`` with its output appended to ``log``; a progress line per ``[ NN%]`` step.

    Raises:
        BuildError: the command could not start or failed (naming the log and its last
            error lines).
    """
    with open(log, "a", encoding="utf-8", errors="replace") as fh:
        fh.write(f"\n$ {' '.join(cmd)}\n")
        fh.flush()
        try:
            proc = subprocess.Popen(list(cmd), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, cwd=cwd, text=True, errors="replace")
        except OSError as exc:
            raise BuildError(f"{what}: cannot start {cmd[0]} ({exc})", field="build") from None
        assert proc.stdout is not None
        for line in proc.stdout:
            fh.write(line)
            fh.flush()  # the log can be followed while it builds
            m = _PROGRESS.match(line.strip())
            if m and progress is not None:
                step = m.group(2).rsplit("/", 1)[-1]
                progress(f"{what}: [{int(m.group(1)):3d}%] {step}")
        code = proc.wait()
    if code != 0:
        raise BuildError(f"{what} failed ({' '.join(cmd[:2])}... exited with code {code}); "
                         f"last lines: {log_tail(log)}; full log", file=log)


def log_tail(path: Path, n: int = 3) -> str:
    """The last ``n`` lines of a build log that mention an error (else its last lines)."""
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    errors = [ln for ln in lines if "error" in ln.lower()]
    return " | ".join((errors or lines)[-n:])


@contextmanager
def locked(path: Path) -> Iterator[None]:
    """An exclusive lock on ``path`` (another process building the same key waits)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def jobs_or_cpus(jobs: int | None) -> int:
    return max(1, int(jobs) if jobs else (os.cpu_count() or 1))


def cmake_bridge(bridge_dir: Path, folder: Path, module: str, *, defines: Mapping[str, str] = {},
                 jobs: int | None = None, what: str = "bridge",
                 progress: Callable[[str], None] | None = None) -> Path:
    """Configure and build the pybind11 bridge in ``bridge_dir`` into ``folder``; the module's path.

    The bridge's ``CMakeLists.txt`` gets ``VIO_GYM_NATIVE_CMAKE`` (``include()`` it for
    ``vio_gym_add_bridge``), ``BRIDGE_OUTPUT_DIR`` (= ``folder``), pybind11's and Python's
    locations, and ``defines``.
    """
    import pybind11

    build = folder / "build"
    log = folder / "build.log"
    args = ["cmake", "-S", str(bridge_dir), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release",
            *(f"-D{k}={v}" for k, v in defines.items()),
            f"-Dpybind11_DIR={pybind11.get_cmake_dir()}", f"-DPython_EXECUTABLE={sys.executable}",
            f"-DBRIDGE_OUTPUT_DIR={folder}", f"-DVIO_GYM_NATIVE_CMAKE={CMAKE_MODULE}"]
    run_logged(args, log, what=f"{what}: configure", progress=progress)
    run_logged(["cmake", "--build", str(build), "--", f"-j{jobs_or_cpus(jobs)}"], log,
               what=f"{what}: build", progress=progress)
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    path = folder / f"{module}{suffix}"
    if not path.is_file():
        raise BuildError(f"the {what} build finished without {path.name}; full log", file=log)
    return path


# -- a system's source and its build records ------------------------------------------------
class SourceTree:
    """A system's source folder or tarball, read as ``(relative path, bytes)`` of its parts.

    A subclass names the system (:attr:`label`), the file that marks the root
    (:attr:`marker`; a tarball may wrap the root in one top folder), the folders the build
    reads (:attr:`parts`) and single files (:attr:`files_read`). Hidden files and
    ``build*`` folders are skipped; the content hash is equal for a tarball and its tree.
    :meth:`check` may refuse a source that lacks something (``present``: the root's entries).
    """

    label: ClassVar[str] = "system"
    marker: ClassVar[str] = ""
    parts: ClassVar[tuple[str, ...]] = ()
    files_read: ClassVar[tuple[str, ...]] = ()

    def __init__(self, path: str | PathLike[str]) -> None:
        self.path = Path(path).expanduser().resolve()
        if not self.path.exists():
            raise BuildError(f"no such {self.label} source (a folder or a .tar.gz)", file=self.path,
                             field="--source")
        self.is_tarball = self.path.is_file()
        present: set[str] = set()
        if self.is_tarball:
            try:
                with tarfile.open(self.path) as tar:
                    names = tar.getnames()
            except (tarfile.TarError, OSError) as exc:
                raise BuildError(f"not a readable tarball ({exc})", file=self.path, field="--source") from None
            roots = [n[: -len(self.marker)] for n in names if n == self.marker or n.endswith("/" + self.marker)]
            self._prefix = min(roots, key=len) if roots else None
            if self._prefix is not None:
                present = {n[len(self._prefix):].split("/", 1)[0] for n in names if n.startswith(self._prefix)}
        else:
            self._prefix = "" if (self.path / self.marker).is_file() else None
            if self._prefix is not None:
                present = {p.name for p in self.path.iterdir()}
        if self._prefix is None:
            raise BuildError(f"not a{'n' if self.label[:1] in 'AEIOU' else ''} {self.label} source: "
                             f"no {self.marker} inside", file=self.path, field="--source")
        self.check(present)

    def check(self, present: set[str]) -> None:
        """Refuse a source that lacks something the build needs (default: nothing)."""

    def files(self) -> Iterator[tuple[str, bytes]]:
        """The files of :attr:`parts` and :attr:`files_read`, sorted by relative path."""
        if self.is_tarball:
            with tarfile.open(self.path) as tar:
                items = []
                for m in tar.getmembers():
                    if not m.isfile() or not m.name.startswith(self._prefix):
                        continue
                    rel = self._relative(m.name[len(self._prefix):])
                    if rel is not None:
                        items.append((rel, tar.extractfile(m).read()))
            yield from sorted(items)
            return
        for rel in sorted(self._tree_files()):
            yield rel, (self.path / rel).read_bytes()

    def _tree_files(self) -> Iterator[str]:
        for part in self.parts:
            base = self.path / part
            for p in base.rglob("*") if base.is_dir() else ():
                if p.is_file():
                    rel = self._relative(p.relative_to(self.path).as_posix())
                    if rel is not None:
                        yield rel
        for rel in self.files_read:
            if (self.path / rel).is_file():
                yield rel

    def _relative(self, rel: str) -> str | None:
        pure = PurePosixPath(rel)
        if pure.is_absolute() or ".." in pure.parts or SKIP.search(rel):
            return None
        if rel in self.files_read or any(rel.startswith(part + "/") for part in self.parts):
            return rel
        return None

    def content_hash(self) -> str:
        """SHA-256 over the relative paths and contents: equal for a tarball and its tree."""
        h = hashlib.sha256()
        for rel, data in self.files():
            h.update(rel.encode() + b"\0" + hashlib.sha256(data).digest())
        return h.hexdigest()

    def copy_to(self, dest: Path) -> None:
        for rel, data in self.files():
            target = dest / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)


class ManifestFile:
    """A build record (a frozen dataclass) read from and written as ``manifest.json``."""

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, sort_keys=True) + "\n"

    @classmethod
    def from_file(cls, path: str | PathLike[str]) -> Any:
        p = Path(path)
        try:
            data = json.loads(p.read_text())
            return cls(**{k: data[k] for k in cls.__dataclass_fields__ if k in data})
        except (OSError, ValueError, TypeError) as exc:
            raise BuildError(f"unreadable build manifest ({exc})", file=p) from None


# -- a plug-in's bridge ----------------------------------------------------------------------
def native_cache_dir(system: str) -> Path:
    """``<vio_gym cache root>/native/<system>``: a plug-in's bridge builds."""
    from vio_gym.data.frame_cache import cache_root

    return cache_root() / "native" / system


@dataclass(frozen=True)
class BridgeBuild(ManifestFile):
    """A finished bridge build (its ``manifest.json``).

    Attributes:
        system: the estimator's name.
        bridge: path of the extension module.
        key: the build folder's content key.
        source_hash: content hash of the bridge folder it was built from.
        compiler: first line of the C++ compiler's ``--version``.
        seconds: wall time of the call that built it (0 when it came from the cache).
    """

    system: str
    bridge: str
    key: str
    source_hash: str
    compiler: str
    seconds: float = 0.0


def bridge_build_key(system: str, bridge_dir: Path, packages: Sequence[str], compiler: str) -> str:
    """Cache key of a plug-in bridge: its folder, the kit, compiler, packages, Python ABI, pybind11."""
    return content_key({"system": system, "bridge": folder_hash(bridge_dir), "kit": kit_hash(),
                        "compiler": compiler, "packages": package_versions(packages),
                        "python": python_abi(), "pybind11": pybind11_version(),
                        "builder": KIT_BUILDER_VERSION})


def build_bridge(system: str, bridge_dir: str | PathLike[str], module: str, *,
                 packages: Sequence[str] = (), jobs: int | None = None,
                 progress: Callable[[str], None] | None = None) -> BridgeBuild:
    """Build a plug-in's bridge (``bridge_dir/CMakeLists.txt``) into the cache, or find it there.

    Args:
        system: the estimator's name (a lowercase identifier; the cache folder's name).
        bridge_dir: the folder of the bridge's C++ sources and ``CMakeLists.txt``.
        module: the extension module's name (``VIO_GYM_BRIDGE(module, ...)`` in the C++).
        packages: Debian packages the bridge needs (checked first, part of the key).
        jobs: parallel compile jobs (default: the number of CPUs).
        progress: called with one short line per build step.

    Raises:
        BuildError: a missing package or tool (naming the ``apt-get install`` to run), or a
            failed step (naming the full log).
    """
    if not isinstance(system, str) or not _SAFE_NAME.match(system):
        raise BuildError(f"system must be a lowercase identifier, got {system!r}", field="system")
    src = Path(bridge_dir).resolve()
    if not (src / "CMakeLists.txt").is_file():
        raise BuildError("no CMakeLists.txt in the bridge folder", file=src, field="bridge_dir")
    t0 = time.perf_counter()
    check_requirements(packages)
    compiler = compiler_identity()
    key = bridge_build_key(system, src, packages, compiler)
    root = native_cache_dir(system)
    folder = root / f"bridge-{key}"
    manifest = folder / "manifest.json"
    with locked(root / f"bridge-{key}.lock"):
        if manifest.is_file():
            return replace(BridgeBuild.from_file(manifest), seconds=0.0)
        shutil.rmtree(folder, ignore_errors=True)  # a build that died half-way
        folder.mkdir(parents=True)
        path = cmake_bridge(src, folder, module, jobs=jobs, what=f"{system}: bridge", progress=progress)
        built = BridgeBuild(system=system, bridge=str(path), key=key, source_hash=folder_hash(src),
                            compiler=compiler, seconds=round(time.perf_counter() - t0, 1))
        atomic_write(manifest, built.to_json())
    return built


def find_bridge(system: str, bridge_dir: str | PathLike[str],
                packages: Sequence[str] = ()) -> BridgeBuild | None:
    """The cached build of this bridge source, or None (builds nothing; no lock)."""
    try:
        key = bridge_build_key(system, Path(bridge_dir).resolve(), packages, compiler_identity())
    except BuildError:
        return None
    manifest = native_cache_dir(system) / f"bridge-{key}" / "manifest.json"
    if not manifest.is_file():
        return None
    try:
        built = BridgeBuild.from_file(manifest)
    except BuildError:
        return None
    return built if Path(built.bridge).is_file() else None


# -- a system's built manifest: which one the adapter uses, and whether it is vio_gym's ------
def current_manifest(build_cls: Any, *, env_var: str, cache_dir: Path, command: str,
                     bridge_hash: str) -> tuple[Any | None, str]:
    """The build a system's adapter uses and why: ``$ENV_VAR`` (a manifest) or the cache's
    ``current.json``, read as ``build_cls`` (with ``bridge``, ``library``, ``bridge_hash``).

    Returns ``(build, "")`` when usable, else ``(None, reason with the command that builds it)``.
    """
    env = os.environ.get(env_var)
    path = Path(env).expanduser() if env else cache_dir / "current.json"
    if not path.is_file():
        where = f"${env_var} names no file" if env else "not built"
        return None, f"{where}: run `{command}`"
    try:
        built = build_cls.from_file(path)
    except BuildError as exc:
        return None, f"{exc}: run `{command}`"
    if not Path(built.bridge).is_file() or not Path(built.library).is_file():
        return None, f"the build in {path.parent} is incomplete: run `{command}`"
    if built.bridge_hash != bridge_hash:
        return None, f"the bridge source changed since it was built: run `{command}`"
    return built, ""


def is_manifest_in(manifest: Any, build_cls: Any, cache_dir: Path) -> bool:
    """True if ``manifest`` is a build vio_gym made: the manifest, its bridge, its library and
    its source all lie in ``cache_dir``, and the bridge is an extension module (see
    :mod:`vio_gym.trust`: another manifest names code to load)."""
    import importlib.machinery

    if not isinstance(manifest, (str, os.PathLike)) or not str(manifest):
        return False
    root = Path(os.path.realpath(cache_dir))

    def inside(p: str | os.PathLike[str]) -> bool:
        return root in Path(os.path.realpath(Path(p).expanduser())).parents

    if not inside(manifest):
        return False
    try:
        built = build_cls.from_file(Path(manifest).expanduser())
    except BuildError:
        return False
    return (all(inside(p) for p in (built.bridge, built.library, built.source))
            and str(built.bridge).endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES)))
