"""vio_gym: the robustness of visual-inertial odometry as a test suite."""

__version__ = "0.1.0"
