"""The drift geometry: every ray ends on the boundary of the free space, nowhere else."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vio_gym.data import open_sequence
from vio_gym.data.synthetic.tunnel import CAP, DUCT, FLOOR, WALL


def _rays(n_az=48, n_el=24):
    az = np.linspace(-np.pi, np.pi, n_az, endpoint=False)
    el = np.linspace(-1.3, 1.3, n_el)
    A, E = np.meshgrid(az, el)
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)
    return d.astype(np.float32)


@settings(max_examples=25, deadline=None)
@given(preset=st.sampled_from(["tunnel", "straight", "winding"]), seed=st.integers(0, 50),
       t=st.floats(0.0, 60.0))
def test_rays_in_all_directions_end_on_the_drift_boundary(preset, seed, t):
    seq = open_sequence(f"synthetic/{preset}", seed=seed, duration=60.0)
    tun = seq.tunnel
    o = seq.pose(t)[:3, 3] + np.array([0.0, 0.0, 0.05])
    d = _rays()
    hits = tun.cast(o, d[:, 0].copy(), d[:, 1].copy(), d[:, 2].copy())
    assert np.all(np.isfinite(hits.t)) and hits.t.min() > 0.05 and hits.t.max() < 200.0
    P = o + hits.t[:, None].astype(np.float64) * d
    seg = hits.seg
    # on the surface its kind names
    u, y = tun.local(seg, P[:, 0], P[:, 1])
    arch = (y / tun.Wseg[seg]) ** 2 + ((P[:, 2] - tun.zc) / tun.Hseg[seg]) ** 2
    k = hits.kind
    assert np.all(np.abs(arch[k == WALL] - 1.0) < 1e-3)
    assert np.all(np.abs(P[k == FLOOR, 2]) < 1e-4)
    cap_u = np.minimum(np.abs(u - tun.umin[seg]), np.abs(u - tun.umax[seg]))
    assert np.all(cap_u[k == CAP] < 1e-3)
    if np.any(k == DUCT):
        r = np.hypot(y - tun.duct_y, P[:, 2] - tun.duct_z)
        assert np.all(np.abs(r[k == DUCT] - tun.duct_r) < 1e-3)
    # the point just before the hit is free space (inside some segment), the hit itself is
    # not strictly inside any segment (nothing was passed through)
    back = o + (hits.t[:, None].astype(np.float64) - 0.01) * d
    n = len(tun)
    inside_back = np.zeros(len(d), dtype=bool)
    inside_hit = np.zeros(len(d), dtype=bool)
    for j in range(n):
        inside_back |= tun.inside(np.full(len(d), j), back[:, 0], back[:, 1], back[:, 2], eps=0.0)
        inside_hit |= tun.inside(np.full(len(d), j), P[:, 0], P[:, 1], P[:, 2], eps=2e-3)
    assert inside_back.all()
    assert not inside_hit[k != DUCT].any()


def _atlas_interval(tun, k):
    """Atlas x range (m, start modulo the period, length) used by segment k's walls."""
    from vio_gym.data.synthetic.texture import ATLAS_PERIOD

    ends = tun.tex_offset[k] + tun.tex_dir[k] * np.array([tun.umin[k], tun.umax[k]])
    return float(np.mod(ends.min(), ATLAS_PERIOD)), float(tun.umax[k] - tun.umin[k])


@settings(max_examples=15, deadline=None)
@given(preset=st.sampled_from(["tunnel", "straight", "winding"]), seed=st.integers(0, 1000))
def test_wall_texture_does_not_repeat_within_125_m_of_drift(preset, seed):
    from vio_gym.data.synthetic.texture import ATLAS_PERIOD

    tun = open_sequence(f"synthetic/{preset}", seed=seed, duration=180.0).tunnel
    assert tun.total_length > 125.0
    near = np.flatnonzero(tun.s0 + tun.length < 125.0)
    assert set(tun.tex_dir[near]) == {1.0, -1.0}  # the second lap of the atlas is mirrored
    for i in near:
        a, la = _atlas_interval(tun, i)
        for j in near[near > i]:
            if tun.tex_dir[i] != tun.tex_dir[j]:
                continue  # mirrored texture: no rotation maps one onto the other
            b, lb = _atlas_interval(tun, j)
            d = (b - a) % ATLAS_PERIOD
            assert d >= la and ATLAS_PERIOD - d >= lb, (i, j, a, la, b, lb)


def test_texture_layout_is_deterministic_and_seed_dependent():
    a = open_sequence("synthetic/tunnel", seed=5, duration=5.0).tunnel
    b = open_sequence("synthetic/tunnel", seed=5, duration=5.0).tunnel
    c = open_sequence("synthetic/tunnel", seed=6, duration=5.0).tunnel
    assert np.array_equal(a.tex_offset, b.tex_offset) and np.array_equal(a.tex_dir, b.tex_dir)
    assert a.tex_offset[0] != c.tex_offset[0]
