"""The settling-aware reading of the mean-square radius (workbench.studies.stability.comparison):
the rms time constant and settling time against a hand computation and a Monte-Carlo scalar
Markov jump linear system, the scenario's settling budget read by hand, and the two rules counted
on hand-made cells."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.studies.stability.comparison import (ms_settling_time, ms_time_constant, settling_agreement,
                                                    settling_budget, with_settling)


def test_time_constant_and_settling_time_by_hand():
    """rho_ms = 0.81 at h = 0.1 s: the rms shrinks by 0.9 a sample, tau = 0.2 / -ln 0.81 =
    0.2 / 0.210721 = 0.949122 s; e0 = 20 tol settles in tau ln 20 = 2.843316 s."""
    tau = ms_time_constant(0.81, 0.1)
    assert tau == pytest.approx(0.949122, rel=1e-6)
    assert 0.9 ** (tau / 0.1) == pytest.approx(math.exp(-1.0), rel=1e-12)     # one e-folding of the rms
    assert ms_settling_time(tau, 20.0) == pytest.approx(2.843316, rel=1e-6)
    assert ms_settling_time(tau, 0.5) == 0.0                                   # already within the tolerance
    assert ms_time_constant(1.0, 0.1) == math.inf and ms_time_constant(1.3, 0.1) == math.inf


def test_time_constant_matches_a_simulated_scalar_mjls():
    """x_{k+1} = a_theta x_k with theta a two-state Markov chain: the rms decay over 40 samples of
    2e5 Monte-Carlo paths gives the time constant 2 h / -ln rho_ms, with rho_ms the spectral radius
    of P^T diag(a^2) (written out here, not the code's operator), to sampling error."""
    a, h = np.array([0.99, 0.8]), 0.1
    P = np.array([[0.8, 0.2], [0.3, 0.7]])
    rho = max(abs(np.linalg.eigvals(P.T @ np.diag(a ** 2))))
    rng = np.random.default_rng(7)
    n, k0, k1 = 200_000, 20, 60
    theta = (rng.random(n) < 0.4).astype(int)            # the stationary law: pi = (0.6, 0.4)
    x = np.ones(n)
    ms = []
    for _ in range(k1 + 1):
        ms.append(np.mean(x ** 2))
        x = a[theta] * x
        theta = np.where(rng.random(n) < P[theta, 1], 1, 0)
    rms_rate = math.sqrt(ms[k1] / ms[k0]) ** (1.0 / (k1 - k0))
    tau_mc = -h / math.log(rms_rate)
    assert rms_rate == pytest.approx(math.sqrt(rho), abs=5e-4)
    assert ms_time_constant(rho, h) == pytest.approx(tau_mc, rel=0.01)


def test_settling_budget_of_the_case_study():
    """paper-case-study: eta(0) - eta_r(0) = 0.1 in every axis, |.| = 0.1 sqrt 3 = 0.173205 in
    position and attitude; over 0.1 m and 0.05 rad the attitude is the worse, 3.464102; the
    reference stops at 30 s and the last 20 s of the 60 s run start at 40 s: 10 s to settle."""
    from workbench.spec.scenario import load_scenario
    b = settling_budget(load_scenario("paper-case-study"))
    assert b["e0_position_m"] == pytest.approx(0.173205, rel=1e-5)
    assert b["e0_attitude_rad"] == pytest.approx(0.173205, rel=1e-5)
    assert b["e0_over_tol"] == pytest.approx(3.464102, rel=1e-6)
    assert (b["reference_end_s"], b["window_start_s"], b["available_s"]) == (30.0, 40.0, 10.0)
    held = load_scenario("paper-case-study")
    held = held.replace(reference=held.reference.replace(delta=(0.0,) * 6))
    assert settling_budget(held)["available_s"] == 40.0                        # a held reference: from t = 0


def test_settling_agreement_counts_the_two_rules():
    """Budget e0 = e tol (ln = 1: settling time = tau) and 10 s: h = 0.1 s, tau <= 10 s iff
    rho_ms <= exp(-0.02) = 0.980199.  A slow stable cell that fails its seeds no longer breaks
    rule 1; a slow cell with all seeds stable becomes a false alarm; a fast cell that fails still
    breaks; a cell predicted unstable whose seeds all fail keeps rule 2."""
    budget = {"e0_over_tol": math.e, "available_s": 10.0}
    cells = [{"controller": "c", "h": 0.1, "d": d, "ms_spectral_radius": r, "stable_share": s, "seeds": 20}
             for d, r, s in [(0, 0.5, 1.0), (1, 0.99, 0.6), (2, 0.995, 1.0), (3, 0.9, 0.5), (4, 1.2, 0.0),
                             (5, 0.97, 0.0)]]
    rows = with_settling(cells, budget)
    assert [r["ms_settles"] for r in rows] == [True, False, False, True, False, True]
    assert rows[1]["ms_time_constant_s"] == pytest.approx(0.2 / -math.log(0.99))
    assert rows[1]["ms_settling_time_s"] == pytest.approx(rows[1]["ms_time_constant_s"])
    a = settling_agreement(cells, budget)
    assert a["predicted_stable_cells"] == 3 and a["predicted_stable_min_share"] == 0.0
    assert a["all_fail_cells"] == 2 and a["all_fail_predicted_unstable"] == 1
    assert a["false_alarms"] == 1 and a["holds"] is False and a["budget"] == budget
    assert [(b["d"], b["rule"]) for b in a["breaks"]] == [(3, "predicted stable, share below"),
                                                          (5, "all seeds fail, predicted stable")]
    ok = settling_agreement([c for c in cells if c["d"] not in (3, 5)], budget)
    assert ok["holds"] is True and ok["false_alarms"] == 1


def test_settling_reads_the_error_visible_radius_and_the_manoeuvre_growth():
    """Budget e0 = e tol, 10 s, h = 0.1 s, rho_ms = 0.9: tau = 0.2 / -ln 0.9 = 1.898244 s.  The
    manoeuvre's frozen-time growth multiplies the error the settling starts from: ln G = 2 gives
    tau (1 + 2) = 5.694733 s (settles), ln G = 5 gives 11.389466 s (does not), ln G < 0 counts as
    0 (no credit for contraction during the motion), a nominal run that faulted never settles.
    A law that adapts settles on ms_spectral_radius_U_frozen, and is predicted to settle only when
    its whole state is mean-square stable."""
    budget = {"e0_over_tol": math.e, "available_s": 10.0}
    tau = 0.2 / -math.log(0.9)
    base = {"controller": "c", "h": 0.1, "ms_spectral_radius": 0.9, "stable_share": 1.0, "seeds": 20}
    cells = [dict(base, d=0, manoeuvre={"log_growth": 2.0, "diverged_at_s": None}),
             dict(base, d=1, manoeuvre={"log_growth": 5.0, "diverged_at_s": None}),
             dict(base, d=2, manoeuvre={"log_growth": -3.0, "diverged_at_s": None}),
             dict(base, d=3, manoeuvre={"log_growth": 0.0, "diverged_at_s": 21.0}),
             dict(base, d=4, adapts=True, ms_spectral_radius=0.9987, ms_spectral_radius_U_frozen=0.9),
             dict(base, d=5, adapts=True, ms_spectral_radius=1.01, ms_spectral_radius_U_frozen=0.9)]
    rows = with_settling(cells, budget)
    assert rows[0]["ms_settling_time_s"] == pytest.approx(3 * tau) == pytest.approx(5.694733, rel=1e-6)
    assert rows[1]["ms_settling_time_s"] == pytest.approx(6 * tau) == pytest.approx(11.389466, rel=1e-6)
    assert rows[2]["ms_settling_time_s"] == pytest.approx(tau) and rows[2]["manoeuvre_log_growth"] == 0.0
    assert rows[3]["ms_settling_time_s"] == math.inf
    assert rows[4]["ms_settling_radius_of"] == "U frozen" and rows[4]["ms_time_constant_s"] == pytest.approx(tau)
    assert [r["ms_settles"] for r in rows] == [True, False, True, False, True, False]
    # the earlier readings: the whole state's radius, the initial error alone
    whole = with_settling(cells, budget, error_visible=False, manoeuvre=False)
    assert whole[4]["ms_time_constant_s"] == pytest.approx(0.2 / -math.log(0.9987))
    assert [r["ms_settles"] for r in whole] == [True, True, True, True, False, False]
    a = settling_agreement(cells, budget)
    assert a["false_alarms"] == 3 and a["manoeuvre"] is True and a["error_visible"] is True
    assert [(f["d"]) for f in a["false_alarm_cells"]] == [1, 3, 5]


def test_mean_square_radius_with_U_frozen_is_the_square_of_its_spectral_radius():
    """The default law on paper-hold (h = 0.1 s, d = 2, a constant delay: one mode): the
    mean-square radius with U held is rho(A without U's rows and columns)^2, rho from numpy's
    eigenvalues of the U-frozen Jacobian (``spectral_radius_U_frozen``, a dense eig, not the
    block reduction); the whole state's is the leakage's (1 - sigma)^2 or above."""
    from workbench.spec.scenario import load_scenario
    from workbench.studies.stability.study import StabilityPlan, run_stability
    st = run_stability(load_scenario("paper-hold"), StabilityPlan(h=(0.1,), delay_steps=(2,), controllers=("default",),
                                                                  certify=False, end_of_run=False, mean_square=True))
    c = st.cells[0]
    assert c["ms_spectral_radius_U_frozen"] == pytest.approx(c["spectral_radius_U_frozen"] ** 2, rel=1e-8)
    assert c["ms_spectral_radius_U_frozen"] < 0.99 < (1 - 1e-3) ** 2 - 1e-9 <= c["ms_spectral_radius"]
    assert "manoeuvre" not in c                    # a held reference: no manoeuvre growth
    fz = run_stability(load_scenario("paper-hold"), StabilityPlan(h=(0.1,), delay_steps=(2,),
                                                                  controllers=("fixed-zero",), certify=False,
                                                                  mean_square=True)).cells[0]
    assert fz["ms_spectral_radius_U_frozen"] is None


def test_manoeuvre_growth_against_finite_differences():
    """Fixed U = 0 on the case study at h = 0.3 s, d = 1, linearised every 5 s of the motion
    (10-30 s): the nominal run has no noise and the delay d every sample; the linearisations fall
    on samples 34, 51, 68, 85 (every round(5 / 0.3) = 17, from ceil(10 / 0.3) = 34 to the end at
    floor(30 / 0.3) = 100), weighted 17, 17, 17, 15; ln G is their weighted sum of ln rho; and
    rho at sample 51 equals that of a central-difference Jacobian of the one-sample map at the
    state the run reaches (stepped here), over the states that evolve (the held parameters left
    out by the study's structural split, applied to the difference Jacobian; the guards' step
    counters, whole numbers, are not perturbed)."""
    import dataclasses

    from workbench.spec.scenario import load_scenario
    from workbench.studies.stability.linearisation import (PASS_THROUGH, LoopJacobian, analysis_design, block_indices,
                                                           core_states)
    from workbench.studies.stability.ltv import manoeuvre_growth, nominal_run_scenario
    from workbench.studies.stability.operating_point import cell_run_scenario
    from workbench.studies.stability.study import StabilityPlan, grid_scenario
    base = load_scenario("paper-case-study")
    lj = LoopJacobian.build(analysis_design(grid_scenario(base, StabilityPlan(h=(0.3,), delay_steps=(1,)), 0.3, 1),
                                            "fixed-zero"))
    nom = nominal_run_scenario(analysis_design(cell_run_scenario(base, (0.3,), (1,), 0.3, 1), "fixed-zero"))
    cl = dataclasses.replace(lj.loop, scenario=nom)
    seq = cl.sequences()
    assert not np.any(seq.noise) and np.all(seq.sensor_delay == 1)
    mg = manoeuvre_growth(lj, nom, spacing_s=5.0)
    assert mg["t"] == pytest.approx([34 * 0.3, 51 * 0.3, 68 * 0.3, 85 * 0.3])
    assert mg["log_growth"] == pytest.approx(float(np.dot([17, 17, 17, 15], np.log(mg["spectral_radius"]))),
                                             rel=1e-12)
    Uin, z = cl.inputs(seq), cl.initial_state(seq)
    for n in range(51):
        z = np.asarray(cl.run_step(z, Uin[:, n])[0]).ravel()
    lay = lj.layout
    free = np.setdiff1d(np.arange(lay.size), block_indices(lay, PASS_THROUGH))
    J = np.zeros((free.size, free.size))
    counters = set(block_indices(lay, ("guard",)).tolist())    # whole numbers: no small perturbation
    for k, i in enumerate(free):
        if i in counters:
            continue
        dz = 1e-6 * max(1.0, abs(z[i]))
        zp, zm = z.copy(), z.copy()
        zp[i] += dz
        zm[i] -= dz
        J[:, k] = (np.asarray(lj.step(zp, Uin[:, 51])).ravel()[free]
                   - np.asarray(lj.step(zm, Uin[:, 51])).ravel()[free]) / (2 * dz)
    J[np.abs(J) < 1e-9] = 0.0
    J[np.abs(J - 1.0) < 1e-9] = 1.0
    # states held as they are (U fixed, what only reads held states) are parameters, not modes:
    # the same structural split as the study's (core_states), here on the difference Jacobian
    Jf = np.zeros((lay.size, lay.size))
    Jf[np.ix_(free, free)] = J
    core, dec, passing = core_states(Jf, free)
    assert passing.size > 0
    rho = max(np.max(np.abs(np.linalg.eigvals(Jf[np.ix_(core, core)]))), np.max(np.abs(Jf[dec, dec]), initial=0.0))
    assert rho == pytest.approx(mg["spectral_radius"][1], rel=1e-5)
