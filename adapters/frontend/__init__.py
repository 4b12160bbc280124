"""Stereo visual front-end shared by the reference estimators (``msckf``, ``sliding_window``).

The tracker turns a stream of rectified-or-not stereo pairs into feature tracks, in the
OpenVINS ``ov_core/track`` / S-MSCKF ``image_processor`` line:

1. temporal tracking on the left camera by pyramidal KLT (optionally seeded with the
   rotation predicted from the gyroscope),
2. outlier rejection by RANSAC on the temporal epipolar geometry (two-point with the gyro
   rotation, else a fundamental matrix); the tracks of a second rigid motion as large as
   a fifth of all tracks are kept too (an object moving with the camera can outnumber
   the scene: the estimators, which have the IMU, tell the two apart),
3. left-right matching by KLT across the stereo pair, through cam1's image re-rendered in
   cam0's orientation and intrinsics (:mod:`.rectification`: any rotation between the
   cameras, e.g. the Alphasense Core's second camera mounted upside down), accepted only
   when the match lies on the epipolar line of the *believed* stereo extrinsic (so a
   calibration error in the belief rejects matches the way it would on a real rig),
4. new corners (FAST, as OpenVINS, or Shi-Tomasi) spread by a grid, away from existing
   tracks.

Every coordinate handed out is also undistorted with the believed
:meth:`~vio_gym.calibration.CameraCalibration.undistort_points`.

API (stable; the optimiser consumes it too)::

    from vio_gym_adapters.frontend import StereoTracker, TrackerConfig, FrameFeatures

    tracker = StereoTracker(calibration, TrackerConfig())
    feats = tracker.track(t, cam0, cam1, R_C0prev_C0=None)   # -> FrameFeatures
    feats.ids      # (N,) int64, a feature's id is kept while it is tracked
    feats.xy0      # (N,2) undistorted normalised coordinates (x/z, y/z) in cam0
    feats.xy1      # (N,2) same in cam1; NaN where there is no stereo match
    feats.stereo   # (N,) bool, True where xy1 is valid
    feats.uv0, feats.uv1   # raw (distorted) pixels; uv1 NaN where no match
    feats.age      # (N,) frames the feature has been tracked (1 = new this frame)

    feats = tracker.track(t, cam0, cam1, stereo=False)      # left camera only ...
    feats = tracker.match_stereo()                           # ... cam1 later, on demand

``R_C0prev_C0`` (optional) is the rotation of the current left camera in the previous
left camera frame (from integrated gyro); it seeds KLT so fast turns keep their tracks.
Ids are unique over the life of a tracker (and restart from 0 after :meth:`reset`).
"""

from vio_gym_adapters.frontend.tracker import FrameFeatures, StereoTracker, TrackerConfig

__all__ = ["FrameFeatures", "StereoTracker", "TrackerConfig"]
