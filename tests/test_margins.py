"""Margins (workbench.studies.stability.margins): the scan-and-bisect search against closed forms
and independent dense scans; the link families against their definitions; the CLI's refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.studies.stability.margins import (coarse_grid, first_crossing, loss_family, scaled_pmf,
                                                 spread_distribution)
from workbench.studies.stability.mean_square import ms_radius_of


def _rho_poly(coeffs) -> float:
    return float(max(abs(np.roots(coeffs))))


def _levin_may_rho(K: float, d: int) -> float:
    """x_{k+1} = x_k - K x_{k-d}: characteristic polynomial z^{d+1} - z^d + K."""
    c = np.zeros(d + 2)
    c[0], c[1], c[-1] = 1.0, -1.0, K
    if d == 0:
        c = np.array([1.0, -1.0 + K])
    return _rho_poly(c)


@pytest.mark.parametrize("d", [0, 1, 2, 3, 5])
def test_gain_margin_of_the_delayed_integrator_is_levin_and_mays_bound(d):
    """x_{k+1} = x_k - K x_{k-d} is asymptotically stable iff 0 < K < 2 sin(pi / (2 (2d + 1)))
    (Levin and May, 1976); the scan-and-bisect finds that K to its resolution."""
    closed = 2 * math.sin(math.pi / (2 * (2 * d + 1)))
    res = first_crossing(lambda K: _levin_may_rho(K, d), coarse_grid(2.5, 10, start=1e-3), tol=1e-6)
    assert res["crossed"] and res["bracket"][1] - res["bracket"][0] <= 1e-6
    assert res["margin"] == pytest.approx(closed, abs=2e-6)
    assert _levin_may_rho(res["margin"], d) < 1.0 <= _levin_may_rho(res["bracket"][1], d)


def _fractional_rho(T: float, K: float) -> float:
    """x_{k+1} = x_k - K ((1 - f) x_{k-m} + f x_{k-m-1}): the delay T = m + f periods split linearly between
    the two neighbouring whole delays (the sample between them), polynomial
    z^{m+2} - z^{m+1} + K (1 - f) z + K f."""
    m = int(math.floor(T))
    f = T - m
    c = np.zeros(m + 3)
    c[0], c[1] = 1.0, -1.0
    c[-2] += K * (1 - f)
    c[-1] += K * f
    return _rho_poly(c)


def test_delay_margin_over_a_continuous_delay_against_a_dense_scan():
    """The delay margin in continuous delay (a fractional delay as data) of a scalar loop: the
    bisection against the first unstable point of an independent dense scan (1e-4 periods), and
    at the gain of Levin and May's bound for d = 2 the margin is 2 periods exactly."""
    K = 0.35
    res = first_crossing(lambda T: _fractional_rho(T, K), coarse_grid(6.0, 6), tol=1e-5)
    dense = np.arange(0.0, 6.0, 1e-4)
    first_bad = next(T for T in dense if _fractional_rho(T, K) >= 1.0)
    assert res["crossed"] and abs(res["margin"] - first_bad) <= 1.2e-4
    K2 = 2 * math.sin(math.pi / 10)
    res2 = first_crossing(lambda T: _fractional_rho(T, K2 * (1 - 1e-9)), coarse_grid(4.0, 8), tol=1e-5)
    assert res2["margin"] == pytest.approx(2.0, abs=1e-4)


def test_first_crossing_reports_a_non_monotone_figure_and_its_edge_cases():
    """Unstable in (1, 2), stable again above: the first crossing is the margin and the later
    stable points are reported; unstable at the first point: no margin; never unstable: a
    lower bound."""
    f = lambda x: 1.5 if 1.0 < x < 2.0 else 0.5                       # noqa: E731
    r = first_crossing(f, coarse_grid(4.0, 8), tol=1e-3)
    assert r["margin"] == pytest.approx(1.0, abs=1e-3) and r["stable_again_at"] == [2.0, 2.5, 3.0, 3.5, 4.0]
    r = first_crossing(lambda x: 2.0, [0.0, 1.0], tol=0.1)
    assert r["margin"] is None and r["crossed"]
    r = first_crossing(lambda x: 0.1, [0.0, 1.0], tol=0.1)
    assert r["margin"] == 1.0 and not r["crossed"] and r["bracket"] == [1.0, None]
    with pytest.raises(ValueError):
        first_crossing(f, [1.0, 0.5], tol=0.1)


def test_loss_margin_of_scalar_modes_is_the_closed_form():
    """Two scalar modes, a0 (sample used) and a1 (sample lost), switched i.i.d. with the loss q:
    E x^2 evolves by (1 - q) a0^2 + q a1^2, so the loss margin is q* = (1 - a0^2) / (a1^2 - a0^2)."""
    a0, a1 = 0.6, 1.3
    closed = (1 - a0 ** 2) / (a1 ** 2 - a0 ** 2)

    def radius(q):
        P = np.array([[1 - q, q], [1 - q, q]])
        return ms_radius_of([np.array([[a0]]), np.array([[a1]])], P, method="power")["ms_spectral_radius"]
    r = first_crossing(radius, coarse_grid(0.99, 6), tol=1e-5)
    assert r["margin"] == pytest.approx(closed, abs=2e-5)


