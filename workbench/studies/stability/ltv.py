"""The frozen-time spectral radius along the run the simulation makes (a linear time-varying view
of a manoeuvre)."""

from __future__ import annotations

from typing import Any

import numpy as np

from workbench.control.variants import apply_controller_variant
from workbench.sim.closed_loop import build_closed_loop
from workbench.spec.specs import Scenario
from workbench.studies.stability.linearisation import (PASS_THROUGH, LoopJacobian, analysis_design, block_indices,
                                                       core_states, spectrum, state_labels)

# ------------------------------------------------------------------ along a trajectory (LTV)
def frozen_time_radii(lj: LoopJacobian, step, z: np.ndarray, U: np.ndarray, take, free: np.ndarray, *,
                      stop_on_nonfinite: bool = False) -> tuple[list[tuple[int, float, np.ndarray]], int | None]:
    """Step a loop from ``z`` over the input columns of ``U`` (``step(z, u)[0]``: the next state)
    and, at each sample n with ``take(n)``, take the spectral radius of ``lj``'s one-sample
    Jacobian at (z_n, u_n) on the states ``free`` (pass-through rows out, decoupled ones by their
    diagonal: :func:`core_states`).  A Jacobian that is not finite is skipped, or with
    ``stop_on_nonfinite`` ends the series there.  Returns ([(n, rho, z_n)], the sample at which
    the run faulted or stopped, else None)."""
    lay = lj.layout
    labels = state_labels(lay)
    dead = lay.offsets["dead"][0]
    rows: list[tuple[int, float, np.ndarray]] = []
    for n in range(U.shape[1]):
        if take(n):
            A = lj.jac(z, U[:, n])
            if np.all(np.isfinite(A)):
                core, dec, _ = core_states(A, free)
                rows.append((n, spectrum(A, core, dec, labels)["spectral_radius"], z))
            elif stop_on_nonfinite:
                return rows, n
        z = np.asarray(step(z, U[:, n])[0]).ravel()
        if z[dead] > 0 or not np.all(np.isfinite(z)):
            return rows, n + 1
    return rows, None


def ltv_profile(scenario: Scenario, controller: str, *, every: int = 10) -> dict[str, Any]:
    """Frozen-time spectral radius of the root-free linearisation along the run the simulation
    makes (full law, the scenario's manoeuvre, jitter and noise): the loop is stepped sample by
    sample with ``run_step`` and, every ``every`` samples, the Jacobian of the root-free map is
    taken at that state and input.  A manoeuvre that drives the loop through states where the
    frozen-time rho exceeds 1 for long can destabilise a cell the hold linearisation calls stable
    (the linear test cannot see amplitude).  Returns the series and its maxima in the manoeuvre
    window and in the final hold."""
    full = build_closed_loop(apply_controller_variant(scenario, controller), dead_band=False)
    lj = LoopJacobian.build(analysis_design(scenario, controller))
    lay = lj.layout
    seq = full.sequences()
    U = full.inputs(seq)
    z = full.initial_state(seq)
    free = np.setdiff1d(np.arange(lay.size), block_indices(lay, PASS_THROUGH))
    h = scenario.controller.h
    rows, dead = frozen_time_radii(lj, full.run_step, z, U, lambda n: n % every == 0 and n > lay.L, free)
    dead_at = None if dead is None else dead * h
    t = np.asarray([n * h for n, _, _ in rows])
    rho = np.asarray([r for _, r, _ in rows])
    err = [float(np.linalg.norm(lay.get(zn, "x").ravel()[:3] - U[:3, n])) for n, _, zn in rows]
    ref = scenario.reference
    man = (t >= ref.t_start) & (t <= ref.t_end) if ref.kind != "hold" else np.zeros(t.size, bool)
    tail = t > (ref.t_end if ref.kind != "hold" else 0.0)
    return {"t": t.tolist(), "spectral_radius": rho.tolist(), "position_error_m": err, "diverged_at_s": dead_at,
            "max_rho_manoeuvre": float(rho[man].max()) if man.any() else None,
            "max_rho_after": float(rho[tail].max()) if tail.any() else None,
            "fraction_rho_above_1": float(np.mean(rho > 1)) if rho.size else None}


