"""Mean-square stability of a Markov jump linear system (workbench.studies.stability.mean_square)
against closed forms, and on the linearised loop against its deterministic spectral radius."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.studies.stability.mean_square import mode_chain, ms_radius_of


@pytest.mark.parametrize("method", ["power", "arnoldi"])
def test_scalar_modes_match_the_closed_form(method):
    """Scalar modes a_i with mode chain P: E[x^2 1{theta = j}] evolves as q' = P^T diag(a^2) q, so
    the MS radius is the spectral radius of P^T diag(a_i^2) (written out here, a 3 x 3 matrix)."""
    a = np.array([1.2, 0.5, 0.9])
    P = np.array([[0.5, 0.3, 0.2], [0.1, 0.6, 0.3], [0.4, 0.4, 0.2]])
    closed = max(abs(np.linalg.eigvals(P.T @ np.diag(a ** 2))))
    r = ms_radius_of([np.array([[v]]) for v in a], P, method=method)
    assert r["converged"] and r["ms_spectral_radius"] == pytest.approx(closed, rel=1e-8)
    # and not the mean of the a_i^2 nor the largest (the check can fail)
    assert abs(closed - np.mean(a ** 2)) > 1e-3 and abs(closed - 1.44) > 1e-3


@pytest.mark.parametrize("method", ["power", "arnoldi"])
def test_matrix_modes_match_the_kronecker_operator(method):
    """2 x 2 modes: against the operator formed explicitly, blocks P_ij (A_i kron A_i) of the
    n^2 m matrix acting on the stacked vec(Q_i) (a second construction)."""
    rng = np.random.default_rng(5)
    A = [rng.normal(size=(2, 2)) * 0.6 for _ in range(3)]
    P = rng.random((3, 3))
    P /= P.sum(axis=1, keepdims=True)
    big = np.zeros((12, 12))
    for i in range(3):
        for j in range(3):
            big[4 * j:4 * j + 4, 4 * i:4 * i + 4] = P[i, j] * np.kron(A[i], A[i])
    closed = max(abs(np.linalg.eigvals(big)))
    r = ms_radius_of(A, P, method=method)
    assert r["ms_spectral_radius"] == pytest.approx(closed, rel=1e-7)


def test_mode_chain_of_a_delay_pmf_with_losses():
    """Delays {2: 0.5, 3: 0.5}, loss 0.2, ages cut at 4: the modes and their transition rows."""
    modes, P = mode_chain({2: 0.5, 3: 0.5}, [0.2], np.ones((1, 1)), 4)
    idx = {m[:2]: i for i, m in enumerate(modes)}
    assert set(idx) == {(2, 1), (3, 1), (3, 0), (4, 0)}
    # from age 2 (after mode (2, 1)): d' = 2 arrives w.p. 0.8 * 0.5, else the sample ages to 3
    row = P[idx[(2, 1)]]
    assert row[idx[(2, 1)]] == pytest.approx(0.4) and row[idx[(3, 0)]] == pytest.approx(0.6)
    # from age 4 nothing can age further: the rest (a loss or d' > 4: none) leaves the chain
    assert P[idx[(4, 0)]].sum() == pytest.approx(0.8)
    assert np.allclose(P[idx[(3, 1)]].sum(), 1.0)


def test_constant_delay_loop_is_the_square_of_its_spectral_radius():
    """On the linearised loop (paper-hold, fixed U = 0, h = 0.1 s, d = 3) with a constant delay
    and no loss the chain has one mode, and the MS radius is rho(A)^2 of the deterministic cell."""
    from workbench.spec.scenario import load_scenario
    from workbench.studies.stability.study import StabilityPlan, run_stability
    base = load_scenario("paper-hold")
    st = run_stability(base, StabilityPlan(h=(0.1,), delay_steps=(3,), controllers=("fixed-zero",), certify=False,
                                           mean_square=True))
    c = st.cells[0]
    assert c["mean_square"]["modes"] == 1
    assert c["ms_spectral_radius"] == pytest.approx(c["spectral_radius"] ** 2, rel=1e-8)
    # without the flag: no figure
    st = run_stability(base, StabilityPlan(h=(0.1,), delay_steps=(3,), controllers=("fixed-zero",), certify=False))
    assert st.cells[0]["ms_spectral_radius"] is None


def _explicit_ms_radius(A: list, P: np.ndarray) -> float:
    """rho of the second-moment operator formed as the n^2 m x n^2 m matrix: block (j, i) is
    P_ij (A_i kron A_i), acting on the stacked vec(Q_i) (numpy only, no reduction)."""
    from threadpoolctl import threadpool_limits
    m, n = len(A), A[0].shape[0]
    big = np.zeros((m * n * n, m * n * n))
    for i in range(m):
        for j in range(m):
            big[j * n * n:(j + 1) * n * n, i * n * n:(i + 1) * n * n] = P[i, j] * np.kron(A[i], A[i])
    with threadpool_limits(1, user_api="blas"):     # a 256 x 256 eig: BLAS threads only slow it down
        return float(max(abs(np.linalg.eigvals(big))))


def _structured_family(rng, m: int) -> list:
    """m modes of 8 states with a structure hidden by a random permutation: a dense 3-block and a
    2-block (upper block triangular between them), a scalar block fed by the others, and two
    states that only feed the others (nilpotent: no mode maps onto them)."""
    perm = rng.permutation(8)
    out = []
    for _ in range(m):
        A = np.zeros((8, 8))
        A[:3, :3] = rng.normal(size=(3, 3)) * 0.5
        A[3:5, 3:5] = rng.normal(size=(2, 2)) * 0.7
        A[:3, 3:5] = rng.normal(size=(3, 2))          # the 2-block drives the 3-block
        A[5, 5] = rng.uniform(0.5, 1.1)                 # scalar block
        A[5, :5] = rng.normal(size=5)
        A[:6, 6:] = rng.normal(size=(6, 2))             # states 6, 7: columns only (nilpotent)
        out.append(A[np.ix_(perm, perm)])
    return out


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_reduced_radius_matches_the_explicit_matrix_on_a_random_mjls(seed):
    """The fast path (exact block reduction, then the per-block operator and the scalar closed
    form) against numpy's eigenvalues of the explicit n^2 m x n^2 m Kronecker matrix of the whole
    unreduced family, on a random 8-state MJLS with 4 chain modes (two of them share a matrix, one
    row of P is cut as the loop's chain is at its horizon)."""
    from workbench.studies.stability.mean_square import ms_radius_reduced
    rng = np.random.default_rng(seed)
    mats = dict(enumerate(_structured_family(rng, 3)))
    keys = [0, 1, 2, 1]
    P = rng.random((4, 4))
    P /= P.sum(axis=1, keepdims=True)
    P[3] *= 0.9
    closed = _explicit_ms_radius([mats[k] for k in keys], P)
    r = ms_radius_reduced(mats, keys, P)
    assert r["ms_spectral_radius"] == pytest.approx(closed, rel=1e-8)
    red = r["reduction"]
    assert red["blocks"] == [3, 2] and red["scalar_blocks"] == 1     # the hidden structure was found
    # the theorem the reduction rests on, checked on the explicit matrices: the whole family's
    # radius is the largest of its diagonal blocks' (undo the permutation, cut the blocks)
    inv = np.argsort(np.random.default_rng(seed).permutation(8))
    unperm = [mats[k][np.ix_(inv, inv)] for k in keys]
    per_block = [_explicit_ms_radius([A[np.ix_(b, b)] for A in unperm], P) for b in ([0, 1, 2], [3, 4], [5])]
    assert max(per_block) == pytest.approx(closed, rel=1e-8)
    assert min(per_block) < 0.99 * closed        # the blocks differ: the largest one decides


@pytest.mark.parametrize("seed", [4, 5])
def test_reduced_radius_on_a_dense_family(seed):
    """No structure to find (dense modes): one block, the same radius as the explicit matrix."""
    from workbench.studies.stability.mean_square import ms_radius_reduced
    rng = np.random.default_rng(seed)
    mats = {k: rng.normal(size=(4, 4)) * 0.4 for k in "abc"}
    keys = ["a", "b", "c", "a"]
    P = rng.random((4, 4))
    P /= P.sum(axis=1, keepdims=True)
    r = ms_radius_reduced(mats, keys, P)
    assert r["reduction"]["blocks"] == [4]
    assert r["ms_spectral_radius"] == pytest.approx(_explicit_ms_radius([mats[k] for k in keys], P), rel=1e-8)


def test_jittered_loop_cell_reduced_against_the_unreduced_operator():
    """A jittered cell of the loop (paper-hold, fixed U = 0, h = 0.1 s, d = 1 +- 1 uniform, 10 %
    Bernoulli losses): the fast path against :func:`ms_radius_of` on the unreduced mode
    Jacobians (every state that evolves in some mode, no block reduction; Arnoldi, 164 states,
    6 modes: 161k moments)."""
    from threadpoolctl import threadpool_limits
    from workbench.spec.scenario import load_scenario
    from workbench.studies.stability.jitter import mode_core_states, mode_jacobians
    from workbench.studies.stability.linearisation import LoopJacobian, analysis_design, fixed_point
    from workbench.studies.stability.mean_square import delay_distribution, link_chain, ms_spectral_radius
    from workbench.studies.stability.study import StabilityPlan, grid_scenario
    base = load_scenario("paper-hold")
    base = base.replace(delay=base.delay.replace(pattern="uniform", amplitude=1),
                        noise=base.noise.replace(drop_probability=0.1))
    sc = analysis_design(grid_scenario(base, StabilityPlan(h=(0.1,), delay_steps=(1,)), 0.1, 1), "fixed-zero")
    lj = LoopJacobian.build(sc)
    fp = fixed_point(lj, 1)
    cache: dict = {}
    fast = ms_spectral_radius(lj, fp, 1, sc.delay, sc.noise, cache=cache)
    losses, link_P = link_chain(sc.noise)
    modes, P = mode_chain(delay_distribution(sc.delay, 1), losses, link_P, int(lj.layout.Ls))
    full = mode_jacobians(lj, fp, dict.fromkeys(m[:2] for m in modes), cache)
    idx = mode_core_states(full, fp.free)
    with threadpool_limits(1, user_api="blas"):
        slow = ms_radius_of([full[m[:2]][np.ix_(idx, idx)] for m in modes], P)
    assert fast["modes"] == len(modes) > 3 and fast["reduction"]["states_in_blocks"] < idx.size
    assert slow["converged"] and fast["ms_spectral_radius"] == pytest.approx(slow["ms_spectral_radius"], rel=1e-8)


def test_mean_square_agreement_counts_the_two_rules():
    """Hand-made cells: the share is that of the sweep's worst condition of a cell, the rules
    counted, and each break named (with a cell that breaks both rules)."""
    from workbench.studies.stability.comparison import mean_square_agreement, with_seed_shares
    pred = [{"controller": "c", "h": h, "d": d, "ms_spectral_radius": r}
            for h, d, r in [(0.1, 0, 0.5), (0.1, 1, 0.9), (0.2, 0, 0.99), (0.2, 1, 1.3), (0.3, 0, 1.1),
                            (0.3, 1, None)]]
    # (0.1, 0) in two noise conditions: 20 of 20 and 39 of 40 stable: the worst is 97.5 %
    sim = [{"controller": "c", "h": 0.1, "d": 0, "seeds": 20, "n_stable": 20, "class": "stable"},
           {"controller": "c", "h": 0.1, "d": 0, "seeds": 40, "n_stable": 39, "class": "bounded-poor"},
           {"controller": "c", "h": 0.1, "d": 1, "seeds": 20, "n_stable": 18, "class": "unstable"},
           {"controller": "c", "h": 0.2, "d": 0, "seeds": 20, "n_stable": 0, "class": "unstable"},
           {"controller": "c", "h": 0.2, "d": 1, "seeds": 20, "n_stable": 0, "class": "unstable"},
           {"controller": "c", "h": 0.3, "d": 0, "seeds": 20, "n_stable": 20, "class": "stable"},
           {"controller": "c", "h": 0.3, "d": 1, "seeds": 20, "n_stable": 0, "class": "unstable"}]
    cells = with_seed_shares(pred, sim)
    assert [c["seeds"] for c in cells] == [40, 20, 20, 20, 20, 20]
    assert cells[0]["stable_share"] == pytest.approx(0.975) and cells[1]["stable_share"] == pytest.approx(0.9)
    a = mean_square_agreement(cells)
    assert a["cells"] == 5 and a["cells_without_ms"] == 1 and a["seeds_min"] == 20
    assert a["predicted_stable_cells"] == 3 and a["predicted_stable_min_share"] == 0.0
    assert a["all_fail_cells"] == 2 and a["all_fail_predicted_unstable"] == 1 and a["holds"] is False
    assert [(b["h"], b["d"], b["rule"]) for b in a["breaks"]] == [
        (0.1, 1, "predicted stable, share below"), (0.2, 0, "all seeds fail, predicted stable")]
    # without the two breaking cells both rules hold (predicted unstable but all stable is no break)
    ok = mean_square_agreement([c for c in cells if (c["h"], c["d"]) not in ((0.1, 1), (0.2, 0))])
    assert ok["holds"] is True and ok["predicted_stable_min_share"] == pytest.approx(0.975)
    assert mean_square_agreement([dict(c, stable_share=None) for c in cells]) is None


def test_cli_compare_sweep_scores_the_mean_square_radius_on_the_seeds(tmp_path, capsys):
    """A 1-cell case-study grid (fixed U = 0, h = 0.1 s, d = 2 +- 1 uniform, the scenario's
    random link), 3 seeds of 8 s: every cell gets ms_spectral_radius by default and stable_share
    from the sweep, and the summary the mean-square agreement block."""
    import json

    from workbench.cli import main
    sweep_dir = tmp_path / "sweep"
    grid = ["--scenario", "paper-case-study", "--h", "0.1", "--delay-steps", "2", "--controller", "fixed-zero"]
    assert main(["sweep", *grid, "--seeds", "3", "--duration", "8", "--jobs", "1", "--engine", "vm",
                 "--out", str(sweep_dir)]) == 0
    capsys.readouterr()
    assert main(["stability", *grid, "--no-certificate", "--jsr-length", "0", "--no-measure", "--no-manoeuvre",
                 "--compare-sweep", str(sweep_dir), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    c = res["cells"][0]
    assert c["mean_square"]["modes"] == 5 and c["mean_square_stable"] is True and 0 < c["ms_spectral_radius"] < 1
    sw = json.loads((sweep_dir / "sweep.json").read_text())["data"]["cells"][0]
    assert c["seeds"] == 3 and c["stable_share"] == pytest.approx(sw["n_stable"] / 3)
    a = res["mean_square_agreement"]
    assert a["cells"] == 1 and a["predicted_stable_cells"] == 1
    assert a["holds"] is (c["stable_share"] >= 0.95)
    # the settling budget is that of the sweep's 8 s runs: their last 20 s are all of it, nothing
    # is left after the reference stops (30 s), so no cell is predicted to settle
    s = res["settling_agreement"]
    assert s["budget"]["window_start_s"] == 0.0 and s["budget"]["available_s"] == 0.0
    assert c["ms_settles"] is False and c["ms_time_constant_s"] == pytest.approx(0.2 / -np.log(c["ms_spectral_radius"]))
    assert s["predicted_stable_cells"] == 0 and s["holds"] is True
    # --no-manoeuvre: no frozen-time growth along the motion, the settling starts from e0 alone
    assert "manoeuvre" not in c and s["manoeuvre"] is False and c["e_start_over_tol"] == s["budget"]["e0_over_tol"]
