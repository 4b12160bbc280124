"""Build OpenVINS (no ROS) and vio_gym's bridge into the vio_gym cache.

``build_openvins(source)`` takes an OpenVINS source tree or tarball (the folders
``ov_core``, ``ov_init``, ``ov_msckf`` and ``config/euroc_mav``), checks the Debian packages
it needs, copies the source into ``<cache>/openvins/lib-<key>/source`` and builds the
library ``ov_msckf_lib`` there out of tree (key: the source's content hash, the compiler
and the dependency versions), then builds the bridge module ``_ov_bridge`` from
``adapters/openvins/bridge/`` against it (key: also the bridge source and the Python
version). A finished build writes ``manifest.json`` last: a second call finds it and
returns at once. CMake and make output goes to a log file on disk; a progress line is
shown; a failure names the log. These mechanics are the native plug-in kit's
(:mod:`vio_gym_adapters.native.build`); the bridge is a kit bridge (``vio_gym_native.hpp``,
``vio_gym_add_bridge``), so its key covers the kit's header too.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from os import PathLike
from pathlib import Path

from vio_gym_adapters.native import build as kit
from vio_gym_adapters.native.build import (
    TOOLS,
    ManifestFile,
    SourceTree,
    cmake_bridge,
    compiler_identity,
)

from vio_gym.atomic import atomic_write
from vio_gym.errors import BuildError

#: Bumped when the way the library is configured or built changes (part of its cache key).
LIBRARY_BUILDER_VERSION = 1
#: Bumped when the bridge's build changes in a way its source hash does not show.
BRIDGE_BUILDER_VERSION = 1

#: Debian packages OpenVINS's library is built against (its README's list).
DEBIAN_PACKAGES = (
    "libeigen3-dev", "libopencv-dev", "libceres-dev", "libboost-system-dev",
    "libboost-filesystem-dev", "libboost-thread-dev", "libboost-date-time-dev",
)
#: The parts of an OpenVINS tree the build reads; a git checkout's other folders are ignored.
SOURCE_PARTS = ("ov_core", "ov_init", "ov_msckf", "config/euroc_mav")

#: CMake arguments of the library. OpenVINS appends ``-g3`` to CMAKE_CXX_FLAGS in its own
#: CMakeLists; the Release flags come later on the command line, so ``-g0`` there drops the
#: debug information (a 294 MB library otherwise) without touching OpenVINS's source.
LIBRARY_CMAKE_ARGS = (
    "-DENABLE_ROS=OFF",
    "-DENABLE_ARUCO_TAGS=OFF",
    "-DCMAKE_BUILD_TYPE=Release",
    "-DCMAKE_CXX_FLAGS_RELEASE=-O3 -DNDEBUG -g0",
)
LIBRARY_TARGET = "ov_msckf_lib"
BRIDGE_DIR = Path(__file__).resolve().parent / "bridge"
BRIDGE_MODULE = "_ov_bridge"
BUILD_COMMAND = "vio-gym build openvins --source DIR_OR_TARBALL"

# the kit's pieces under the names this build (and its tests) have used
_key = kit.content_key
_package_versions = kit.package_versions
_run_logged = kit.run_logged
_locked = kit.locked
_jobs = kit.jobs_or_cpus
__all__ = ["TOOLS", "compiler_identity", "check_requirements", "missing_requirements", "OpenVinsBuild",
           "OpenVinsSource", "build_openvins", "current_build", "is_own_build"]


def openvins_cache_dir() -> Path:
    """``<vio_gym cache root>/openvins``: libraries, bridges and the ``current.json`` pointer."""
    from vio_gym.data.frame_cache import cache_root

    return cache_root() / "openvins"


@dataclass(frozen=True)
class OpenVinsBuild(ManifestFile):
    """A finished build: where the library, its source copy and the bridge module are.

    Attributes:
        library: path of ``libov_msckf_lib.so``.
        source: the copied OpenVINS tree the library was built from (headers, EuRoC config).
        bridge: path of the ``_ov_bridge`` extension module.
        source_hash: content hash of the OpenVINS source parts (:data:`SOURCE_PARTS`).
        bridge_hash: content hash of the bridge source it was built from.
        library_key, bridge_key: cache keys of the two build folders.
        compiler: first line of the C++ compiler's ``--version``.
        seconds: wall time of the call that built the bridge (0 when it came from the cache).
    """

    library: str
    source: str
    bridge: str
    source_hash: str
    bridge_hash: str
    library_key: str
    bridge_key: str
    compiler: str
    seconds: float = 0.0

    @property
    def euroc_config(self) -> Path:
        """OpenVINS's own EuRoC ``estimator_config.yaml`` in the built source."""
        return Path(self.source) / "config" / "euroc_mav" / "estimator_config.yaml"