# ------------------------------------------------------------------ the nominal manoeuvre's frozen-time growth
MANOEUVRE_SPACING_S = 0.5      # time between the frozen-time linearisations along the reference motion


def nominal_run_scenario(run_scenario: Scenario) -> Scenario:
    """The cell's run without what a draw adds: no measurement noise, no losses and the nominal
    delay every sample (no jitter) -- the one deterministic run the linear analysis speaks of."""
    delay = run_scenario.delay.replace(pattern="none", amplitude=0)
    noise = run_scenario.noise.replace(std=np.zeros_like(np.asarray(run_scenario.noise.std, float)),
                                       drop_probability=0.0)
    return run_scenario.replace(delay=delay, noise=noise)


def manoeuvre_growth(lj: LoopJacobian, scenario: Scenario, *, spacing_s: float = MANOEUVRE_SPACING_S,
                     hold_U: bool = False) -> dict[str, Any] | None:
    """The frozen-time growth of a perturbation along the reference motion of ``scenario`` (a run
    on the study's own map, sharing ``lj``'s Function; :func:`nominal_run_scenario` of the cell's
    run): the loop is stepped from its initial state and, every ``spacing_s`` seconds from the
    reference's ``t_start`` to its ``t_end``, the Jacobian of the one-sample map is taken at the
    state and input of that sample and its spectral radius rho(t_k) computed (with ``hold_U``, U's
    rows and columns left out: the loop with U frozen at its value there, as
    ``spectral_radius_U_frozen``).  Frozen in time, a perturbation grows by rho(t_k) a sample, so
    over the motion by G = exp(sum_k n_k ln rho(t_k)), n_k the samples between two linearisations
    (a Riemann sum of the frozen-time rate; not a bound on the time-varying loop).

    Returns log_growth (ln G), growth (G), the rho series, its maximum, the share of the motion
    with rho > 1, the time of a fault (None) and the number of Jacobians; None for a reference
    that does not move."""
    import dataclasses
    ref = scenario.reference
    if not ref.moves:
        return None
    cl = dataclasses.replace(lj.loop, scenario=scenario)
    lay = cl.layout
    seq = cl.sequences()
    Uin = cl.inputs(seq)
    z = cl.initial_state(seq)
    h = float(scenario.controller.h)
    every = max(1, int(round(float(spacing_s) / h)))
    n0 = max(int(np.ceil(float(ref.t_start) / h - 1e-9)), lay.L + 1)
    n1 = min(int(np.floor(float(ref.t_end) / h + 1e-9)), Uin.shape[1])
    free = np.setdiff1d(np.arange(lay.size), block_indices(lay, PASS_THROUGH))
    if hold_U:
        free = np.setdiff1d(free, block_indices(lay, ("U",)))
    rows, dead = frozen_time_radii(lj, cl.run_step, z, Uin[:, :n1], lambda n: n >= n0 and (n - n0) % every == 0,
                                   free, stop_on_nonfinite=True)
    dead_at = None if dead is None else dead * h
    t = [n * h for n, _, _ in rows]
    weight = [min(every, n1 - n) for n, _, _ in rows]
    r = np.asarray([x for _, x, _ in rows], float)
    log_g = float(np.sum(np.asarray(weight) * np.log(np.maximum(r, 1e-300)))) if r.size else 0.0
    return {"log_growth": log_g, "growth": float(np.exp(min(log_g, 700.0))), "t": t, "spectral_radius": r.tolist(),
            "max_rho": float(r.max()) if r.size else None,
            "fraction_rho_above_1": float(np.mean(r > 1.0)) if r.size else None,
            "diverged_at_s": dead_at, "jacobians": int(r.size), "spacing_s": every * h, "U_frozen": bool(hold_U),
            "t_start": float(ref.t_start), "t_end": float(ref.t_end)}
