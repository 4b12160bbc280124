"""vio_gym: the robustness of visual-inertial odometry as a test suite."""

__version__ = "0.1.0"

# The gymnasium ids (vio_gym/SyntheticTunnel-v0, ...) are registered now if gymnasium is
# imported, else the moment it is: ``import vio_gym`` itself imports neither gymnasium
# nor numpy, so the ``vio-gym`` command starts fast (vio_gym/_gym_hook.py).
from vio_gym._gym_hook import register_when_gymnasium_imported as _register  # noqa: E402

_register()
del _register
