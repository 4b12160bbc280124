"""Keyframe-based sliding-window visual-inertial optimiser (the ``sliding_window`` estimator).

Modules, along the algorithm:
- :mod:`.preintegration`: on-manifold IMU preintegration with bias Jacobians (Forster);
- :mod:`.factors`: keyframe states, vectorised stereo reprojection factors, priors;
- :mod:`.solver`: Levenberg-Marquardt with a Schur complement on landmarks, Huber loss;
- :mod:`.marginalization`: Schur complement of the oldest keyframe into a prior;
- :mod:`.estimator`: the loop (preintegrate, track, select keyframe, optimise, marginalise);
- :mod:`.config`: :class:`SlidingWindowConfig`, every setting with its default;
- :mod:`.so3`: fast single-vector SO(3) maps, same convention as :mod:`vio_gym.geometry`.

The visual front-end (:mod:`vio_gym_adapters.frontend`) and the initialiser
(:mod:`vio_gym_adapters.initialization`) are shared with ``msckf``.

Example::

    from vio_gym_adapters.sliding_window import SlidingWindow
    est = SlidingWindow(window_size=8)
    est.reset(sequence.calibration, seed=0)
    estimate = est.step({"cam0": img0, "cam1": img1, "imu": imu_rows, "t": t})
    est.diagnostics()  # info_rank, info_dim, jacobian_cond, hessian_min_eig, ...
"""

from .config import SlidingWindowConfig
from .estimator import SlidingWindow, hessian_diagnostics

__all__ = ["SlidingWindow", "SlidingWindowConfig", "hessian_diagnostics"]
