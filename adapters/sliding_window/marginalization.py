"""Marginalisation of the oldest keyframe into a prior, by Schur complement.

When the window is full the oldest keyframe ``x_0`` leaves it. The factors touching it
— the previous prior, the IMU factor ``0 -> 1`` and every reprojection of the landmarks
observed from ``x_0`` (all their observations, so each measurement is used exactly
once) — are linearised at the current estimate into ``H, b`` over ``(x_0, landmarks,
remaining states)``. Landmarks and then ``x_0`` are eliminated:

    H* = H_rr - H_rm H_mm^-1 H_mr,      b* = b_r - H_rm H_mm^-1 b_m

and ``(H*, b*)`` becomes a :class:`~.factors.Prior` on the remaining states, kept at
its linearisation point (first-estimate Jacobians, see :class:`~.factors.Prior`).

Approximation (documented, as in VINS-Mono and OKVIS): only the prior keeps its first
estimate; the other factors of the same states are re-linearised at the current
estimate, so over long runs a little spurious information can enter the unobservable
directions (global position and yaw). Huber weights are frozen at their current values.
The marginalised landmarks leave the window; a feature still tracked later starts a
new landmark from its next keyframe observation.
"""

from __future__ import annotations

import numpy as np

from .factors import Prior
from .preintegration import STATE_DIM
from .solver import Graph, eliminate_landmarks, linearize


def marginalize_oldest(graph: Graph, huber: float) -> tuple[Prior, np.ndarray]:
    """The prior left by removing state 0, and the mask of landmarks removed with it."""
    obs = graph.obs
    L = graph.landmarks.shape[0]
    gone = np.zeros(L, bool)
    gone[obs.landmark[obs.state == 0]] = True
    obs_mask = gone[obs.landmark]
    imu_mask = [i == 0 or j == 0 for i, j, _ in graph.imu]
    lin = linearize(graph, huber, obs_mask=obs_mask, imu_mask=imu_mask, use_prior=True)
    H, b, _ = eliminate_landmarks(lin, 0.0, landmark_mask=gone)
    m = slice(0, STATE_DIM)
    r = slice(STATE_DIM, H.shape[0])
    Hmm = H[m, m] + 1e-9 * np.eye(STATE_DIM)
    Hmm_inv = np.linalg.inv(0.5 * (Hmm + Hmm.T))
    H_star = H[r, r] - H[r, m] @ Hmm_inv @ H[m, r]
    b_star = b[r] - H[r, m] @ Hmm_inv @ b[m]
    prior = Prior.from_information(graph.keys[1:], graph.states[1:], H_star, b_star)
    return prior, gone
