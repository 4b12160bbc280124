"""Stereo visual odometry fused with the gyroscope (C++, OpenCV), a vio_gym agent through the native plug-in kit.

The C++ is ``bridge/stereo_vo.cpp``; this file is the Python half of the mapping: which
bridge, and the episode's settings file written from the *believed* calibration. The kit
(:class:`vio_gym_adapters.native.NativeEstimator`) builds the bridge into vio_gym's cache
on the first episode (content-keyed, locked, logged), runs it in a worker process per
episode (a crash or hang is a failed episode) and reads its state back.
"""

from __future__ import annotations

from pathlib import Path

from vio_gym_adapters.native import NativeEstimator

from vio_gym.errors import EstimatorError

#: the estimator's settings and their defaults (override with ``config:`` in a scenario)
DEFAULTS = {"max_features": 200, "min_distance": 20.0, "min_inliers": 12, "ransac_px": 1.5,
            "gyro_weight": 0.5, "max_depth": 40.0, "max_lost_frames": 5, "max_rot_jump_deg": 5.0,
            "max_trans_jump": 0.5}


class StereoVO(NativeEstimator):
    """KLT stereo landmarks + PnP RANSAC with the gyroscope as rotation prior, in C++."""

    system = "stereo_vo"
    label = "stereo_vo"
    bridge_dir = Path(__file__).resolve().parent / "bridge"
    bridge_module = "_stereo_vo"
    packages = ("libopencv-dev", "libeigen3-dev")

    def __init__(self, **options: float) -> None:
        unknown = sorted(set(options) - set(DEFAULTS) - {"timeout", "open_timeout", "workdir"})
        if unknown:
            raise EstimatorError(f"unknown option {unknown[0]!r}; known: {sorted(DEFAULTS)}", field=unknown[0])
        kit = {k: options.pop(k) for k in ("timeout", "open_timeout", "workdir") if k in options}
        super().__init__(**kit)
        self.settings = {**DEFAULTS, **options}

    def write_config(self, workdir: Path, calibration, seed):
        lines = ["%YAML:1.0", f"width: {calibration.cameras[0].width}",
                 f"height: {calibration.cameras[0].height}"]
        for i, cam in enumerate(calibration.cameras[:2]):
            lines += [f"cam{i}_intrinsics: [{', '.join(map(repr, map(float, cam.intrinsics)))}]",
                      f"cam{i}_model: {cam.distortion_model}",
                      f"cam{i}_distortion: [{', '.join(map(repr, map(float, cam.distortion))) or '0.0'}]",
                      f"cam{i}_T_B_C: [{', '.join(repr(float(x)) for x in cam.T_B_C.ravel())}]"]
        lines += [f"{k}: {v!r}" for k, v in self.settings.items()]
        path = workdir / "stereo_vo.yaml"
        path.write_text("\n".join(lines) + "\n")
        return path
