"""Mean-square stability of the linearised loop under the link's delay distribution.

The arrival process is a finite Markov chain over the delay graph of :mod:`.jitter`: the node is
the age of the sample the controller holds; at each step a sample of delay d' arrives with
probability 1 - q (q the Bernoulli loss probability, ``noise.drop_probability``), d' drawn
i.i.d. from the scenario's distribution (``pattern = "pmf"``, or uniform over +-amplitude for
``"uniform"``, or the constant d_s0); it is used (mode (d', 1), next node d') when d' <= the
held age, else the held sample ages by one (mode (a + 1, 0)).  The mode of a step fixes the next
node, so the modes themselves form a Markov chain with p_ij = P(mode j | node of mode i), and the
linearised loop x_{k+1} = A_{theta_k} x_k (the Jacobians of :func:`.jitter.switched_modes`) is a
Markov jump linear system.  It is mean-square stable iff the spectral radius of the second-moment
operator

    Q_j  ->  sum_i p_ij A_i Q_i A_i^T          (Q_i = E[x x^T 1{theta = i}])

is below 1 (Costa, Fragoso and Marques, Discrete-Time Markov Jump Linear Systems, 2005, Thm 3.9).
:func:`ms_spectral_radius` computes it matrix-free: the operator is applied mode by mode on the
per-mode second moments (n x n each, never the n^2 m x n^2 m matrix), by ARPACK's Arnoldi
iteration or by power iteration (:func:`ms_radius_of`).  For a constant delay without losses it
is rho(A)^2: the mean-square radius is on the scale of the second moments.  Ages that would exceed the loop's horizon
(a run of losses longer than D_max - d_a - d') are a delay fault in the loop; the chain is cut
there (the probability of reaching them leaves the chain, the radius is that of the kept part).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from workbench.studies.stability.linearisation import LoopJacobian

POWER_TOL = 1e-10      # relative change of the radius estimate between iterations
POWER_MAX_ITER = 20_000


def delay_distribution(delay, d0: int) -> dict[int, float] | None:
    """{d: P(d)} of the sensor delay of one sample around the nominal d0 for the scenario's pattern:
    d0 + delta_d with delta_d from the pmf, uniform over +-min(amplitude, d0) for "uniform", or d0
    alone ("none"; "periodic" and "list" are not random: d0 alone, their worst case is the jitter
    bounds').  None when a pmf value would make the delay negative at this d0."""
    d0 = int(d0)
    if delay.pattern == "pmf":
        out: dict[int, float] = {}
        for v, p in zip(delay.values, delay.probabilities):
            if p > 0:
                if d0 + int(v) < 0:
                    return None
                out[d0 + int(v)] = out.get(d0 + int(v), 0.0) + float(p)
        return out
    a = min(int(delay.amplitude), d0)
    if delay.pattern == "uniform" and a > 0:
        return {d0 + k: 1.0 / (2 * a + 1) for k in range(-a, a + 1)}
    return {d0: 1.0}


def random_link(delay, noise) -> bool:
    """Whether the link is random, so that the mean square says more than rho^2: a delay drawn per
    sample (``pattern = "pmf"`` with two values of positive probability, or ``"uniform"`` with an
    amplitude) or losses (a Bernoulli or Gilbert-Elliott loss rate above 0)."""
    if delay.pattern == "pmf" and sum(1 for p in delay.probabilities if p > 0) > 1:
        return True
    return bool((delay.pattern == "uniform" and int(delay.amplitude) > 0) or float(noise.loss_rate) > 0)


def link_chain(noise) -> tuple[list[float], np.ndarray]:
    """(loss probability per link state, link transition matrix): one state for Bernoulli losses,
    the good and bad states of the Gilbert-Elliott link."""
    if noise.loss_model == "gilbert-elliott":
        g, b = noise.p_good_bad, noise.p_bad_good
        return [noise.loss_good, noise.loss_bad], np.array([[1.0 - g, g], [b, 1.0 - b]])
    return [float(noise.drop_probability)], np.ones((1, 1))


def mode_chain(dist: dict[int, float], losses: list[float], link_P: np.ndarray,
               max_age: int) -> tuple[list[tuple[int, int, int]], np.ndarray]:
    """(modes, P): the arrival process's modes (age, new, link state) reachable from the delays of
    ``dist`` and the mode transition matrix P[i, j] = P(mode j next | mode i now): the link moves
    from mode i's state to j's with ``link_P``, and from the node age_i a sample of delay d' <= age_i
    arrives in j's state with probability (1 - loss_j) P(d') (mode (d', 1)), else the held sample
    ages (mode (age_i + 1, 0)).  Rows sum to at most 1: ages beyond ``max_age`` are cut."""
    lo = min(dist)

    def out_edges(a, loss):
        edges, p_new = [], 0.0
        for d, p in dist.items():
            if d <= a:
                edges.append(((d, 1), (1.0 - loss) * p))
                p_new += (1.0 - loss) * p
        if a + 1 <= max_age:
            edges.append(((a + 1, 0), 1.0 - p_new))
        return edges
    S = len(losses)
    found = {(m[0], m[1], g) for a in range(lo, max_age + 1) for g in range(S)
             for m, p in out_edges(a, losses[g]) if p > 0}
    modes = sorted(found, key=lambda m: (m[2], -m[1], m[0]))
    index = {m: i for i, m in enumerate(modes)}
    P = np.zeros((len(modes), len(modes)))
    for i, (age, _new, g) in enumerate(modes):
        for g2 in range(S):
            if link_P[g, g2] == 0.0:
                continue
            for (a2, n2), p in out_edges(age, losses[g2]):
                if p > 0 and (a2, n2, g2) in index:
                    P[i, index[(a2, n2, g2)]] += link_P[g, g2] * p
    return modes, P


def _operator(mats: list[np.ndarray], P: np.ndarray):
    """The second-moment operator on the stacked per-mode moments (m n^2), applied mode by mode."""
    m, n = len(mats), mats[0].shape[0]
    nz = [[(i, P[i, j]) for i in range(m) if P[i, j] != 0.0] for j in range(m)]

    def apply(v):
        Q = np.asarray(v).reshape(m, n, n)
        AQA = [A @ Qi @ A.T for A, Qi in zip(mats, Q)]
        out = np.zeros((m, n, n), dtype=np.result_type(v, float))
        for j in range(m):
            for i, p in nz[j]:
                out[j] += p * AQA[i]
        return out.ravel()
    return apply, m * n * n


def ms_radius_of(mats: list[np.ndarray], P: np.ndarray, *, method: str = "arnoldi", tol: float = POWER_TOL,
                 max_iter: int = POWER_MAX_ITER) -> dict[str, Any]:
    """The spectral radius of the MJLS second-moment operator T(Q)_j = sum_i P[i, j] A_i Q_i A_i^T,
    matrix-free (the operator applied per mode, never formed).

    ``method = "power"``: power iteration on the per-mode second moments from Q_i = I (the operator
    maps the positive semidefinite cone into itself, so its spectral radius is an eigenvalue with a
    PSD eigenvector and the iteration converges to it, at the rate of the second eigenvalue);
    ``"arnoldi"`` (default): ARPACK's implicitly restarted Arnoldi on the same operator, which
    converges in far fewer applications when the second eigenvalue is close (a loop near the
    boundary), with the power iteration as the fallback."""
    apply, size = _operator(mats, P)
    m, n = len(mats), mats[0].shape[0]
    if method == "arnoldi" and size > 2:
        import scipy.sparse.linalg as spla
        try:
            op = spla.LinearOperator((size, size), matvec=apply, dtype=float)
            v0 = np.tile(np.eye(n).ravel(), m)
            vals = spla.eigs(op, k=1, which="LM", v0=v0, tol=1e-12, maxiter=5000, return_eigenvectors=False)
            return {"ms_spectral_radius": float(np.max(np.abs(vals))), "method": "arnoldi", "converged": True,
                    "iterations": None}
        except Exception:       # no convergence: the power iteration below
            pass
    v = np.tile(np.eye(n).ravel(), m) / (m * n)
    rho, prev, hist = 0.0, np.inf, []
    it = 0
    for it in range(1, max_iter + 1):
        w = apply(v)
        Q = w.reshape(m, n, n)
        norm = float(sum(np.trace(X) for X in Q))   # the Q_i stay PSD: the sum of traces is a norm on them
        if not np.isfinite(norm) or norm <= 0.0:
            return {"ms_spectral_radius": 0.0 if norm == 0.0 else float("nan"), "method": "power",
                    "iterations": it, "converged": True}
        v = w / norm
        hist.append(norm)
        rho = norm if len(hist) < 2 else float(np.sqrt(hist[-1] * hist[-2]))
        if it > 10 and abs(rho - prev) <= tol * rho:
            return {"ms_spectral_radius": rho, "method": "power", "iterations": it, "converged": True}
        prev = rho
    return {"ms_spectral_radius": rho, "method": "power", "iterations": it, "converged": False}


def ms_radius_reduced(mats: dict, keys: list, P: np.ndarray, *, method: str = "arnoldi") -> dict[str, Any]:
    """The MJLS second-moment radius of :func:`ms_radius_of` for the modes ``mats[keys[i]]`` (chain
    mode i uses the matrix ``mats[keys[i]]``; modes that share a Jacobian name the same key), on the
    exact block reduction of :func:`.jitter.jsr_reduction`: the largest radius over its diagonal
    blocks, each with the same mode chain P.

    Why the blocks decide: with every A_i block upper triangular in one basis, A_i = [[B_i, C_i],
    [0, D_i]], the second-moment operator is block triangular too, on (Q_22, Q_12, Q_11): Q_22 is
    moved by the D_i alone, Q_12 by Q -> B_i Q D_i^T plus Q_22 terms, Q_11 by the B_i plus the
    others.  Its spectrum is that of the three diagonal maps, and the mixed one's radius is at most
    the geometric mean of the other two (Cauchy-Schwarz on the sum over the chain's paths).  So
    the radius is the largest over the diagonal blocks of a permutation common to all modes
    (strongly connected components), under a diagonal similarity, and on the common invariant
    subspaces the reduction keeps (what it drops is nilpotent under every product: radius 0).
    Scalar blocks a_i have the closed form rho(P^T diag(a_i^2)) (identical ones solved once);
    larger blocks go to :func:`ms_radius_of`.  No block (every mode nilpotent): 0."""
    from workbench.studies.stability.jitter import jsr_reduction
    P = np.asarray(P, dtype=float)
    order = list(dict.fromkeys(keys))
    blocks = jsr_reduction({k: mats[k] for k in order})
    big = sorted((b for b in blocks if b["size"] > 1), key=lambda b: -b["size"])
    small = [b for b in blocks if b["size"] == 1]
    rho, binding, methods, converged = 0.0, None, set(), True
    if small:
        a2 = np.unique(np.array([[float(b["mats"][k][0, 0]) ** 2 for k in keys] for b in small]), axis=0)
        M = P.T[None, :, :] * a2[:, None, :]            # P^T diag(a^2), one per distinct scalar block
        r = np.max(np.abs(np.linalg.eigvals(M)), axis=1)
        rho, binding, methods = float(np.max(r)), 1, {"closed form"}
    for b in big:
        out = ms_radius_of([b["mats"][k] for k in keys], P, method=method)
        methods.add(out["method"])
        converged &= bool(out["converged"])
        if out["ms_spectral_radius"] > rho or binding is None:
            rho, binding = max(rho, float(out["ms_spectral_radius"])), b["size"]
    return {"ms_spectral_radius": rho, "method": "+".join(sorted(methods)) or "none", "converged": converged,
            "reduction": {"blocks": [b["size"] for b in big], "scalar_blocks": len(small), "binding_block": binding,
                          "states_in_blocks": int(sum(b["states_before"] for b in blocks)),
                          "largest_dropped_singular_value":
                              max((b["dropped_singular_value"] for b in blocks), default=0.0)}}


def ms_spectral_radius(lj: LoopJacobian, fp, d0: int, delay, noise, *, cache: dict | None = None,
                       hold: np.ndarray | None = None) -> dict[str, Any] | None:
    """The cell's (nominal delay ``d0``) mean-square spectral radius under the link's delay
    distribution (``delay``: the scenario's DelaySpec) and losses (``noise``: Bernoulli or
    Gilbert-Elliott), on the reduced model (the states that evolve in some mode, as
    :func:`.jitter.switched_modes`), by :func:`ms_radius_reduced`.  ``mean_square_stable`` iff it
    is below 1.  None when the distribution has no meaning at d0 (a pmf value below -d0).
    ``cache``: the cell's mode Jacobians (:func:`.jitter.mode_jacobians`), shared with the jitter
    bounds.  ``hold``: states held at their value at ``fp`` (their rows and columns left out of
    every mode: the loop with them as parameters), e.g. the U block of an adaptive law for the
    radius of the loop with U frozen.  numpy's BLAS runs on one thread here: the blocks are small (tens of states), and
    OpenBLAS's threads on a busy machine cost more than they gain."""
    from threadpoolctl import threadpool_limits
    from workbench.studies.stability.jitter import mode_core_states, mode_jacobians
    import time
    t0 = time.perf_counter()
    dist = delay_distribution(delay, d0)
    if dist is None:
        return None
    losses, link_P = link_chain(noise)
    max_age = int(lj.layout.Ls) - int(lj.loop.scenario.delay.actuator_steps)
    modes, P = mode_chain(dist, losses, link_P, max_age)
    keys = [m[:2] for m in modes]
    full = mode_jacobians(lj, fp, dict.fromkeys(keys), cache)
    t_jac = time.perf_counter() - t0
    idx = mode_core_states(full, fp.free)
    if hold is not None and len(hold):
        idx = np.setdiff1d(idx, np.asarray(hold, dtype=int))
    with threadpool_limits(1, user_api="blas"):
        out = ms_radius_reduced({k: M[np.ix_(idx, idx)] for k, M in full.items()}, keys, P)
    out.update(mean_square_stable=bool(out["ms_spectral_radius"] < 1.0), modes=len(modes), states=int(idx.size),
               loss_rate=float(noise.loss_rate), delays={str(k): v for k, v in sorted(dist.items())},
               loss_model=noise.loss_model, jacobians_s=t_jac, wall_time_s=time.perf_counter() - t0)
    return out
