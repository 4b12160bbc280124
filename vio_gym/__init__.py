"""vio_gym: the robustness of visual-inertial odometry as a test suite."""

__version__ = "0.1.0"

# Register the gymnasium ids (vio_gym/SyntheticTunnel-v0, ...): entry-point strings only.
import vio_gym.env.registration  # noqa: E402, F401
