"""Levenberg-Marquardt on the sliding-window graph with a Schur complement on landmarks.

The normal equations of the window have the arrow structure

    [ A   B ] [dx]   = - [g_x]          A: keyframe states (15 per keyframe, dense, small)
    [ B^T C ] [dl]       [g_l]          C: landmarks, block-diagonal 3x3

so landmarks are eliminated first (``S = A - B C^-1 B^T``, the reduced camera system
of bundle adjustment), the small dense system is solved for the states, and landmarks
are recovered by back-substitution. Reprojection residuals use a Huber loss through
iteratively re-weighted least squares; damping is Marquardt's (``lambda * diag``) with
Nielsen's update of lambda. Every linearisation is analytic (see :mod:`.factors`,
:mod:`.preintegration`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csc_matrix

from .factors import KeyframeState, Observations, Prior, StereoRig, huber_weights, reprojection
from .preintegration import STATE_DIM, Preintegration, batch_residuals_and_jacobians


@dataclass
class Graph:
    """The optimisation problem of one window.

    Args:
        keys: keyframe id of each state (priors refer to states by id).
        states: keyframe states, oldest first.
        landmarks: (L, 3) world points.
        obs: stereo observations of landmarks from states.
        imu: IMU factors ``(i, j, preintegration)`` between state indices.
        prior: marginalisation / gauge prior, or None.
        rig: camera extrinsics and whitening.
    """

    keys: list[int]
    states: list[KeyframeState]
    landmarks: np.ndarray
    obs: Observations
    imu: list[tuple[int, int, Preintegration]]
    prior: Prior | None
    rig: StereoRig

    def prior_indices(self) -> list[int]:
        index = {k: i for i, k in enumerate(self.keys)}
        return [index[k] for k in self.prior.keys] if self.prior is not None else []


@dataclass(frozen=True)
class SolverOptions:
    """Settings of the LM solver.

    Args:
        max_iterations: LM iterations per solve.
        huber: Huber threshold on the whitened reprojection error norm (sigmas).
        initial_lambda: initial Marquardt damping.
        relative_tolerance: stop when the cost decreases by less than this fraction.
    """

    max_iterations: int = 8
    huber: float = 1.5
    initial_lambda: float = 1e-4
    relative_tolerance: float = 1e-4


@dataclass
class Linearization:
    cost: float
    A: np.ndarray  # (15K, 15K)
    g: np.ndarray  # (15K,)
    Bd: np.ndarray | None = None  # (K, L, 6, 3)
    C: np.ndarray | None = None  # (L, 3, 3)
    gl: np.ndarray | None = None  # (L, 3)


@dataclass
class SolveResult:
    """What a solve returns: the new estimate and the linearisation it stopped at."""

    states: list[KeyframeState]
    landmarks: np.ndarray
    cost_initial: float
    cost_final: float
    iterations: int
    linearization: Linearization | None  # of the returned estimate (pass it to the next solve)
    free_dims: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    converged: bool = False  # stopped by the tolerance or the damping cap, not the budget

    @property
    def reduced_hessian(self) -> np.ndarray:
        """The states' Hessian after eliminating landmarks (undamped), free dims only;
        computed on request (diagnostics), not by the solve."""
        S, _, _ = eliminate_landmarks(self.linearization, 0.0)
        return S[np.ix_(self.free_dims, self.free_dims)]


def scatter_sum(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """``out[i] = sum of values[m] with index[m] == i``: one sparse product with the
    (n, M) indicator matrix (CSC, one entry per column, built without sorting) instead of
    a bincount per column."""
    m = len(index)
    flat = values.reshape(m, -1)
    indicator = csc_matrix((np.ones(m), np.asarray(index, np.int64), np.arange(m + 1)), shape=(n, m))
    return np.asarray(indicator @ flat).reshape((n,) + values.shape[1:])


def _poses(states: list[KeyframeState]) -> tuple[np.ndarray, np.ndarray]:
    return np.array([s.R for s in states]), np.array([s.p for s in states])


def total_cost(graph: Graph, huber: float) -> float:
    """Sum of robust visual, IMU and prior costs (the LM objective, times two)."""
    R, p = _poses(graph.states)
    cost = 0.0
    if len(graph.obs):
        r, valid, _, _ = reprojection(R, p, graph.landmarks, graph.obs, graph.rig, jacobians=False)
        _, rho = huber_weights(np.linalg.norm(r, axis=1), huber)
        cost += float(rho[valid].sum())
    for i, j, pre in graph.imu:
        r = pre.residual(graph.states[i].as_tuple(), graph.states[j].as_tuple())
        cost += float(r @ pre.information() @ r)
    if graph.prior is not None:
        rp = graph.prior.residual([graph.states[i] for i in graph.prior_indices()])
        cost += float(rp @ rp)
    return cost


def linearize(
    graph: Graph,
    huber: float,
    *,
    obs_mask: np.ndarray | None = None,
    imu_mask: list[bool] | None = None,
    use_prior: bool = True,
    with_landmarks: bool = True,
) -> Linearization:
    """Gauss-Newton system of (a subset of) the graph's factors at the current estimate."""
    K = len(graph.states)
    n = STATE_DIM * K
    A = np.zeros((n, n))
    g = np.zeros(n)
    cost = 0.0
    lin = Linearization(0.0, A, g)
    obs = graph.obs if obs_mask is None else graph.obs.select(obs_mask)
    L = graph.landmarks.shape[0]
    if with_landmarks:
        lin.Bd = np.zeros((K, L, 6, 3))
        lin.C = np.zeros((L, 3, 3))
        lin.gl = np.zeros((L, 3))
    if len(obs):
        R, p = _poses(graph.states)
        r, valid, Jx, Jl = reprojection(R, p, graph.landmarks, obs, graph.rig)
        w, rho = huber_weights(np.linalg.norm(r, axis=1), huber)
        w = np.where(valid, w, 0.0)
        cost += float(rho[valid].sum())
        # the two rows of each whitened, weighted 2-row Jacobian, kept apart: the landmark
        # blocks below are sums of two outer products (elementwise on (M, 6/3) arrays)
        sw = np.sqrt(w)
        J0, J1 = Jx[:, 0] * sw[:, None], Jx[:, 1] * sw[:, None]
        r0, r1 = (r[:, 0] * sw)[:, None], (r[:, 1] * sw)[:, None]
        k, lm = obs.state, obs.landmark
        # per state J^T J and J^T r of its rows: one small BLAS product per state on its
        # contiguous rows (observations come grouped by state), a scatter otherwise
        Jw = np.stack([J0, J1], axis=1).reshape(-1, 6)
        rw = np.concatenate([r0, r1], axis=1).reshape(-1)
        bounds = np.searchsorted(k, np.arange(K + 1)) if np.all(k[1:] >= k[:-1]) else None
        for s in range(K):
            sl = slice(STATE_DIM * s, STATE_DIM * s + 6)
            if bounds is not None:
                rows = slice(2 * bounds[s], 2 * bounds[s + 1])
            else:
                rows = np.repeat(k == s, 2)
            Js = Jw[rows]
            A[sl, sl] += Js.T @ Js
            g[sl] += Js.T @ rw[rows]
        if with_landmarks:
            L0, L1 = Jl[:, 0] * sw[:, None], Jl[:, 1] * sw[:, None]
            B = J0[:, :, None] * L0[:, None, :] + J1[:, :, None] * L1[:, None, :]
            lin.Bd = scatter_sum(k * L + lm, B, K * L).reshape(K, L, 6, 3)
            per_lm = np.concatenate([
                (L0[:, :, None] * L0[:, None, :] + L1[:, :, None] * L1[:, None, :]).reshape(-1, 9),
                L0 * r0 + L1 * r1,
            ], axis=1)
            sums = scatter_sum(lm, per_lm, L)
            lin.C = sums[:, :9].reshape(L, 3, 3)
            lin.gl = sums[:, 9:]
    factors = [fac for f, fac in enumerate(graph.imu) if imu_mask is None or imu_mask[f]]
    if factors:
        cost += _add_imu_factors(A, g, graph.states, factors)
    if use_prior and graph.prior is not None:
        pidx = graph.prior_indices()
        rp = graph.prior.residual([graph.states[i] for i in pidx])
        cost += float(rp @ rp)
        idx = np.concatenate([np.arange(STATE_DIM * i, STATE_DIM * (i + 1)) for i in pidx])
        A[np.ix_(idx, idx)] += graph.prior.information
        g[idx] += graph.prior.J.T @ rp
    lin.cost = cost
    return lin


