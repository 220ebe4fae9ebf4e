"""The measured rho (largest Lyapunov exponent along a run), checked on maps with a known spectral
radius and against the eigenvalues of the study's Jacobian on a cell that settles."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.studies.stability.measured import lyapunov_rates, scored_end, tangent_chunk, tangent_function, unit_rows


def linear_map(A: np.ndarray) -> ca.Function:
    z, u = ca.MX.sym("z", A.shape[0]), ca.MX.sym("u", 1)
    return ca.Function("lin", [z, u], [ca.mtimes(ca.DM(A), z), z[0]])


def with_spectrum(rho: float, second: float, seed: int) -> tuple[np.ndarray, float]:
    """A 6 x 6 matrix with eigenvalues rho e^{+-0.4i}, second, 0.5 second, 0.2 and a unit row (a
    frozen parameter, acting on the others) in a random basis T, and the condition number of T.

    Since the dominant block is a scaled rotation (normal), |A^n v| = rho^n |w_1| up to a factor
    within [1/cond(T), cond(T)] once the other modes have decayed, so the mean log-growth over N
    samples is log rho to within 2 log(cond T) / N: the bound the tests use."""
    rng = np.random.default_rng(seed)
    D = np.zeros((5, 5))
    D[:2, :2] = rho * np.array([[np.cos(0.4), -np.sin(0.4)], [np.sin(0.4), np.cos(0.4)]])
    D[2, 2], D[3, 3], D[4, 4] = second, 0.5 * second, 0.2
    T = rng.normal(size=(5, 5)) + 3 * np.eye(5)
    A = np.zeros((6, 6))
    A[:5, :5] = T @ D @ np.linalg.inv(T)
    A[:5, 5] = rng.normal(size=5)          # the parameter acts on the loop
    A[5, 5] = 1.0                          # and is held
    return A, float(np.linalg.cond(T))


def measure_linear(A: np.ndarray, steps: int = 1500) -> tuple[float, np.ndarray]:
    f = linear_map(A)
    tf = tangent_function(f, f)
    n = A.shape[0]
    z0 = np.ones(n)
    passing = unit_rows(tf, z0, np.zeros(1))
    keep = np.ones((n, 1))
    keep[passing] = 0.0
    V0 = np.random.default_rng(3).normal(size=(n, 1)) * keep
    V0 /= np.linalg.norm(V0)
    res = lyapunov_rates(tangent_chunk(tf, 50, 1), z0, V0, np.zeros((1, steps)), keep, steps // 2)
    return res["columns"][0]["rate"], passing


def test_a_linear_map_measures_its_spectral_radius_without_the_held_parameter():
    A, cond = with_spectrum(0.97, 0.9, seed=0)
    rate, passing = measure_linear(A, steps=3000)
    assert list(passing) == [5]
    w = np.abs(np.linalg.eigvals(A[:5, :5]))
    assert w.max() == pytest.approx(0.97, abs=1e-12)      # the construction
    assert abs(np.log(rate / 0.97)) <= 2 * np.log(cond) / 1500
    assert rate == pytest.approx(0.97, abs=1e-4)
    # the held parameter has eigenvalue 1: kept in the perturbation it would pin the rate at 1
    f = linear_map(A)
    tf = tangent_function(f, f)
    res = lyapunov_rates(tangent_chunk(tf, 50, 1), np.ones(6), np.ones((6, 1)) / np.sqrt(6), np.zeros((1, 1500)),
                         np.ones((6, 1)), 750)
    assert res["columns"][0]["rate"] == pytest.approx(1.0, abs=1e-6)


@settings(max_examples=12, deadline=None)
@given(rho=st.floats(0.3, 1.15), gap=st.floats(0.05, 0.5), seed=st.integers(0, 1000))
def test_the_rate_is_the_spectral_radius_for_any_spectrum(rho, gap, seed):
    A, cond = with_spectrum(rho, rho * (1 - gap), seed)
    rate, _ = measure_linear(A, steps=1200)
    # 600 samples of alignment (the second mode's share falls like (1 - gap)^600 < 1e-13), then
    # 600 scored: the bound of with_spectrum
    assert abs(np.log(rate / rho)) <= 2 * np.log(cond) / 600 + 1e-12


def test_the_rate_of_a_faulted_run_is_scored_only_while_its_error_is_below_the_initial_one():
    t = np.arange(200)
    ref = np.zeros((200, 6))
    x = np.zeros((200, 6))
    err = 0.2 * np.exp(-t / 10) + 1e-3 * 1.05 ** t          # decays, then grows past 0.2 at ~t = 109
    x[:, 3] = err
    x[:, 0] = 0.1 * np.exp(-t / 5)
    end = scored_end(x, ref, fault=190)
    assert np.all(err[np.argmin(err):end] <= 0.2) and err[end] > 0.2
    assert scored_end(x, ref, fault=None) == 200


@pytest.fixture(scope="module")
def settled_cell():
    from workbench.spec.scenario import load_scenario
    from workbench.studies.stability import LoopJacobian, StabilityPlan, analyse_cell, analysis_design, grid_scenario
    base = load_scenario("paper-hold")
    plan = StabilityPlan(h=(0.1,), delay_steps=(0, 3), controllers=("fixed-zero",), certify=False)
    sc = grid_scenario(base, plan, 0.1, 3)
    cell = analyse_cell(LoopJacobian.build(analysis_design(sc, "fixed-zero")), 3, "fixed-zero")
    return sc, cell


def test_the_measured_rho_of_a_settled_run_is_the_predicted_spectral_radius(settled_cell):
    from workbench.studies.stability.measured import measure_run
    sc, cell = settled_cell
    # the predicted rho is numpy's eigenvalues of the Jacobian at the Newton fixed point; the
    # measurement never forms a Jacobian: forward-mode products along the simulated run
    m = measure_run(sc, "fixed-zero", engine="vm")
    assert cell["spectral_radius"] == pytest.approx(0.94396, abs=1e-5)
    assert m["measured_rho"] == pytest.approx(cell["spectral_radius"], abs=2e-4)
    assert abs(m["spread"]) < 1e-3 and m["diverged_at_s"] is None
    assert m["measured_rho_U_frozen"] is None              # no adaptation: U is a held parameter
    assert m["pass_through_states"] > 500                  # U, rho and the counters


def test_cli_reports_the_measured_rho_beside_the_predicted_one(tmp_path, capsys):
    import json

    from workbench.cli.main import main
    sweep_dir, out = tmp_path / "sweep", tmp_path / "stab"
    # fixed U = 0 at h = 0.3 s: d = 0 settles (rho 0.85), d = 5 diverges at 17 s (rho 1.17)
    assert main(["sweep", "--scenario", "paper-hold", "--h", "0.3", "--delay-steps", "0,5", "--seeds", "1",
                 "--controller", "fixed-zero", "--duration", "60", "--jobs", "1", "--engine", "vm",
                 "--out", str(sweep_dir)]) == 0
    capsys.readouterr()
    assert main(["stability", "--scenario", "paper-hold", "--h", "0.3", "--delay-steps", "0,5",
                 "--controller", "fixed-zero", "--no-certificate", "--compare-sweep", str(sweep_dir),
                 "--json", "--out", str(out)]) == 0
    res = json.loads(capsys.readouterr().out)
    cells = {c["d"]: c for c in res["cells"]}
    assert cells[0]["measured_rho"] == pytest.approx(cells[0]["spectral_radius"], abs=2e-3)
    assert cells[0]["measured"]["diverged_at_s"] is None and cells[0]["measured"]["scored_samples"] >= 50
    # the unstable run leaves its initial error behind within a few samples: nothing to score
    assert cells[5]["spectral_radius"] > 1.1 and cells[5]["measured"]["diverged_at_s"] is not None
    a = res["agreement"][0]["measured"]
    assert a["cells"] == 1 and a["median_abs_difference"] < 2e-3
    assert (out / "stability_rho.png").stat().st_size > 10_000
    # the new flags are validated before any work
    assert main(["stability", "--h", "0.3", "--delay-steps", "0", "--measure-samples", "3"]) == 2
    assert "--measure-samples" in capsys.readouterr().err


def test_stability_takes_the_sweeps_m_lower_and_checks_it(capsys, tmp_path):
    import json

    from workbench.cli.main import main
    args = ["--h", "0.3", "--delay-steps", "0", "--controller", "fixed-zero", "--no-certificate", "--json"]
    assert main(["stability", "--scenario", "paper-hold", *args, "--m-lower", "1.5"]) == 2
    assert "--m-lower" in capsys.readouterr().err
    assert main(["stability", "--scenario", "paper-hold", *args, "--m-lower", "0.8,M"]) == 2
    assert "--m-lower" in capsys.readouterr().err
    # the same design written into a scenario file (m_lower = 0.8) gives the same loop
    assert main(["scenario", "show", "paper-hold", "--toml"]) == 0
    toml = capsys.readouterr().out
    assert 'm_lower = "M"' in toml
    (tmp_path / "low.toml").write_text(toml.replace('m_lower = "M"', "m_lower = 0.8"))
    assert main(["stability", "--scenario", str(tmp_path / "low.toml"), *args]) == 0
    from_file = json.loads(capsys.readouterr().out)["cells"][0]["spectral_radius"]
    assert main(["stability", "--scenario", "paper-hold", *args, "--m-lower", "0.8"]) == 0
    from_flag = json.loads(capsys.readouterr().out)["cells"][0]["spectral_radius"]
    assert main(["stability", "--scenario", "paper-hold", *args]) == 0
    nominal = json.loads(capsys.readouterr().out)["cells"][0]["spectral_radius"]
    assert from_flag == pytest.approx(from_file, abs=1e-12) and abs(from_flag - nominal) > 1e-3


def test_measured_agreement_counts_the_differences_and_the_other_side_of_one():
    from workbench.studies.stability import measured_agreement
    cells = [{"h": 0.1, "d": d, "spectral_radius": p, "measured_rho": m, "spectral_radius_U_frozen": pf,
              "measured_rho_U_frozen": mf,
              "operating_points": [{"operating_point": "end of run, U frozen", "spectral_radius": ef}]}
             for d, p, m, pf, mf, ef in [(0, 0.90, 0.91, 0.80, 0.85, 0.849), (1, 0.95, 0.95, 0.85, 0.86, 0.862),
                                         (2, 1.02, 0.99, 1.01, 0.99, 0.995)]]
    cells.append({"h": 0.1, "d": 3, "spectral_radius": 1.1, "measured_rho": None})
    m = measured_agreement(cells)
    assert m["cells"] == 3
    assert m["median_abs_difference"] == pytest.approx(0.01) and m["max_abs_difference"] == pytest.approx(0.03)
    assert m["median_abs_difference_U_frozen"] == pytest.approx(0.02)
    assert m["median_abs_difference_U_frozen_end_of_run"] == pytest.approx(0.002)
    assert [(s["h"], s["d"]) for s in m["other_side_of_1"]] == [(0.1, 2)]
    assert measured_agreement([{"spectral_radius": 0.9, "measured_rho": None}]) is None


def test_measured_rho_on_worker_processes_is_the_serial_one_cell_by_cell(tmp_path):
    # two closed-loop Functions (two controllers) and two cells each: each Function's runs go to one
    # worker process, and every cell must get the numbers of the serial loop, not its neighbour's
    from workbench.cli.main import main
    from workbench.studies.stability.measured import measure_records
    from workbench.studies.sweep import load_case_records
    sweep_dir = tmp_path / "sweep"
    assert main(["sweep", "--scenario", "paper-hold", "--h", "0.3", "--delay-steps", "0,2", "--seeds", "1",
                 "--controller", "fixed-zero,fixed-ustar", "--duration", "60", "--jobs", "1", "--engine", "vm",
                 "--out", str(sweep_dir)]) == 0
    records = list(load_case_records(sweep_dir / "cases").values())
    serial = measure_records(records, samples=200, engine="vm")
    parallel = measure_records(records, samples=200, engine="vm", jobs=2)
    assert len(serial) == 4 and set(parallel) == set(serial)
    rhos = {k: v["measured_rho"] for k, v in serial.items()}
    assert len({round(r, 6) for r in rhos.values()}) == 4          # four different cells
    for k, v in serial.items():
        assert parallel[k]["measured_rho"] == v["measured_rho"] and parallel[k]["case_id"] == v["case_id"]
        assert parallel[k]["conditions"] == v["conditions"] == 1
