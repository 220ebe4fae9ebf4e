"""Stability study: the linearised closed loop, pinned against independent numbers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from workbench.cli.main import main
from workbench.spec.scenario import load_scenario
from workbench.studies.stability import (LoopJacobian, StabilityPlan, analyse_cell, analysis_design, core_states,
                                         fixed_point, grid_scenario, hold_input, spectrum, state_labels)


def test_core_states_keep_the_nonzero_spectrum_of_a_hand_built_system():
    # a 2x2 rotation-scaled block (eigenvalues 0.9 e^{+-i 0.3}) coupled to a delay chain of three
    # states that nobody reads (zero columns), a state decaying at 0.7 alone, and a frozen parameter
    rng = np.random.default_rng(0)
    r, th = 0.9, 0.3
    A = np.zeros((7, 7))
    A[:2, :2] = r * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    A[2, 0], A[3, 2], A[4, 3] = 1.0, 1.0, 1.0          # chain fed by state 0, read by nobody
    A[5, 5] = 0.7                                       # decoupled, acts on state 1
    A[1, 5] = 0.2
    A[6, 6] = 1.0                                       # frozen parameter acting on state 0
    A[0, 6] = rng.normal()
    core, dec, passing = core_states(A, np.arange(7))
    assert sorted(core) == [0, 1] and sorted(dec) == [2, 3, 4, 5] and list(passing) == [6]
    labels = [("x", "plant", "surge")] * 7
    s = spectrum(A, core, dec, labels)
    assert s["spectral_radius"] == pytest.approx(0.9, abs=1e-12)
    assert s["eigenvalue"] == pytest.approx([r * np.cos(th), r * np.sin(th)], abs=1e-12)
    # the eigenvalues of the full matrix minus the pass-through state: 0.9 e^{+-0.3i}, 0.7, 0, 0, 0
    w = np.sort(np.abs(np.linalg.eigvals(A[:6, :6])))
    assert w == pytest.approx([0, 0, 0, 0.7, 0.9, 0.9], abs=1e-6)


@pytest.fixture(scope="module")
def zero_loop():
    base = load_scenario("paper-hold")
    plan = StabilityPlan(h=(0.2,), delay_steps=(0, 5), controllers=("fixed-zero",))
    return LoopJacobian.build(analysis_design(grid_scenario(base, plan, 0.2, 5), "fixed-zero"))


def test_fixed_point_is_offset_by_the_net_buoyancy_and_the_jacobian_matches_finite_differences(zero_loop):
    lj = zero_loop
    fp = fixed_point(lj, 5)
    assert fp.residual < 1e-9
    z, u = fp.z, fp.u
    # the fixed point: at rest, below the reference by the depth at which the law's proportional
    # action balances W - B (the law does not know it with U = 0)
    x = lj.layout.get(z, "x").ravel()
    v = lj.loop.scenario.vehicle_params
    assert abs(np.linalg.norm(x[6:])) < 1e-9
    assert x[2] - 1.0 > 1e-3
    # central differences of the map along a few core directions
    rng = np.random.default_rng(1)
    for j in rng.choice(fp.core, 4, replace=False):
        e = np.zeros_like(z)
        eps = 1e-6
        e[j] = eps
        fd = (lj.step(z + e, u) - lj.step(z - e, u)) / (2 * eps)
        np.testing.assert_allclose(fp.A[fp.core, j], fd[fp.core], atol=1e-6, rtol=1e-5)
    # the spectral radius from the restricted Jacobian equals that of the linearised map iterated:
    # |A^k v|^(1/k) for a random start in the core grows like rho
    lab = state_labels(lj.layout)
    rho = spectrum(fp.A, fp.core, fp.decoupled, lab)["spectral_radius"]
    Ac = fp.A[np.ix_(fp.core, fp.core)]
    vk = rng.normal(size=fp.core.size)
    logs = []
    for _ in range(1200):
        vk = Ac @ vk
        n = np.linalg.norm(vk)
        vk /= n
        logs.append(np.log(n))
    assert np.exp(np.mean(logs[600:])) == pytest.approx(rho, rel=5e-3)


def test_fixed_zero_is_unstable_at_h_02_d_5_and_stable_without_delay(zero_loop):
    c0 = analyse_cell(zero_loop, 0, "fixed-zero")
    c5 = analyse_cell(zero_loop, 5, "fixed-zero")
    assert c0["stable"] and not c5["stable"]
    assert c5["spectral_radius"] > 1.01 and c0["spectral_radius"] < 0.95
    assert c0["dominant"]["part"] == "plant" and c5["dominant"]["part"] == "predictor"


def test_cli_json_on_a_small_grid(tmp_path, capsys):
    rc = main(["stability", "--scenario", "paper-hold", "--h", "0.1,0.2", "--delay-steps", "0,5",
               "--controller", "fixed-zero", "--no-certificate", "--json", "--out", str(tmp_path)])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["cells"]) == 4
    for c in out["cells"]:
        assert set(("controller", "h", "d", "spectral_radius", "stable", "certified")) <= set(c)
    st = {(c["h"], c["d"]): c["stable"] for c in out["cells"]}
    assert st == {(0.1, 0): True, (0.1, 5): True, (0.2, 0): True, (0.2, 5): False}
    assert out["boundaries"]["fixed-zero"]["d_star"] == {"0.1": 5, "0.2": 0}
    assert out["h_max_conditions"] == pytest.approx(0.73, abs=0.01)
    from workbench.studies.stability import StabilityStudy
    saved = StabilityStudy.load(tmp_path)
    assert [c["spectral_radius"] for c in saved.cells] == [c["spectral_radius"] for c in out["cells"]]


def test_bad_grid_is_a_one_line_error(capsys):
    assert main(["stability", "--h", "0.1,-1", "--delay-steps", "0"]) == 2
    assert "h" in capsys.readouterr().err


def test_discriminant_quadratic_form_matches_the_closed_form(zero_loop):
    # disc = b'b - 4ac with b = 2h (I - h Kv_bar) nu~, c = |(I - h Kp) eta~ + h J nu~|^2 - |(I - h Kp) eta~|^2
    from workbench.studies.stability import discriminant_quadratic_form, root_sector_gain
    k = zero_loop.loop.constants
    design = zero_loop.loop.scenario.controller
    h, Kp = k.h, k.Kp
    Kvb = np.linalg.solve(k.M_lower, k.Kv)
    for att in (np.zeros(3), np.array([0.1, -0.05, 0.3])):
        cph, sph, cth, sth = np.cos(att[0]), np.sin(att[0]), np.cos(att[1]), np.sin(att[1])
        cps, sps = np.cos(att[2]), np.sin(att[2])
        R = np.array([[cps * cth, -sps * cph + cps * sth * sph, sps * sph + cps * cph * sth],
                      [sps * cth, cps * cph + sph * sth * sps, -cps * sph + sth * sps * cph],
                      [-sth, cth * sph, cth * cph]])
        T = np.array([[1, sph * sth / cth, cph * sth / cth], [0, cph, -sph], [0, sph / cth, cph / cth]])
        J = np.block([[R, np.zeros((3, 3))], [np.zeros((3, 3)), T]])
        I = np.eye(6)
        X = -4 * h**3 * (I - h * Kp).T @ J
        Y = 4 * h**2 * ((I - h * Kvb).T @ (I - h * Kvb) - h**2 * J.T @ J)
        Q_hand = np.block([[np.zeros((6, 6)), X], [X.T, Y]])
        Q = discriminant_quadratic_form(design, k, att)
        np.testing.assert_allclose(Q, 0.5 * (Q_hand + Q_hand.T), atol=1e-12)
    s = root_sector_gain(design, k)
    # the cone bound holds with equality along the top eigenvector and is never exceeded
    lam, V = np.linalg.eigh(s["Q"])
    rng = np.random.default_rng(3)
    for e in [V[:, -1]] + list(rng.normal(size=(200, 12))):
        psi = np.sqrt(max(e @ s["Q"] @ e, 0) / 6) / (2 * h * h)
        assert psi <= s["k"] * np.linalg.norm(e) * (1 + 1e-12)
        assert psi <= np.linalg.norm(s["W"] @ e) * (1 + 1e-12) + 1e-15
    e = V[:, -1]
    assert np.sqrt(e @ s["Q"] @ e / 6) / (2 * h * h) == pytest.approx(s["k"], rel=1e-12)


def test_root_injection_matches_the_full_law_minus_the_root_free_law():
    # at points near the fixed point where the root is small and positive,
    # F_full(z) - F_free(z) = B psi(z) + O(psi^2)
    import casadi as ca
    from workbench.control.functional import tracking_errors
    from workbench.studies.stability import root_injection, root_sector_gain
    base = load_scenario("paper-hold")
    plan = StabilityPlan(h=(0.1,), delay_steps=(0, 3), controllers=("fixed-ustar",))
    sc = grid_scenario(base, plan, 0.1, 3)
    sc = sc.replace(controller=sc.controller.replace(tau2_law="root"))     # the chapter's root law
    free = LoopJacobian.build(analysis_design(sc, "fixed-ustar"))
    full = LoopJacobian.build(analysis_design(sc, "fixed-ustar", root=True))
    fp = fixed_point(free, 3)
    B = root_injection(free, fp)
    Q = root_sector_gain(free.loop.scenario.controller, free.loop.constants)["Q"]
    lay, k = free.layout, free.loop.constants
    rng = np.random.default_rng(5)
    errs = []
    for scale in (1e-3, 1e-4):
        dz = np.zeros_like(fp.z)
        dz[fp.core] = rng.normal(size=fp.core.size) * scale
        z = fp.z + dz
        diff = full.step(z, fp.u) - free.step(z, fp.u)
        xh = lay.get(free.step(z, fp.u), "xhat_hist")[:, 0]
        et, _, nt = tracking_errors(ca.DM(xh[:6]), ca.DM(xh[6:]), ca.DM(base.reference.start), ca.DM.zeros(6),
                                    ca.DM(k.Kp))
        e = np.r_[np.array(et).ravel(), np.array(nt).ravel()]
        psi = np.sqrt(max(e @ Q @ e, 0) / 6) / (2 * k.h**2)
        assert psi > 0
        errs.append(np.linalg.norm(diff - B * psi) / np.linalg.norm(diff))
    assert errs[1] < 1e-4 and errs[1] < 0.3 * errs[0]     # first order: the error shrinks with psi


def test_jsr_bounds_on_a_hand_built_switched_system():
    # two modes whose products alternate: each mode alone is stable (rho = 0), their product has
    # spectral radius 4 (JSR = 2): the lower bound must find it from the walk of length 2
    from workbench.studies.stability import jsr_bounds
    A1 = np.array([[0.0, 2.0], [0.0, 0.0]])
    A2 = np.array([[0.0, 0.0], [2.0, 0.0]])
    # delay graph with d0 = 1, amplitude 1: modes (0,1), (1,1), (2,1), (1,0), (2,0)
    mats = {(0, 1): A1, (1, 1): 0.5 * np.eye(2), (2, 1): A2, (1, 0): A2, (2, 0): A2}
    out = jsr_bounds(mats, 1, 1, max_length=2)
    # walk: d = 0 (mode (0,1)) then d = 2 (age 1, held: mode (1,0)): product A2 A1 = diag(0, 4)
    assert out["lower"] == pytest.approx(2.0, rel=1e-12) and out["lower_kind"] == "necessary"
    # lower >= 1: no certificate can exist, the SDP is not run
    assert out["certified"] is False and out["upper"] is None and "not attempted" in out["sdp"]["status"]
    # a contraction everywhere: 0.3 I splits into two scalar blocks, whose JSR is exact
    small = {m: 0.3 * np.eye(2) for m in mats}
    out = jsr_bounds(small, 1, 1, max_length=3)
    assert out["lower"] == pytest.approx(0.3) and out["upper"] == pytest.approx(0.3, rel=1e-9)
    assert out["certified"] is True and out["upper_kind"] == "sufficient"


def test_agreement_counts_recall_false_alarms_and_boundary():
    from workbench.studies.stability import agreement
    pred = [{"controller": "c", "h": h, "d": d, "stable": s, "spectral_radius": 0.5 if s else 1.2}
            for h, d, s in [(0.1, 0, True), (0.1, 1, True), (0.1, 2, False), (0.2, 0, True), (0.2, 1, False),
                            (0.2, 2, False)]]
    sim = [{"controller": "c", "h": h, "d": d, "class": k}
           for h, d, k in [(0.1, 0, "stable"), (0.1, 1, "stable"), (0.1, 2, "stable"), (0.2, 0, "stable"),
                           (0.2, 1, "bounded-poor"), (0.2, 2, "unstable")]]
    a = agreement(pred, sim, "c")
    assert a["recall"] == 1.0 and a["false_alarms"] == 1 and a["false_alarm_rate"] == pytest.approx(0.25)
    assert [b["grid_steps"] for b in a["boundary"]] == [1, 0] and a["boundary_within_one_step"]
    assert [(m["h"], m["d"]) for m in a["misses"]] == [(0.1, 2)]


@pytest.mark.slow
def test_cli_compares_with_a_sweep_and_draws_the_boundary(tmp_path, capsys):
    # a 2 x 2 grid simulated (short runs) and predicted; fixed-zero at h = 0.3: d = 0 stable, d = 5 not
    sweep_dir, out = tmp_path / "sweep", tmp_path / "stab"
    assert main(["sweep", "--scenario", "paper-hold", "--h", "0.1,0.3", "--delay-steps", "0,5", "--seeds", "1",
                 "--controller", "fixed-zero", "--duration", "25", "--jobs", "1", "--engine", "vm",
                 "--out", str(sweep_dir)]) == 0
    capsys.readouterr()
    assert main(["stability", "--scenario", "paper-hold", "--h", "0.1,0.3", "--delay-steps", "0,5",
                 "--controller", "fixed-zero", "--no-certificate", "--compare-sweep", str(sweep_dir),
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "agreement fixed-zero (stable): recall 1.00" in text
    from workbench.studies.stability import StabilityStudy
    st = StabilityStudy.load(out)
    a = st.agreement[0]
    assert a["recall"] == 1.0 and a["false_alarms"] == 0 and a["boundary_within_one_step"]
    assert (out / "stability_map.png").stat().st_size > 10_000


@pytest.mark.slow
def test_full_hold_grid_meets_the_agreement_figures(tmp_path):
    """The acceptance grid: h in {0.02, 0.05, 0.1, 0.2, 0.3} x d in {0, 1, 2, 3, 5, 8}, hold, constant
    delay, no noise, fixed U = 0 and U = U*: recall >= 0.9, false alarms <= 10 %, d*(h) within one
    grid step of the simulated boundary (the simulations are the sweep's, classes from run metrics)."""
    from workbench.studies.stability import run_stability
    from workbench.studies.sweep import SweepPlan, run_sweep, summarise
    base = load_scenario("paper-hold")
    grid = dict(h=(0.02, 0.05, 0.1, 0.2, 0.3), delay_steps=(0, 1, 2, 3, 5, 8))
    ctrls = ("fixed-zero", "fixed-ustar")
    sweep = run_sweep(base, SweepPlan(**grid, seeds=1, controllers=ctrls), tmp_path / "sweep", engine="auto")
    cells = summarise(sweep.records)
    study = run_stability(base, StabilityPlan(**grid, controllers=ctrls, certify=False)).with_agreement(cells)
    for a in study.agreement:
        assert a["recall"] is None or a["recall"] >= 0.9, a
        assert a["false_alarm_rate"] <= 0.10, a
        assert a["boundary_within_one_step"], a


def test_worse_than_not_adapting_map_counts_the_cells(tmp_path):
    from workbench.report.plotting import save_figure
    from workbench.report.stability_maps import worse_than_not_adapting_figure
    cells = [{"controller": "fixed-zero", "h": h, "d": d, "class": "stable", "gain_scale": 1.0}
             for h in (0.1, 0.2) for d in (0, 3)]
    cells += [{"controller": "paper-gain", "h": h, "d": d, "gain_scale": g,
               "class": "unstable" if (g == 1000.0 and d == 3) else "stable"}
              for g in (1.0, 1000.0) for h in (0.1, 0.2) for d in (0, 3)]
    fig = worse_than_not_adapting_figure(cells)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles == ["paper-gain, gain x1: 0 cells worse", "paper-gain, gain x1000: 2 cells worse"]
    save_figure(fig, tmp_path / "worse.png")
    assert (tmp_path / "worse.png").stat().st_size > 5000
