"""Build SchurVINS's core (no ROS, no catkin) and vio_gym's bridge into the vio_gym cache.

``build_schurvins(source)`` takes the SchurVINS source as ``../shared/third_party`` ships it
(a folder or tarball holding ``SchurVINS/`` -- bytedance/SchurVINS, built on SVO 2.0 -- and
the three small dependencies upstream fetches with vcs-import: ``minkindr/``,
``eigen_checks/``, ``fast_neon/``), checks the Debian packages it needs, copies the parts
it reads into ``<cache>/schurvins/lib-<key>/source`` and builds the shared library
``schurvins_core`` there out of tree with vio_gym's own CMake (``library/CMakeLists.txt``:
the core packages only; loop closing, global map, GPU and ROS off; no ``-Werror``, no
``-march=native`` unless asked). Upstream's ``svo/frame_handler_base.h`` includes a ROS
parameter helper it does not use (``vikit/params_helper.h``): the build puts an empty
header of that name on the include path; the source tree itself is never modified.
Then it builds the bridge module ``_svo_bridge`` from ``bridge/`` against the library.

The mechanics are the native plug-in kit's (:mod:`vio_gym_adapters.native.build`), as
OpenVINS's: the tools check, the content-keyed cache, the lock, the logged CMake steps with
a progress line and a failure naming its log, ``manifest.json`` written last (a second call
returns at once). The bridge is a kit bridge (``vio_gym_native.hpp``,
``vio_gym_add_bridge``), so its key covers the kit's header too; the library's key does
not (a change to the bridge or the kit rebuilds the bridge only, in about a minute).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from os import PathLike
from pathlib import Path

from vio_gym_adapters.native import build as kit
from vio_gym_adapters.native.build import (
    ManifestFile,
    SourceTree,
    cmake_bridge,
    compiler_identity,
    content_key,
    jobs_or_cpus,
    locked,
    package_versions,
    run_logged,
)

from vio_gym.atomic import atomic_write
from vio_gym.errors import BuildError

__all__ = ["DEBIAN_PACKAGES", "BUILD_COMMAND", "SchurVinsBuild", "SchurVinsSource", "build_schurvins",
           "current_build", "is_own_build", "missing_requirements", "check_requirements"]

#: Bumped when the way the library is configured or built changes (part of its cache key).
LIBRARY_BUILDER_VERSION = 1
#: Bumped when the bridge's build changes in a way its source hash does not show.
BRIDGE_BUILDER_VERSION = 1

#: Debian packages SchurVINS's core is built against (``../shared/third_party/README.md``).
DEBIAN_PACKAGES = (
    "libgoogle-glog-dev", "libgflags-dev", "libyaml-cpp-dev", "libopengv-dev", "libopencv-dev",
    "libeigen3-dev", "libboost-system-dev", "libboost-filesystem-dev", "libboost-thread-dev",
)

#: The parts of the source the build reads (relative to the folder holding ``SchurVINS/``).
SOURCE_PARTS = (
    "SchurVINS/svo", "SchurVINS/svo_common", "SchurVINS/svo_direct", "SchurVINS/svo_tracker",
    "SchurVINS/svo_img_align", "SchurVINS/svo_vio_common", "SchurVINS/rpg_common",
    "SchurVINS/vikit/vikit_common", "SchurVINS/vikit/vikit_cameras", "SchurVINS/vikit/vikit_solver",
    "SchurVINS/svo_ros/param", "minkindr/minkindr", "eigen_checks", "fast_neon",
)
SOURCE_FILES = ("SchurVINS/LICENSE",)
#: The file that marks the root of a SchurVINS source (a tarball may wrap it in one folder).
MARKER = "SchurVINS/svo/src/schur_vins.cpp"

HERE = Path(__file__).resolve().parent
LIBRARY_DIR = HERE / "library"
BRIDGE_DIR = HERE / "bridge"
BRIDGE_MODULE = "_svo_bridge"
LIBRARY_TARGET = "schurvins_core"
BUILD_COMMAND = "vio-gym build schurvins --source DIR_OR_TARBALL"
#: The empty stand-in for vikit_ros's ROS parameter helper (see the module docstring).
STANDIN_HEADER = "vikit/params_helper.h"


def schurvins_cache_dir() -> Path:
    """``<vio_gym cache root>/schurvins``: libraries, bridges and the ``current.json`` pointer."""
    from vio_gym.data.frame_cache import cache_root

    return cache_root() / "schurvins"


@dataclass(frozen=True)
class SchurVinsBuild(ManifestFile):
    """A finished build: where the library, its source copy and the bridge module are.

    Attributes:
        library: path of ``libschurvins_core.so``.
        source: the copied source the library was built from (``SchurVINS/svo_ros/param``
            holds upstream's EuRoC settings).
        bridge: path of the ``_svo_bridge`` extension module.
        source_hash, bridge_hash: content hashes of the two sources.
        library_key, bridge_key: cache keys of the two build folders.
        compiler: first line of the C++ compiler's ``--version``.
        library_seconds, library_cpu_seconds: wall and CPU time of the library's compile
            (as measured when it was built).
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
    library_seconds: float = 0.0
    library_cpu_seconds: float = 0.0
    seconds: float = 0.0

    @property
    def stereo_params(self) -> Path:
        """SchurVINS's own ``svo_ros/param/vio_stereo.yaml`` in the built source."""
        return Path(self.source) / "SchurVINS" / "svo_ros" / "param" / "vio_stereo.yaml"


# -- requirements --------------------------------------------------------------------------
def missing_requirements(packages: Sequence[str] = DEBIAN_PACKAGES) -> list[str]:
    """Debian packages to install before building (:func:`vio_gym_adapters.native.build.missing_requirements`)."""
    return kit.missing_requirements(packages)


def check_requirements(packages: Sequence[str] = DEBIAN_PACKAGES) -> None:
    """Raise one :class:`BuildError` line naming the ``apt-get install`` to run, if any is missing."""
    kit.check_requirements(packages)


# -- the source ----------------------------------------------------------------------------
class SchurVinsSource(SourceTree):
    """A SchurVINS source folder or tarball, read as ``(relative path, bytes)`` of its parts
    (:class:`~vio_gym_adapters.native.build.SourceTree`).

    The root holds ``SchurVINS/svo/src/schur_vins.cpp`` and the dependency folders
    ``minkindr``, ``eigen_checks`` and ``fast_neon``. Hidden files and ``build*`` folders
    are skipped.
    """

    label = "SchurVINS"
    marker = MARKER
    parts = SOURCE_PARTS
    files_read = SOURCE_FILES

    def check(self, present: set[str]) -> None:
        lacking = [d for d in ("minkindr", "eigen_checks", "fast_neon") if d not in present]
        if lacking:
            raise BuildError(f"the SchurVINS source lacks {', '.join(lacking)} (upstream's vcs-import "
                             "dependencies, which ../shared/third_party's tarball holds)",
                             file=self.path, field="--source")


def _folder_hash(folder: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(folder.iterdir()):
        if p.is_file() and p.suffix in (".cpp", ".h", ".txt"):
            h.update(p.name.encode() + b"\0" + hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def bridge_source_hash() -> str:
    """Content hash of the bridge's own source (``bridge/``: C++ and CMake files) and the kit's header and CMake file."""
    return kit.bridge_hash(BRIDGE_DIR)


def library_cmake_args(*, march_native: bool = False) -> list[str]:
    """CMake arguments of the library (besides the source paths)."""
    return ["-DCMAKE_BUILD_TYPE=Release", f"-DSCHURVINS_MARCH_NATIVE={'ON' if march_native else 'OFF'}"]


def library_key(source_hash: str, compiler: str, *, march_native: bool = False) -> str:
    """Cache key of a library build: source content, our CMake, compiler, dependency versions."""
    return content_key({"source": source_hash, "cmake": _folder_hash(LIBRARY_DIR), "compiler": compiler,
                        "args": library_cmake_args(march_native=march_native),
                        "packages": package_versions(DEBIAN_PACKAGES), "builder": LIBRARY_BUILDER_VERSION})


def bridge_key(lib_key: str, compiler: str) -> str:
    """Cache key of a bridge build: its library, its own source and the kit's, the Python ABI, pybind11."""
    return kit.system_bridge_key(lib_key, bridge_source_hash(), compiler, BRIDGE_BUILDER_VERSION)


def _children_cpu() -> float:
    t = os.times()
    return t.children_user + t.children_system


def _build_library(source: SchurVinsSource, source_hash: str, folder: Path, *, jobs: int,
                   march_native: bool, progress: Callable[[str], None] | None) -> Path:
    """Copy the source in and build ``schurvins_core`` out of tree; returns the library path."""
    src = folder / "source"
    if not (src / ".complete").is_file():
        import shutil

        shutil.rmtree(src, ignore_errors=True)
        if progress:
            progress(f"schurvins: copying the source from {source.path}")
        source.copy_to(src)
        atomic_write(src / ".complete", source_hash + "\n")
    standin = folder / "standin"
    (standin / STANDIN_HEADER).parent.mkdir(parents=True, exist_ok=True)
    atomic_write(standin / STANDIN_HEADER,
                 "// vio_gym: empty stand-in for vikit_ros's ROS parameter helper, which\n"
                 "// svo/frame_handler_base.h includes and does not use\n#pragma once\n")
    build = folder / "build"
    log = folder / "build.log"
    run_logged(["cmake", "-S", str(LIBRARY_DIR), "-B", str(build), f"-DSCHURVINS_ROOT={src}",
                 f"-DSTANDIN_DIR={standin}", *library_cmake_args(march_native=march_native)],
                log, what="schurvins: configure", progress=progress)
    run_logged(["cmake", "--build", str(build), "--target", LIBRARY_TARGET, "--", f"-j{jobs}"],
                log, what="schurvins: build", progress=progress)
    lib = build / f"lib{LIBRARY_TARGET}.so"
    if not lib.is_file():
        raise BuildError(f"the build finished without {lib.name}; full log", file=log)
    return lib


def _build_bridge(lib: Path, folder: Path, *, jobs: int, progress: Callable[[str], None] | None) -> Path:
    return cmake_bridge(BRIDGE_DIR, folder, BRIDGE_MODULE, jobs=jobs, what="bridge", progress=progress,
                        defines={"SCHURVINS_LIBRARY": str(lib),
                                 "SCHURVINS_CMAKE": str(lib.parent / "schurvins_core.cmake")})


def build_schurvins(source: str | PathLike[str], *, jobs: int | None = None,
                    progress: Callable[[str], None] | None = None,
                    packages: Sequence[str] = DEBIAN_PACKAGES, march_native: bool = False) -> SchurVinsBuild:
    """Build SchurVINS's core library and vio_gym's bridge (or find them in the cache).

    Args:
        source: the SchurVINS source folder or tarball (see the module docstring).
        jobs: parallel compile jobs (default: the number of CPUs).
        progress: called with one short line per build step.
        packages: the Debian packages to require (default :data:`DEBIAN_PACKAGES`).
        march_native: compile for this machine's CPU (upstream's default; not portable).

    Returns:
        The build, also recorded as ``<cache>/schurvins/current.json`` for the adapter.

    Raises:
        BuildError: a missing package or tool (naming the ``apt-get install`` to run), a
            source that is not SchurVINS, or a failed compile (naming the full log).
    """
    t0 = time.perf_counter()
    src = SchurVinsSource(source)
    check_requirements(packages)
    compiler = compiler_identity()
    source_hash = src.content_hash()
    lib_key = library_key(source_hash, compiler, march_native=march_native)
    br_key = bridge_key(lib_key, compiler)
    root = schurvins_cache_dir()
    lib_dir, br_dir = root / f"lib-{lib_key}", root / f"bridge-{br_key}"
    manifest = br_dir / "manifest.json"
    with locked(root / f"lib-{lib_key}.lock"):
        done = lib_dir / "library.json"
        if done.is_file():
            info = json.loads(done.read_text())
        else:
            lib_dir.mkdir(parents=True, exist_ok=True)
            w0, c0 = time.perf_counter(), _children_cpu()
            lib = _build_library(src, source_hash, lib_dir, jobs=jobs_or_cpus(jobs), march_native=march_native,
                                 progress=progress)
            info = {"library": str(lib), "source_hash": source_hash, "compiler": compiler,
                    "seconds": round(time.perf_counter() - w0, 1),
                    "cpu_seconds": round(_children_cpu() - c0, 1)}
            atomic_write(done, json.dumps(info) + "\n")
        lib = Path(info["library"])
        if manifest.is_file():
            built = replace(SchurVinsBuild.from_file(manifest), seconds=0.0)
        else:
            br_dir.mkdir(parents=True, exist_ok=True)
            module = _build_bridge(lib, br_dir, jobs=jobs_or_cpus(jobs), progress=progress)
            built = SchurVinsBuild(library=str(lib), source=str(lib_dir / "source"), bridge=str(module),
                                   source_hash=source_hash, bridge_hash=bridge_source_hash(),
                                   library_key=lib_key, bridge_key=br_key, compiler=compiler,
                                   library_seconds=float(info.get("seconds", 0.0)),
                                   library_cpu_seconds=float(info.get("cpu_seconds", 0.0)),
                                   seconds=round(time.perf_counter() - t0, 1))
            atomic_write(manifest, built.to_json())
    atomic_write(root / "current.json", built.to_json())
    return built


def current_build() -> tuple[SchurVinsBuild | None, str]:
    """The build the adapter uses and why: ``$VIO_GYM_SCHURVINS`` (a manifest) or ``current.json``.

    Returns ``(build, "")`` when usable, else ``(None, reason with the command that builds it)``.
    """
    return kit.current_manifest(SchurVinsBuild, env_var="VIO_GYM_SCHURVINS", cache_dir=schurvins_cache_dir(),
                                command=BUILD_COMMAND, bridge_hash=bridge_source_hash())


def is_own_build(manifest: str | PathLike[str]) -> bool:
    """True if ``manifest`` is a build vio_gym made: the manifest, its bridge, its library
    and its source all lie in vio_gym's SchurVINS cache, and the bridge is an extension
    module (see :mod:`vio_gym.trust`: another manifest names code to load)."""
    return kit.is_manifest_in(manifest, SchurVinsBuild, schurvins_cache_dir())
