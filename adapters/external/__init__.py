"""External estimator processes (OpenVINS, SchurVINS, AirSLAM, ORB-SLAM3 binaries) from spec files.

A spec (``specs/<system>.yaml``) says how to export the perturbed stream, which
calibration dialect to write, the command, its working folder and timeout, and where the
trajectory appears in which format and frame (:mod:`.spec`). :mod:`.dialects` writes the
files each system reads; :mod:`.adapter` runs it (:class:`ExternalProcess`,
:func:`run_offline_episode`).
"""

from vio_gym_adapters.external.adapter import (
    AirSlam,
    ExternalProcess,
    OpenVinsRos,
    OrbSlam3Upstream,
    SchurVins,
    TrajectoryReplay,
    read_trajectory,
    run_offline_episode,
)
from vio_gym_adapters.external.dialects import (
    DIALECTS,
    write_airslam,
    write_dialect,
    write_openvins,
    write_orbslam3,
    write_schurvins,
)
from vio_gym_adapters.external.spec import SPEC_DIR, ExternalSpec, load_spec, parse_spec

__all__ = ["ExternalProcess", "OpenVinsRos", "SchurVins", "AirSlam", "OrbSlam3Upstream",
           "TrajectoryReplay", "run_offline_episode", "read_trajectory", "DIALECTS", "write_dialect",
           "write_openvins", "write_schurvins", "write_airslam", "write_orbslam3", "ExternalSpec",
           "load_spec", "parse_spec", "SPEC_DIR"]