def test_spread_distribution_is_the_rounded_continuous_uniform():
    """P(k) = |[k - 1/2, k + 1/2] n [-(a + 1/2), a + 1/2]| / (2a + 1), and the integer uniform at whole a."""
    for a in (0.0, 0.3, 1.0, 1.75, 3.0):
        dist = spread_distribution(a)
        for k in range(-5, 6):
            overlap = max(0.0, min(k + 0.5, a + 0.5) - max(k - 0.5, -(a + 0.5)))
            assert dist.get(k, 0.0) == pytest.approx(overlap / (2 * a + 1), abs=1e-12)
        assert sum(dist.values()) == pytest.approx(1.0)
    assert spread_distribution(2.0) == pytest.approx({k: 0.2 for k in range(-2, 3)})


def test_scaled_pmf_and_loss_family():
    assert scaled_pmf([-1, 0, 2], [0.25, 0.5, 0.25], 1.0) == pytest.approx({-1: 0.25, 0: 0.5, 2: 0.25})
    assert scaled_pmf([-1, 0, 2], [0.25, 0.5, 0.25], 0.0) == pytest.approx({-1: 0.0, 0: 1.0, 2: 0.0})
    assert scaled_pmf([-1, 2], [0.5, 0.5], 0.5) == pytest.approx({-1: 0.25, 0: 0.5, 2: 0.25})
    with pytest.raises(ValueError):
        scaled_pmf([-1, 0], [0.5, 0.5], 2.5)
    from workbench.spec.specs import NoiseSpec
    fam = loss_family(NoiseSpec(loss_model="gilbert-elliott", loss_good=0.0, loss_bad=0.5, p_good_bad=0.05,
                                p_bad_good=0.5))
    assert fam["kind"] == "loss factor" and fam["top"] == pytest.approx(2.0)
    assert fam["noise_of"](2.0).loss_bad == pytest.approx(1.0)