# -- requirements --------------------------------------------------------------------------
def missing_requirements(packages: Sequence[str] = DEBIAN_PACKAGES) -> list[str]:
    """Debian packages to install before building (:func:`vio_gym_adapters.native.build.missing_requirements`)."""
    return kit.missing_requirements(packages)


def check_requirements(packages: Sequence[str] = DEBIAN_PACKAGES) -> None:
    """Raise one :class:`BuildError` line naming the ``apt-get install`` to run, if any is missing."""
    kit.check_requirements(packages)


# -- the source ----------------------------------------------------------------------------
class OpenVinsSource(SourceTree):
    """An OpenVINS source tree or tarball, read as ``(relative path, bytes)`` of its parts
    (:class:`~vio_gym_adapters.native.build.SourceTree`).

    The root is the folder holding ``ov_msckf/CMakeLists.txt`` (a tarball may wrap it in
    one top folder). Hidden files and ``build*`` folders are skipped.
    """

    label = "OpenVINS"
    marker = "ov_msckf/CMakeLists.txt"
    parts = SOURCE_PARTS
    files_read = ("LICENSE",)


def bridge_source_hash() -> str:
    """Content hash of the bridge's own source (``bridge/``: C++ and CMake files) and the kit's header and CMake file."""
    return kit.bridge_hash(BRIDGE_DIR)


def library_key(source_hash: str, compiler: str) -> str:
    """Cache key of a library build: source content, compiler, dependency versions, flags."""
    return _key({"source": source_hash, "compiler": compiler, "args": list(LIBRARY_CMAKE_ARGS),
                 "packages": _package_versions(DEBIAN_PACKAGES), "builder": LIBRARY_BUILDER_VERSION})


def bridge_key(lib_key: str, compiler: str) -> str:
    """Cache key of a bridge build: its library, its own source, the Python ABI, pybind11."""
    return kit.system_bridge_key(lib_key, bridge_source_hash(), compiler, BRIDGE_BUILDER_VERSION)


def _build_library(source: OpenVinsSource, source_hash: str, folder: Path, *, jobs: int,
                   progress: Callable[[str], None] | None) -> Path:
    """Copy the source in and build ``ov_msckf_lib`` out of tree; returns the library path."""
    src = folder / "source"
    if not (src / ".complete").is_file():
        shutil.rmtree(src, ignore_errors=True)
        if progress:
            progress(f"openvins: copying the source from {source.path}")
        source.copy_to(src)
        atomic_write(src / ".complete", source_hash + "\n")
    build = folder / "build"
    log = folder / "build.log"
    _run_logged(["cmake", "-S", str(src / "ov_msckf"), "-B", str(build), *LIBRARY_CMAKE_ARGS],
                log, what="openvins: configure", progress=progress)
    _run_logged(["cmake", "--build", str(build), "--target", LIBRARY_TARGET, "--", f"-j{jobs}"],
                log, what="openvins: build", progress=progress)
    lib = build / f"lib{LIBRARY_TARGET}.so"
    if not lib.is_file():
        raise BuildError(f"the build finished without {lib.name}; full log", file=log)
    return lib


