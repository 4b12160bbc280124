"""Belief errors scheduled mid-run on the synthetic tunnel: the cameras that move are
re-rendered from the scene, exactly as the sequence renders a camera with the changed
extrinsic, and the estimator meets the inconsistency of the constant belief error."""

from __future__ import annotations

import numpy as np
import pytest

from vio_gym.env import VioEnv
from vio_gym.errors import PerturbationError
from vio_gym.wrappers import perturb
from vio_gym.wrappers.testing import rollout

ONSET = 0.5
#: the tunnel's first scene in a process takes ~45 s to build (its texture atlas)
pytestmark = pytest.mark.slow


def _tunnel():
    return VioEnv("synthetic/tunnel", sequence_options={"duration": 1.0})


@pytest.mark.parametrize("entry", [
    {"name": "ExtrinsicTranslationError", "offset": 3.0, "axis": "x"},
    {"name": "ExtrinsicTranslationError", "offset": -2.0, "axis": "z", "mode": "per_camera", "cameras": [1]},
    {"name": "ExtrinsicRotationError", "angle": 1.0, "axis": "y"},
])
def test_after_onset_the_images_are_the_changed_cameras_renderings(entry):
    env = perturb(_tunnel(), [{**entry, "at": f"{ONSET} s"}])
    obs, info = rollout(env, seed=0, steps=14)
    seq = env.unwrapped.sequence
    assert info["calibration"] == seq.calibration  # the belief stays nominal
    world = env._world(seq.calibration, 1.0)
    for k in (3, 9, 13):
        after = float(obs[k]["t"]) - float(obs[0]["t"]) >= ONSET
        for c, name in enumerate(("cam0", "cam1")):
            cam = world.cameras[c] if after else seq.calibration.cameras[c]
            expected = seq.render_view(k, cam, c) if after else seq.images(k)[c]
            assert np.array_equal(obs[k][name], expected), (k, name)
    changed = [not np.array_equal(obs[13][n], seq.images(13)[i]) for i, n in enumerate(("cam0", "cam1"))]
    assert changed == [entry.get("cameras") != [1], True]


def test_a_moved_camera_shows_true_points_where_the_belief_error_predicts_them():
    """True-world points (from the rendered depth) seen by the moved camera, predicted with
    the nominal calibration, err as the constant belief error's predictions of the true
    image err: same direction, same size (to first order in the offset)."""
    entry = {"name": "ExtrinsicTranslationError", "offset": 4.0, "axis": "x"}
    const = perturb(_tunnel(), [entry])
    _, info = const.reset(seed=0)
    seq = const.unwrapped.sequence
    true = seq.calibration.cameras[0]
    believed = info["calibration"].cameras[0]
    env = perturb(_tunnel(), [{**entry, "at": 0.0}])
    env.reset(seed=0)
    moved = env._world(seq.calibration, 1.0).cameras[0]
    k = 5
    depth = seq.depth(k, 0)
    v, u = np.mgrid[40:depth.shape[0] - 40:37, 40:depth.shape[1] - 40:37]
    uv = np.stack([u.ravel(), v.ravel()], axis=1).astype(float)
    z = depth[v.ravel(), u.ravel()]
    ok = np.isfinite(z) & (z < 30)
    uv, z = uv[ok], z[ok]
    xy = true.undistort_points(uv)
    P_C = np.c_[xy * z[:, None], z]
    P_B = P_C @ true.T_B_C[:3, :3].T + true.T_B_C[:3, 3]

    def seen_by(cam):
        T = np.linalg.inv(cam.T_B_C)
        return cam.project(P_B @ T[:3, :3].T + T[:3, 3])[0]

    r_belief = seen_by(believed) - uv          # predicted (believed) - seen (true image)
    r_world = uv - seen_by(moved)              # predicted (nominal) - seen (moved camera)
    size = np.linalg.norm(r_belief, axis=1)
    assert size.mean() > 1.0
    assert np.all(np.linalg.norm(r_world - r_belief, axis=1) < 0.05 * size + 0.02)


def test_a_re_rendered_camera_comes_before_the_image_wrappers():
    env = perturb(_tunnel(), [{"name": "Photometric", "brightness": -20},
                              {"name": "ExtrinsicTranslationError", "offset": 2.0, "at": 0.5}])
    with pytest.raises(PerturbationError, match="before \\(inside\\) Photometric") as exc:
        env.reset(seed=0)
    assert exc.value.field == "[1] ExtrinsicTranslationError"
    # a rig rotation after an image wrapper warps instead (no error)
    env = perturb(_tunnel(), [{"name": "Photometric", "brightness": -20},
                              {"name": "ExtrinsicRotationError", "angle": 1.0, "at": 0.5}])
    obs, _ = rollout(env, seed=0, steps=12)
    assert len(obs) == 13
