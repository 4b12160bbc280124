"""ORB-SLAM3 as an agent: settings writer, worker process, adapter (extra ``vio-gym[orbslam3]``).

``OrbSlam3`` is registered as the estimator ``orbslam3``. Importing this package does not
import pyorbslam3; only the worker process does.
"""

from vio_gym_adapters.orbslam3.adapter import OrbSlam3, map_state, read_euroc_trajectory
from vio_gym_adapters.orbslam3.settings import (
    OrbSlam3Options,
    keys_reaching_orbslam3,
    read_settings,
    settings_entries,
    settings_text,
    write_settings,
)

__all__ = ["OrbSlam3", "OrbSlam3Options", "map_state", "read_euroc_trajectory", "settings_entries",
           "settings_text", "write_settings", "read_settings", "keys_reaching_orbslam3"]