def _add_imu_factors(A: np.ndarray, g: np.ndarray, states: list[KeyframeState],
                     factors: list[tuple[int, int, Preintegration]]) -> float:
    """Adds the IMU factors' Gauss-Newton terms to ``A``, ``g``; returns their cost. A
    window's factors are linearised at once (one factor, as in the motion-only solve, is
    cheaper on its own: the batch costs about the same for 1 or 10)."""
    if len(factors) == 1:
        (i, j, pre), = factors
        r, Ji, Jj = pre.residual_and_jacobians(states[i].as_tuple(), states[j].as_tuple())
        W = pre.information()
        J = np.concatenate([Ji, Jj], axis=1)
        idx = np.r_[STATE_DIM * i : STATE_DIM * (i + 1), STATE_DIM * j : STATE_DIM * (j + 1)]
        JW = J.T @ W
        A[np.ix_(idx, idx)] += JW @ J
        g[idx] += JW @ r
        return float(r @ W @ r)
    ii = np.array([i for i, _, _ in factors])
    jj = np.array([j for _, j, _ in factors])
    pres = [pre for _, _, pre in factors]
    r, Ji, Jj = batch_residuals_and_jacobians(
        pres, [states[i].as_tuple() for i in ii], [states[j].as_tuple() for j in jj])
    W = np.array([pre.information() for pre in pres])
    Wr = (W @ r[:, :, None])[:, :, 0]
    J = np.concatenate([Ji, Jj], axis=2)  # (F, 15, 30)
    JW = J.transpose(0, 2, 1) @ W
    H = JW @ J
    b = (JW @ r[:, :, None])[:, :, 0]
    K = len(states)
    A4 = A.reshape(K, STATE_DIM, K, STATE_DIM)
    g2 = g.reshape(K, STATE_DIM)
    d = STATE_DIM
    if len(set(ii.tolist())) == len(ii) and len(set(jj.tolist())) == len(jj):
        A4[ii, :, ii, :] += H[:, :d, :d]
        A4[ii, :, jj, :] += H[:, :d, d:]
        A4[jj, :, ii, :] += H[:, d:, :d]
        A4[jj, :, jj, :] += H[:, d:, d:]
        g2[ii] += b[:, :d]
        g2[jj] += b[:, d:]
    else:
        for f, (i, j) in enumerate(zip(ii, jj)):
            idx = np.r_[d * i : d * (i + 1), d * j : d * (j + 1)]
            A[np.ix_(idx, idx)] += H[f]
            g[idx] += b[f]
    return float(np.einsum("fi,fi->", r, Wr))


