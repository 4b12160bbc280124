"""OpenVINS built from source as a live agent (estimator ``openvins``).

:mod:`.build` builds OpenVINS's library and vio_gym's bridge (``bridge/``) into the cache
(``vio-gym build openvins --source DIR_OR_TARBALL``); :mod:`.config` assembles each
episode's settings; :mod:`.adapter` runs OpenVINS in a worker process. Importing this
package imports neither OpenVINS nor the bridge; only the worker does.
"""

from vio_gym_adapters.openvins.adapter import OpenVins
from vio_gym_adapters.openvins.build import (
    BUILD_COMMAND,
    DEBIAN_PACKAGES,
    OpenVinsBuild,
    build_openvins,
    check_requirements,
    current_build,
    missing_requirements,
)
from vio_gym_adapters.openvins.config import VIO_GYM_DEFAULTS, episode_settings, read_opencv_yaml

__all__ = ["OpenVins", "OpenVinsBuild", "build_openvins", "current_build", "check_requirements",
           "missing_requirements", "BUILD_COMMAND", "DEBIAN_PACKAGES", "VIO_GYM_DEFAULTS",
           "episode_settings", "read_opencv_yaml"]