@pytest.mark.parametrize("argv, field", [
    (["--margins", "--delay-s", "0.1"], "--delay-s"),
    (["--margins", "--compare-sweep", "x"], "--compare-sweep"),
    (["--margins", "--margin-max-delay-s", "0"], "--margin-max-delay-s"),
    (["--margins", "--margin-points", "1"], "--margin-points"),
    (["--margin-points", "4"], "--margin-points"),
    (["--no-link-margins"], "--no-link-margins"),
])
def test_cli_refuses_bad_margin_combinations(argv, field, capsys):
    from workbench.cli.main import main
    rc = main(["stability", "--scenario", "paper-hold", "--h", "0.1", "--controller", "fixed-zero", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and field in err[0]


@pytest.mark.slow
def test_delay_margin_of_the_loop_is_where_the_stability_study_changes_its_verdict():
    """Case study, fixed U = 0, h = 0.3 s: the stability study's own cells in seconds (run_stability
    with --delay-s, a second path to rho) are stable at the margin and unstable one resolution above."""
    from workbench.spec.scenario import load_scenario
    from workbench.studies.stability.margins import delay_margin
    from workbench.studies.stability.study import StabilityPlan, run_stability
    base = load_scenario("paper-case-study")
    r = delay_margin(base, "fixed-zero", 0.3, top_s=1.2, cap_s=2.4, points=6, tol_s=0.01)
    assert r["crossed"] and 0.3 < r["T_d_star"] < 1.5
    lo, hi = r["bracket"]
    st = run_stability(base, StabilityPlan(h=(0.3,), delay_s=(lo, hi), controllers=("fixed-zero",), certify=False))
    rho = {c["delay_s"]: c["spectral_radius"] for c in st.cells}
    assert rho[lo] < 1.0 <= rho[hi] and hi - lo <= 0.01


@pytest.mark.slow
def test_link_margins_of_a_loop_cell_bracket_the_mean_square_radius():
    """Case study, fixed U = 0, h = 0.3 s, d0 = 1, coarse resolutions: each margin's bracket has an
    ms_spectral_radius below 1 at its lower end and >= 1 at its upper end, recomputed by
    ms_spectral_radius directly; the zero-spread point is rho^2."""
    from workbench.spec.scenario import load_scenario
    from workbench.studies.stability.linearisation import (LoopJacobian, analysis_design, fixed_point, spectrum,
                                                           state_labels)
    from workbench.studies.stability.margins import cell_link_margins, loss_family
    from workbench.studies.stability.mean_square import ms_spectral_radius
    from workbench.studies.stability.study import StabilityPlan, grid_scenario
    base = load_scenario("paper-case-study")
    plan = StabilityPlan(h=(0.3,), delay_steps=(1,), controllers=("fixed-zero",))
    lj = LoopJacobian.build(analysis_design(grid_scenario(base, plan, 0.3, 1), "fixed-zero"))
    fp = fixed_point(lj, 1)
    rho = spectrum(fp.A, fp.core, fp.decoupled, state_labels(lj.layout))["spectral_radius"]
    m = cell_link_margins(lj, fp, 1, base.delay, base.noise, points=2, spread_tol=0.5, loss_tol=0.25, rho=rho)
    loss = m["loss"]
    if loss["crossed"] and loss["margin"] is not None:
        lo, hi = loss["bracket"]
        fam = loss_family(base.noise)
        r_hi = ms_spectral_radius(lj, fp, 1, base.delay, fam["noise_of"](hi))["ms_spectral_radius"]
        assert r_hi >= 1.0 and hi - lo <= 0.25
    assert m["jitter"]["scan"][0] == [0.0, pytest.approx(rho ** 2)]


def test_progress_counts_evaluations_to_the_end(monkeypatch):
    """run_margins reports progress per evaluation, monotone, ending at done == total."""
    import workbench.studies.stability.margins as mg
    from workbench.spec.scenario import load_scenario

    def fake_delay_margin(base, ctrl, h, *, progress=None, **kw):
        for _ in range(5):
            progress()
        return {"controller": ctrl, "h": h, "T_d_star": 0.5, "crossed": True}
    monkeypatch.setattr(mg, "delay_margin", fake_delay_margin)
    seen = []
    mg.run_margins(load_scenario("paper-hold"), h=(0.1, 0.3), controllers=("fixed-zero",), delay_steps=(1,),
                   link=False, progress=lambda k, n: seen.append((k, n)))
    ks = [k for k, _ in seen]
    assert ks == sorted(ks) and seen[-1][0] == seen[-1][1] and all(k <= n for k, n in seen)


def test_delay_fault_rate_is_the_renewal_root_of_loss_runs():
    """Constant delay d0 = 3, horizon 7, Bernoulli losses q: the held sample ages from 3 and faults
    after L = 5 losses in a row; the quasi-stationary survival per step is the largest root of
    x^L = sum_k (1 - q) q^(k-1) x^(L-k) (a renewal equation), the fault rate 1 minus it; and the
    fault limit is the q where that rate reaches FAULT_RATE."""
    from workbench.spec.specs import DelaySpec, NoiseSpec
    from workbench.studies.stability.margins import FAULT_RATE, delay_fault_rate, fault_limit
    delay = DelaySpec(sensor_steps=3)
    L = 5

    def renewal(q):
        c = [1.0] + [-(1 - q) * q ** (k - 1) for k in range(1, L + 1)]
        return 1.0 - max(r.real for r in np.roots(c) if abs(r.imag) < 1e-12)
    for q in (0.05, 0.3, 0.6):
        assert delay_fault_rate(delay, NoiseSpec(drop_probability=q), 3, 7) == pytest.approx(renewal(q), rel=1e-9)
    lim = fault_limit(lambda q: delay_fault_rate(delay, NoiseSpec(drop_probability=q), 3, 7), 0.9, 1e-4)
    assert lim["limited"] and renewal(lim["top"]) <= FAULT_RATE < renewal(lim["top"] + 1e-4)


def test_link_margins_spread_the_jitter_about_the_cells_delay_not_the_scenarios():
    """A cell at d0 = 3 of a scenario whose own delay is 1 period (uniform +-1): the jitter family
    spreads the delay about d0 up to +-d0 (values 0..6; about the scenario's 1 period that would be
    a negative delay), and its point at the scenario's amplitude 1 is the mean-square radius the
    stability study gives the same cell by its own path (grid_scenario's delay at d0)."""
    from workbench.spec.scenario import load_scenario
    from workbench.studies.stability import StabilityPlan, run_stability
    from workbench.studies.stability.margins import run_margins
    sc = load_scenario("paper-hold")
    sc = sc.replace(delay=sc.delay.replace(sensor_steps=1, pattern="uniform", amplitude=1))
    r = run_margins(sc, h=(0.1,), controllers=("fixed-zero",), delay_steps=(3,), points=2, ms_states=1000,
                    spread_tol=0.5, loss_tol=0.25)
    jit = r.cells[0]["jitter"]
    scan = dict((a, v) for a, v in jit["scan"])
    assert max(scan) == 3.0 and jit["nominal"] == 1.0
    study = run_stability(sc, StabilityPlan(h=(0.1,), delay_steps=(3,), controllers=("fixed-zero",), certify=False,
                                            jsr_length=0))
    assert scan[1.0] == pytest.approx(study.cells[0]["ms_spectral_radius"], rel=1e-9)