def _build_bridge(src: Path, lib: Path, folder: Path, *, jobs: int,
                  progress: Callable[[str], None] | None) -> Path:
    return cmake_bridge(BRIDGE_DIR, folder, BRIDGE_MODULE, jobs=jobs, what="bridge", progress=progress,
                        defines={"OPENVINS_SOURCE": str(src), "OPENVINS_LIBRARY": str(lib)})


def build_openvins(source: str | PathLike[str], *, jobs: int | None = None,
                   progress: Callable[[str], None] | None = None,
                   packages: Sequence[str] = DEBIAN_PACKAGES) -> OpenVinsBuild:
    """Build OpenVINS's library and vio_gym's bridge (or find them in the cache).

    Args:
        source: an OpenVINS source folder (e.g. a git checkout) or tarball.
        jobs: parallel compile jobs (default: the number of CPUs).
        progress: called with one short line per build step.
        packages: the Debian packages to require (default :data:`DEBIAN_PACKAGES`).

    Returns:
        The build, also recorded as ``<cache>/openvins/current.json`` for the adapter.

    Raises:
        BuildError: a missing package or tool (naming the ``apt-get install`` to run), a
            source that is not OpenVINS, or a failed compile (naming the full log).
    """
    t0 = time.perf_counter()
    src = OpenVinsSource(source)
    check_requirements(packages)
    compiler = compiler_identity()
    source_hash = src.content_hash()
    lib_key = library_key(source_hash, compiler)
    br_key = bridge_key(lib_key, compiler)
    root = openvins_cache_dir()
    lib_dir, br_dir = root / f"lib-{lib_key}", root / f"bridge-{br_key}"
    manifest = br_dir / "manifest.json"
    with _locked(root / f"lib-{lib_key}.lock"):
        done = lib_dir / "library.json"
        if done.is_file():
            lib = Path(json.loads(done.read_text())["library"])
        else:
            lib_dir.mkdir(parents=True, exist_ok=True)
            lib = _build_library(src, source_hash, lib_dir, jobs=_jobs(jobs), progress=progress)
            atomic_write(done, json.dumps({"library": str(lib), "source_hash": source_hash,
                                           "compiler": compiler}) + "\n")
        if manifest.is_file():
            built = replace(OpenVinsBuild.from_file(manifest), seconds=0.0)
        else:
            br_dir.mkdir(parents=True, exist_ok=True)
            module = _build_bridge(lib_dir / "source", lib, br_dir, jobs=_jobs(jobs), progress=progress)
            built = OpenVinsBuild(library=str(lib), source=str(lib_dir / "source"), bridge=str(module),
                                  source_hash=source_hash, bridge_hash=bridge_source_hash(),
                                  library_key=lib_key, bridge_key=br_key, compiler=compiler,
                                  seconds=round(time.perf_counter() - t0, 1))
            atomic_write(manifest, built.to_json())
    atomic_write(root / "current.json", built.to_json())
    return built


def current_build() -> tuple[OpenVinsBuild | None, str]:
    """The build the adapter uses and why: ``$VIO_GYM_OPENVINS`` (a manifest) or ``current.json``.

    Returns ``(build, "")`` when usable, else ``(None, reason with the command that builds it)``.
    """
    return kit.current_manifest(OpenVinsBuild, env_var="VIO_GYM_OPENVINS", cache_dir=openvins_cache_dir(),
                                command=BUILD_COMMAND, bridge_hash=bridge_source_hash())


def is_own_build(manifest: str | PathLike[str]) -> bool:
    """True if ``manifest`` is a build vio_gym made: the manifest, its bridge, its library
    and its source all lie in vio_gym's OpenVINS cache, and the bridge is an extension
    module (see :mod:`vio_gym.trust`: another manifest names code to load)."""
    return kit.is_manifest_in(manifest, OpenVinsBuild, openvins_cache_dir())
