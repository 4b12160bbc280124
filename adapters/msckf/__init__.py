"""Stereo MSCKF in the OpenVINS / S-MSCKF line (entry point ``msckf``).

The main loop (:meth:`Msckf.step`) reads like the algorithm::

    propagate(t)                 # IMU mean (vio_gym.imu) + error-state covariance
    feats = track(observation)   # KLT stereo front-end (vio_gym_adapters.frontend)
    augment()                    # clone the IMU pose into the window
    update_and_marginalize()     # triangulate, nullspace-project, chi2-gate, QR-compress,
                                 # EKF update; drop the oldest clone when the window is full

Modules follow the mathematics: :mod:`.state` (state, covariance helper),
:mod:`.propagator`, :mod:`.triangulation`, :mod:`.updater`, :mod:`.features`,
:mod:`.config` (``MsckfConfig``, the typed defaults).
"""

from vio_gym_adapters.msckf.config import MsckfConfig
from vio_gym_adapters.msckf.msckf import Msckf

__all__ = ["Msckf", "MsckfConfig"]