def _pose_index(K: int) -> np.ndarray:
    return (STATE_DIM * np.arange(K)[:, None] + np.arange(6)[None, :]).ravel()


def eliminate_landmarks(
    lin: Linearization, lam: float = 0.0, landmark_mask: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Schur complement of the landmarks: ``(S, rhs_g, C^-1)`` with damping ``lam``.

    ``S`` and ``rhs_g`` are the states' Hessian and gradient with landmarks eliminated
    (``S dx = -rhs_g``). ``landmark_mask`` restricts elimination to some landmarks.
    """
    A = lin.A.copy()
    g = lin.g.copy()
    if lam > 0.0:
        A[np.diag_indices_from(A)] += lam * np.diag(A) + lam * 1e-9
    if lin.C is None or lin.C.shape[0] == 0:
        return A, g, None
    Bd, C, gl = lin.Bd, lin.C, lin.gl
    if landmark_mask is not None:
        Bd, C, gl = Bd[:, landmark_mask], C[landmark_mask], gl[landmark_mask]
    C = C.copy()
    diag = np.einsum("lii->li", C)
    diag += lam * diag + 1e-9
    Cinv = np.linalg.inv(C)
    K, L = Bd.shape[0], Bd.shape[1]
    BC = Bd @ Cinv[None]
    Bm = Bd.transpose(0, 2, 1, 3).reshape(6 * K, 3 * L)
    BCm = BC.transpose(0, 2, 1, 3).reshape(6 * K, 3 * L)
    pidx = _pose_index(K)
    A[np.ix_(pidx, pidx)] -= BCm @ Bm.T
    g[pidx] -= BCm @ gl.reshape(-1)
    return A, g, Cinv


def solve(
    graph: Graph,
    options: SolverOptions,
    *,
    fixed: tuple[int, ...] = (),
    optimize_landmarks: bool = True,
    linearization: Linearization | None = None,
    linearize_result: bool = True,
) -> SolveResult:
    """Minimise the graph's robust cost by LM; returns the new estimate (graph unchanged).

    ``linearization``: the graph's linearisation at its current estimate if the caller
    has it (``SolveResult.linearization`` of a solve of the same graph that nothing has
    changed since): a solve continued over several frames then linearises once per
    iteration, not once more at each start.

    ``linearize_result=False``: the last iteration's trial step is scored by its cost
    alone (the same number), not linearised: for a caller that does not continue from
    the result (the motion-only solve); ``SolveResult.linearization`` is then None when
    that last step was taken."""
    K = len(graph.states)
    free_states = [s for s in range(K) if s not in fixed]
    free = np.concatenate([np.arange(STATE_DIM * s, STATE_DIM * (s + 1)) for s in free_states])
    pidx = _pose_index(K)
    states, landmarks = list(graph.states), graph.landmarks.copy()
    current = Graph(graph.keys, states, landmarks, graph.obs, graph.imu, graph.prior, graph.rig)
    lam, nu = options.initial_lambda, 2.0
    lin = linearization if linearization is not None else linearize(
        current, options.huber, with_landmarks=optimize_landmarks)
    cost0 = cost_now = lin.cost
    it = 0
    converged = False
    while it < options.max_iterations:
        it += 1
        S, gs, Cinv = eliminate_landmarks(lin, lam)
        try:
            dx_free = np.linalg.solve(S[np.ix_(free, free)], -gs[free])
        except np.linalg.LinAlgError:
            lam *= 10.0
            continue
        dx = np.zeros(STATE_DIM * K)
        dx[free] = dx_free
        new_states = [
            st.retract(dx[STATE_DIM * s : STATE_DIM * (s + 1)]) if s in free_states else st
            for s, st in enumerate(current.states)
        ]
        new_landmarks = current.landmarks
        if optimize_landmarks and Cinv is not None:
            dpose = dx[pidx].reshape(K, 6)
            rhs = -lin.gl - np.einsum("klij,ki->lj", lin.Bd, dpose, optimize=True)
            new_landmarks = current.landmarks + (Cinv @ rhs[:, :, None])[:, :, 0]
        trial = Graph(graph.keys, new_states, new_landmarks, graph.obs, graph.imu, graph.prior, graph.rig)
        # the trial's linearisation carries its cost; kept as the next one when accepted
        if linearize_result or it < options.max_iterations:
            trial_lin = linearize(trial, options.huber, with_landmarks=optimize_landmarks)
        else:
            trial_lin = None
        new_cost = trial_lin.cost if trial_lin is not None else total_cost(trial, options.huber)
        # predicted decrease of the (halved) cost from the damped quadratic model
        predicted = -(gs[free] @ dx_free) - 0.5 * dx_free @ (S[np.ix_(free, free)] @ dx_free)
        actual = 0.5 * (lin.cost - new_cost)
        rho = actual / max(predicted, 1e-300)
        if np.isfinite(new_cost) and actual > 0:
            current = trial
            lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            converged = actual < options.relative_tolerance * 0.5 * lin.cost
            lin = trial_lin
            cost_now = new_cost
            if converged:
                break
        else:
            lam *= nu
            nu *= 2.0
            if lam > 1e8:
                converged = True
                break
    return SolveResult(current.states, current.landmarks, cost0, cost_now, it, lin, free, converged)
