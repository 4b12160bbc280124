"""The actor's per-primitive pixel boxes, projected all at once, are the boxes projected one
primitive at a time (the pixels the cast tests depend on them)."""

from __future__ import annotations

import numpy as np
import pytest

from vio_gym.data.synthetic import actors
from vio_gym.env import VioEnv
from vio_gym.wrappers import Occlusion


@pytest.mark.parametrize(("rate", "footprint"), [(0.0335, "person"), (0.3, "machine"), (0.9, "machine")])
def test_boxes_at_once_are_the_boxes_one_at_a_time(rate, footprint):
    env = Occlusion(VioEnv("synthetic/tunnel", sequence_options={"duration": 20.0}), rate=rate, dynamics=5.0,
                    style="rendered", footprint=footprint)
    env.reset(seed=0)
    seq = env.unwrapped.sequence
    cam = seq.calibration.cameras[0]
    view = seq._get_renderers()[0].actor_view()
    seen = 0
    for k in range(0, 200, 13):
        _, prims = env.actor_pose(k)
        T_W_B = seq.motion.pose(np.array([seq.frame_times[k]]))[0]
        prims_C = prims.transformed(np.linalg.inv(T_W_B @ cam.T_B_C))
        at_once = actors._boxes(prims_C, view.cam, view.rays)
        assert at_once == actors.boxes_per_primitive(prims_C, view.cam, view.rays)
        seen += sum(b is not None for b in at_once)
    assert seen > 0
    # behind the camera: no boxes; straddling the camera's plane: the whole image
    behind = prims_C.transformed(np.diag([1.0, 1.0, -1.0, 1.0]))
    assert actors._boxes(behind, view.cam, view.rays) == actors.boxes_per_primitive(behind, view.cam, view.rays)
    assert all(b is None for b in actors._boxes(behind, view.cam, view.rays))
    T = np.eye(4)
    T[2, 3] = -float(np.median(prims_C.c[:, 2]))
    straddle = prims_C.transformed(T)
    boxes = actors._boxes(straddle, view.cam, view.rays)
    assert boxes == actors.boxes_per_primitive(straddle, view.cam, view.rays)
    assert (0, cam.height, 0, cam.width) in boxes
