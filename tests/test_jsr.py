"""Jitter bounds: the joint spectral radius of the delay-switched linearisation, necessary (closed
walks) and sufficient (graph-dependent quadratic Lyapunov functions by SDP), pinned on switched
systems whose JSR is known in closed form and on one cell of the case study."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.studies.stability import (_walks, closed_walks, delay_graph_edges, graph_lyapunov_gamma,
                                         jsr_bounds, jsr_reduction)

pytest.importorskip("cvxpy")

PHI = (1 + 5 ** 0.5) / 2
SHEAR = np.array([[1.0, 1.0], [0.0, 1.0]])
ARBITRARY = [(0, "a", 0), (0, "b", 0)]      # one node, both modes self loops: arbitrary switching


def rot(th):
    return np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])


def test_the_delay_graph_has_the_walks_of_the_jitter_rule():
    # two implementations of "a newer sample replaces the held one, else it ages by one"
    for d0, a in ((3, 1), (4, 2)):
        edges = delay_graph_edges(d0, a)
        for k in range(1, 5):
            assert set(closed_walks(edges, k)) == set(_walks(d0, a, k))


@pytest.mark.parametrize("c", [0.9 / PHI, 0.8])
def test_shear_pair_has_the_golden_ratio_as_jsr(c):
    # {c [[1,1],[0,1]], c [[1,0],[1,1]]}: rho(A1 A2) = c^2 phi^2 and |A_i|_2 = c phi, so the JSR
    # is c phi in closed form (the Euclidean norm is extremal).  With c = 0.8 each mode is Schur
    # (rho = 0.8) but the JSR is 1.294: the lower bound proves it and the SDP finds no certificate
    out = jsr_bounds({"a": c * SHEAR, "b": c * SHEAR.T}, 0, 0, 4, edges=ARBITRARY, sdp="always")
    jsr = c * PHI
    assert out["lower"] == pytest.approx(jsr, rel=1e-12)
    assert jsr - 1e-9 <= out["upper"] <= jsr * (1 + 3e-3)
    assert out["certified"] is (jsr < 1)
    assert out["sdp"]["solver"] in ("CLARABEL", "SCS") and out["sdp"]["reduced_size"] == 2
    if jsr > 1:
        assert "no certificate" in out["sdp"]["status"]
        auto = jsr_bounds({"a": c * SHEAR, "b": c * SHEAR.T}, 0, 0, 4, edges=ARBITRARY)
        assert auto["certified"] is False and auto["upper"] is None      # not attempted: lower >= 1


def test_hold_modes_on_the_unit_circle_need_one_lyapunov_function_per_node():
    # d0 = 1 +- 1: a new sample contracts by 0.5 (and rotates), holding the old one only rotates
    # (rho = 1).  Rotations commute, so |product| = 0.5^(number of new samples); the longest run of
    # holds is 2 (age 0 -> 1 -> 2), so the JSR is 0.5^(1/3) (cycle hold, hold, new).  One common P
    # cannot prove anything below 1 (a hold mode alone has rho = 1); one P per node gets to 0.794
    mats = {(0, 1): 0.5 * rot(0.3), (1, 1): 0.5 * rot(-0.2), (2, 1): 0.5 * rot(0.7),
            (1, 0): rot(0.4), (2, 0): rot(-1.1)}
    exact = 0.5 ** (1 / 3)
    out = jsr_bounds(mats, 1, 1, 4)
    assert out["lower"] == pytest.approx(exact, rel=1e-12)
    assert len(out["lower_walk"]) == 3 and sorted(new for _, new in out["lower_walk"]) == [0, 0, 1]
    assert exact - 1e-9 <= out["upper"] <= exact * (1 + 3e-3) and out["certified"] is True
    common = jsr_bounds(mats, 1, 1, 4, edges=[(0, m, 0) for m in mats], sdp="always")
    assert common["lower"] == pytest.approx(1.0, rel=1e-12) and common["certified"] is False


def test_the_verified_rate_is_the_norm_the_forms_induce():
    # the bound reported is computed from P, not taken from the solver: for one node it is the
    # induced norm |L' A L^-T|_2 (P = L L'), for two nodes the worst edge of |L_b' A L_a^-T|_2
    rng = np.random.default_rng(7)
    A, B = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    Ps = {}
    for k in (0, 1):
        G = rng.normal(size=(3, 3))
        Ps[k] = G @ G.T + 0.5 * np.eye(3)
    L = {k: np.linalg.cholesky(P) for k, P in Ps.items()}
    edges = [(0, "a", 1), (1, "b", 0), (1, "a", 1)]
    mats = {"a": A, "b": B}
    want = max(np.linalg.norm(L[b].T @ mats[m] @ np.linalg.inv(L[a].T), 2) for a, m, b in edges)
    assert graph_lyapunov_gamma(mats, edges, Ps) == pytest.approx(want, rel=1e-10)


def test_reduction_keeps_the_nonzero_spectrum_of_every_product():
    # two coupled 3-blocks (one reads the other: block triangular), a shift state nobody reads,
    # and a common kernel direction: the reduction's blocks carry every nonzero eigenvalue of every
    # product of the full family, so walk bounds agree
    rng = np.random.default_rng(3)
    n = 8
    mats = {}
    for m in ("a", "b"):
        A = np.zeros((n, n))
        A[:3, :3] = rng.normal(size=(3, 3)) * 0.4
        A[3:6, 3:6] = rng.normal(size=(3, 3)) * 0.4
        A[3:6, :3] = rng.normal(size=(3, 3))          # block 2 reads block 1
        A[6, 0] = 1.0                                 # a history column nobody reads
        A[:3, 7] = rng.normal(size=3)                 # state 7 is read but never written
        mats[m] = A
    blocks = jsr_reduction(mats)
    assert sorted(b["size"] for b in blocks) == [3, 3]
    for walk in (("a",), ("a", "b"), ("b", "b", "a"), ("a", "b", "a", "b", "b")):
        full, parts = np.eye(n), [np.eye(3) for _ in blocks]
        for m in walk:
            full = mats[m] @ full
            parts = [b["mats"][m] @ p for b, p in zip(blocks, parts)]
        w_full = np.sort_complex(np.linalg.eigvals(full)[np.abs(np.linalg.eigvals(full)) > 1e-9])
        w_red = np.sort_complex(np.concatenate([np.linalg.eigvals(p) for p in parts]))
        np.testing.assert_allclose(np.sort(np.abs(w_full)), np.sort(np.abs(w_red)), rtol=1e-9)


@pytest.fixture(scope="module")
def case_study_cell():
    from workbench.spec.scenario import load_scenario
    from workbench.studies.stability import (LoopJacobian, StabilityPlan, analyse_cell, analysis_design,
                                             fixed_point, grid_scenario, switched_modes)
    base = load_scenario("paper-case-study")       # sensor delay 3 +- 1 samples, uniform jitter
    plan = StabilityPlan(h=(0.2,), delay_steps=(1,), controllers=("fixed-ustar",))
    lj = LoopJacobian.build(analysis_design(grid_scenario(base, plan, 0.2, 1), "fixed-ustar"))
    cell = analyse_cell(lj, 1, "fixed-ustar", jsr_length=4)
    fp = fixed_point(lj, 1)
    mats, _ = switched_modes(lj, fp, 1, 1)
    return cell, mats


def test_case_study_cell_has_lower_below_upper_and_a_certificate(case_study_cell):
    cell, mats = case_study_cell
    j = cell["jsr"]
    assert j["amplitude"] == 1 and j["lower_kind"] == "necessary" and j["upper_kind"] == "sufficient"
    # the constant-delay mode is one walk of the delay graph: the JSR is at least its rho
    assert j["lower"] >= cell["spectral_radius"] - 1e-9
    assert j["lower"] <= j["upper"] < 1 and j["certified"] is True
    assert j["upper"] - j["lower"] < 0.01                          # how tight: a gap below 1 %
    assert j["reduction"]["kind"] == "exact" and j["sdp"]["reduced_size"] <= 12
    # second method: spectral radii of the FULL (unreduced) products along admissible closed walks
    # stay within [.., upper]; the walks of length 1-2 reproduce the reduced lower bound
    edges = delay_graph_edges(1, 1)
    n = next(iter(mats.values())).shape[0]
    best = 0.0
    for k in (1, 2):
        for walk in closed_walks(edges, k):
            P = np.eye(n)
            for m in walk:
                P = mats[m] @ P
            best = max(best, float(np.max(np.abs(np.linalg.eigvals(P)))) ** (1 / k))
    short = jsr_bounds(mats, 1, 1, 2, sdp="off")
    assert short["lower"] == pytest.approx(best, rel=1e-7)
    rng = np.random.default_rng(0)
    long_walks = closed_walks(edges, 9)
    for i in rng.choice(len(long_walks), 6, replace=False):
        P = np.eye(n)
        for m in long_walks[i]:
            P = mats[m] @ P
        assert float(np.max(np.abs(np.linalg.eigvals(P)))) ** (1 / 9) <= j["upper"] + 1e-9


def test_jitter_table_verdicts():
    from workbench.studies.stability import JITTER_TABLE_HEADER, jitter_table
    cells = [{"controller": "c", "h": 0.1, "d": 3, "jsr": {"lower": 0.9, "upper": 0.92, "certified": True,
                                                             "amplitude": 1, "sdp": {"reduced_size": 8, "time_s": 2.0}}},
             {"controller": "c", "h": 0.2, "d": 5, "jsr": {"lower": 1.07, "upper": None, "certified": False,
                                                             "amplitude": 1, "sdp": {"reduced_size": 10}}},
             {"controller": "c", "h": 0.2, "d": 3, "jsr": {"lower": 0.99, "upper": 1.01, "certified": False,
                                                             "amplitude": 1, "sdp": {}}},
             {"controller": "c", "h": 0.1, "d": 0, "jsr": None}]
    rows = jitter_table(cells)
    assert [r[6] for r in rows] == ["certified", "unstable pattern", "undecided"]
    assert all(len(r) == len(JITTER_TABLE_HEADER) for r in rows)


def test_the_bisection_stops_at_its_time_budget_and_keeps_a_valid_bound():
    import time
    from workbench.studies.stability import graph_lyapunov_bound
    c = 0.9 / PHI
    r = graph_lyapunov_bound({"a": c * SHEAR, "b": c * SHEAR.T}, ARBITRARY, c * PHI, deadline=time.perf_counter())
    assert r["solves"] == 1 and r["stopped_by_time"] and r["upper"] >= c * PHI - 1e-9


def test_cli_line_names_both_bounds_and_the_verdict():
    from workbench.cli.commands.stability import jitter_text
    line = jitter_text({"lower": 0.9117, "upper": 0.9124, "certified": True, "amplitude": 1, "sdp": {}})
    assert "[0.9117 (necessary), 0.9124 (sufficient)] certified" in line
    line = jitter_text({"lower": 1.0771, "upper": None, "certified": False, "amplitude": 1,
                        "sdp": {"status": "not attempted: the necessary bound is >= 1"}})
    assert "- (sufficient)] not certified (not attempted" in line and jitter_text(None) == ""
