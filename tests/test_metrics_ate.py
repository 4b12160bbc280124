"""ATE, association and alignment: identical to evo (the oracle) and physically sane."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from _metrics_trajectories import perturbed_estimate, random_rigid, smooth_trajectory, to_evo

from vio_gym.errors import TrajectoryError
from vio_gym.geometry import make_T
from vio_gym.metrics import associate, ate, fit_alignment, umeyama
from vio_gym.trajectory import Trajectory

evo_sync = pytest.importorskip("evo.core.sync")
from evo.core import metrics as evo_metrics  # noqa: E402
from evo.core.geometry import umeyama_alignment  # noqa: E402

REL = 1e-9
STATS = ("rmse", "mean", "median", "std", "min", "max", "sse")


def evo_ape(gt: Trajectory, est: Trajectory, *, scale: bool, max_diff=0.01, n=-1,
            relation="trans"):
    ref_e, est_e = evo_sync.associate_trajectories(to_evo(gt), to_evo(est), max_diff=max_diff)
    est_e = copy.deepcopy(est_e)
    r, t, s = est_e.align(ref_e, correct_scale=scale, n=n)
    pr = (evo_metrics.PoseRelation.translation_part if relation == "trans"
          else evo_metrics.PoseRelation.rotation_angle_deg)
    ape = evo_metrics.APE(pr)
    ape.process_data((ref_e, est_e))
    return ape.get_all_statistics(), (r, t, s), ref_e, est_e


def assert_stats_equal(ours, theirs):
    for k in STATS:
        assert getattr(ours, k) == pytest.approx(theirs[k], rel=REL, abs=1e-12), k


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_association_pairs_equal_evo(seed):
    gt = smooth_trajectory(600, rate=20.0, seed=seed, jitter=0.2)
    est = perturbed_estimate(gt, seed, time_jitter=0.012, drop=0.2)  # some beyond max_diff
    for a, b in ((gt, est), (est, gt)):        # both "shorter side" branches
        i_ref, i_est = associate(a.t, b.t, max_diff=0.01)
        ref_e, est_e = evo_sync.associate_trajectories(to_evo(a), to_evo(b), max_diff=0.01)
        np.testing.assert_array_equal(a.t[i_ref], ref_e.timestamps)
        np.testing.assert_array_equal(b.t[i_est], est_e.timestamps)
        assert 0 < i_ref.size < min(len(a), len(b))


def test_association_with_offset_equals_evo():
    gt = smooth_trajectory(400, seed=3)
    est = Trajectory(gt.t[::2] - 0.25 + 0.003, gt.T[::2])
    i_ref, i_est = associate(gt.t, est.t, max_diff=0.01, offset=0.25)
    ref_e, est_e = evo_sync.associate_trajectories(to_evo(gt), to_evo(est), max_diff=0.01,
                                                   offset_2=0.25)
    np.testing.assert_array_equal(gt.t[i_ref], ref_e.timestamps)
    np.testing.assert_array_equal(est.t[i_est], est_e.timestamps)
    assert i_ref.size == len(est)


def test_association_tie_goes_to_earlier_stamp_like_evo():
    t_ref = np.array([0.0, 0.02, 0.04])
    t_est = np.array([0.01, 0.03])
    i_ref, i_est = associate(t_ref, t_est, max_diff=0.01)
    ref_e, _ = evo_sync.associate_trajectories(
        to_evo(Trajectory(t_ref, np.tile(np.eye(4), (3, 1, 1)))),
        to_evo(Trajectory(t_est, np.tile(np.eye(4), (2, 1, 1)))), max_diff=0.01)
    np.testing.assert_array_equal(t_ref[i_ref], ref_e.timestamps)


@pytest.mark.parametrize("scale", [False, True])
def test_umeyama_equals_evo(scale):
    rng = np.random.default_rng(5)
    src = rng.normal(size=(200, 3)) * [5, 2, 0.5]
    R, t, s = random_rigid(7, 1.7 if scale else 1.0)
    dst = s * src @ R.T + t + rng.normal(0, 0.05, src.shape)
    ours = umeyama(src, dst, with_scale=scale)
    theirs = umeyama_alignment(src.T, dst.T, scale)
    np.testing.assert_allclose(ours[0], theirs[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ours[1], theirs[1], rtol=REL, atol=1e-12)
    assert ours[2] == pytest.approx(theirs[2], rel=REL)


@pytest.mark.parametrize("seed,scale", [(0, 1.0), (1, 1.0), (2, 0.37), (3, 2.5)])
def test_ate_translation_and_rotation_equal_evo(seed, scale):
    gt = smooth_trajectory(800, seed=seed, jitter=0.1)
    est = perturbed_estimate(gt, seed, scale=scale)
    use_scale = scale != 1.0
    res = ate(gt, est, align="sim3" if use_scale else "se3")
    trans, (r, t, s), ref_e, _ = evo_ape(gt, est, scale=use_scale)
    rot, *_ = evo_ape(gt, est, scale=use_scale, relation="rot")
    assert res.n_pairs == ref_e.num_poses
    np.testing.assert_allclose(res.alignment.R, r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.alignment.t, t, rtol=REL, atol=1e-10)
    assert res.alignment.scale == pytest.approx(s, rel=REL)
    assert_stats_equal(res.trans, trans)
    assert_stats_equal(res.rot, rot)


def test_ate_first_n_alignment_equals_evo():
    gt = smooth_trajectory(500, seed=11)
    est = perturbed_estimate(gt, 11, drop=0.0)
    res = ate(gt, est, align="se3", n_align=120)
    trans, (r, _, _), *_ = evo_ape(gt, est, scale=False, n=120)
    assert res.alignment.n_used == 120
    np.testing.assert_allclose(res.alignment.R, r, atol=1e-12)
    assert_stats_equal(res.trans, trans)


def test_ate_without_alignment_equals_evo():
    gt = smooth_trajectory(300, seed=12)
    est = perturbed_estimate(gt, 12, drop=0.0)
    res = ate(gt, est, align="none")
    ref_e, est_e = evo_sync.associate_trajectories(to_evo(gt), to_evo(est))
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref_e, est_e))
    assert_stats_equal(res.trans, ape.get_all_statistics())


@pytest.mark.parametrize("align,scale", [("se3", 1.0), ("sim3", 3.3), ("posyaw", 1.0)])
def test_ate_of_exact_copy_in_another_frame_is_zero(align, scale):
    gt = smooth_trajectory(400, seed=4)
    R, t, s = random_rigid(9, scale)
    if align == "posyaw":  # 4-DoF: the other frame differs by yaw and translation only
        c, sn = np.cos(1.1), np.sin(1.1)
        R = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1.0]])
    T = gt.T.copy()
    T[:, :3, :3] = R.T @ gt.T[:, :3, :3]
    T[:, :3, 3] = ((gt.T[:, :3, 3] - t) @ R) / s
    est = Trajectory(gt.t, T)
    res = ate(gt, est, align=align)
    assert res.trans.max < 1e-9
    assert res.rot.max < 1e-6  # degrees; rotation angle near 0 is well conditioned via rotvec
    assert res.n_pairs == len(gt)


def test_ate_compares_body_poses_through_T_B_G():
    gt = smooth_trajectory(300, seed=6)           # poses T_W_G
    T_B_G = make_T(np.eye(3), [0.3, -0.1, 0.2])
    from vio_gym.geometry import inv_T
    est_body = gt.transform(right=inv_T(T_B_G))   # T_W_B = T_W_G @ T_G_B
    assert ate(gt, est_body, T_B_G=T_B_G, align="none").trans.max < 1e-12
    assert ate(gt, est_body, align="none").trans.max > 0.1


def test_ate_with_interpolated_reference():
    dense = smooth_trajectory(2001, rate=200.0, seed=8)
    gt_lidar = dense.select(np.arange(0, 2001, 20))           # 10 Hz ground truth
    est = dense.select(np.arange(3, 2001, 10))                  # 20 Hz, off the GT stamps
    with pytest.raises(TrajectoryError):
        ate(gt_lidar, est, max_diff=0.001)
    res = ate(gt_lidar, est, interpolate=True)
    assert res.n_pairs == len(est.slice(gt_lidar.t[0], gt_lidar.t[-1]))
    assert res.trans.rmse < 0.05                                # interpolation error only


def test_no_time_overlap_is_a_clear_error():
    gt = smooth_trajectory(100, seed=0, t0=0.0)
    est = smooth_trajectory(100, seed=0, t0=500.0)
    with pytest.raises(TrajectoryError, match="no estimate pose matches"):
        ate(gt, est)


def test_collinear_positions_cannot_be_aligned():
    t = np.arange(50) * 0.1
    T = make_T(np.tile(np.eye(3), (50, 1, 1)), np.outer(t, [1.0, 0, 0]))
    tr = Trajectory(t, T)
    with pytest.raises(TrajectoryError, match="degenerate"):
        ate(tr, tr)
    assert fit_alignment(T[:, :3, 3], T[:, :3, 3], "posyaw").scale == 1.0


def test_to_dict_is_plain_data():
    gt = smooth_trajectory(200, seed=1)
    d = ate(gt, perturbed_estimate(gt, 1)).to_dict()
    import json
    json.dumps(d)
    assert set(d) == {"trans", "rot", "n_pairs", "alignment"}
    assert d["trans"]["rmse"] > 0


# ---- properties -------------------------------------------------------------------------

from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


def _grid_stamps(draw, n_max=60):
    ticks = draw(st.lists(st.integers(0, 400), min_size=1, max_size=n_max, unique=True))
    return np.sort(np.array(ticks)) * 0.005     # exact ties happen on this grid


@st.composite
def stamp_pairs(draw):
    return (_grid_stamps(draw), _grid_stamps(draw),
            draw(st.sampled_from([0.0, 0.005, 0.01, 0.0125, 0.05])),
            draw(st.sampled_from([0.0, 0.0025, -0.01, 0.3])))


@given(stamp_pairs())
def test_association_equals_evo_on_arbitrary_stamps(case):
    t_ref, t_est, max_diff, offset = case
    i_ref, i_est = associate(t_ref, t_est, max_diff=max_diff, offset=offset)
    eye = lambda n: np.tile(np.eye(4), (n, 1, 1))  # noqa: E731
    try:
        ref_e, est_e = evo_sync.associate_trajectories(
            to_evo(Trajectory(t_ref, eye(t_ref.size))), to_evo(Trajectory(t_est, eye(t_est.size))),
            max_diff=max_diff, offset_2=offset)
    except evo_sync.SyncException:
        assert i_ref.size == 0
        return
    np.testing.assert_array_equal(t_ref[i_ref], ref_e.timestamps)
    np.testing.assert_array_equal(t_est[i_est], est_e.timestamps)


@given(seed=st.integers(0, 10_000), scale=st.floats(0.05, 20.0),
       method=st.sampled_from(["se3", "sim3"]))
def test_alignment_recovers_any_similarity(seed, scale, method):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(30, 3)) * rng.uniform(0.1, 10, 3)
    R, t, _ = random_rigid(seed)
    s = scale if method == "sim3" else 1.0
    dst = s * src @ R.T + t
    a = fit_alignment(src, dst, method)
    np.testing.assert_allclose(a.R, R, atol=1e-9)
    assert a.scale == pytest.approx(s, rel=1e-9)
    np.testing.assert_allclose(s * src @ a.R.T + a.t, dst, atol=1e-9 * max(1.0, np.abs(dst).max()))


def test_posyaw_alignment_is_the_least_squares_yaw_and_translation():
    from scipy.optimize import minimize

    rng = np.random.default_rng(3)
    src = rng.normal(size=(80, 3)) * [4, 3, 1]
    c, s = np.cos(0.7), np.sin(0.7)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    dst = src @ Rz.T + [1.0, -2.0, 0.5] + rng.normal(0, 0.2, src.shape)
    a = fit_alignment(src, dst, "posyaw")

    def cost(x):
        cc, ss = np.cos(x[0]), np.sin(x[0])
        R = np.array([[cc, -ss, 0], [ss, cc, 0], [0, 0, 1.0]])
        return np.sum((src @ R.T + x[1:] - dst) ** 2)

    best = minimize(cost, np.zeros(4), method="BFGS", options={"gtol": 1e-10})
    ours = cost(np.r_[np.arctan2(a.R[1, 0], a.R[0, 0]), a.t])
    assert ours <= best.fun + 1e-9
    np.testing.assert_allclose(a.R[2], [0, 0, 1])


def test_no_overlap_message_shows_the_shifted_estimate_span():
    gt = smooth_trajectory(50, seed=3)
    t0 = gt.t[0] + 100.0
    with pytest.raises(TrajectoryError, match=rf"estimate \(with offset \+100 s\) \[{t0:.6f}"):
        ate(gt, gt, offset=100.0)


@pytest.mark.parametrize("kw, field", [
    (dict(interpolate=True, max_gap=-1.0), "max_gap"),
    (dict(interpolate=True, offset=float("nan")), "offset"),
    (dict(offset=float("inf")), "offset"),
])
def test_association_parameters_must_be_finite_seconds(kw, field):
    gt = smooth_trajectory(50, seed=3)
    with pytest.raises(TrajectoryError) as exc:
        ate(gt, gt, **kw)
    assert exc.value.field == field
