"""SchurVINS built from source as a live agent (estimator ``schurvins``).

:mod:`.build` builds SchurVINS's core (SVO 2.0 with the Schur-complement VIO) and vio_gym's
bridge (``bridge/``) into the cache (``vio-gym build schurvins --source DIR_OR_TARBALL``)
with vio_gym's own CMake (``library/``) over the unmodified source; :mod:`.config`
assembles each episode's options and calibration; :mod:`.adapter` runs SchurVINS in a
worker process. Importing this package imports neither SchurVINS nor the bridge; only the
worker does. The ROS route stays as the external-process estimator ``schurvins_ros``.
"""

from vio_gym_adapters.schurvins.adapter import SchurVinsLive
from vio_gym_adapters.schurvins.build import (
    BUILD_COMMAND,
    DEBIAN_PACKAGES,
    SchurVinsBuild,
    build_schurvins,
    check_requirements,
    current_build,
    missing_requirements,
)
from vio_gym_adapters.schurvins.config import VIO_GYM_DEFAULTS, episode_settings, read_params

__all__ = ["SchurVinsLive", "SchurVinsBuild", "build_schurvins", "current_build", "check_requirements",
           "missing_requirements", "BUILD_COMMAND", "DEBIAN_PACKAGES", "VIO_GYM_DEFAULTS",
           "episode_settings", "read_params"]
