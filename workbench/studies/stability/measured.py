"""The measured rho: the per-sample contraction of a small perturbation along a simulated run.

The prediction (:func:`workbench.studies.stability.study.analyse_cell`) is the spectral radius of
the one-sample map's Jacobian at the hold fixed point.  The measurement is the same quantity taken
from the run itself: the largest Lyapunov exponent of the loop along the trajectory the simulation
makes, by the tangent (variational) recursion

    v_{n+1} = J_n v_n / |J_n v_n|,     g_n = log |J_n v_n|,     J_n = dF/dz (z_n, u_n),

with F the map the study linearises (``run_step`` of the analysed law, :func:`analysis_design`:
for the vertex law the very Function the run steps) and z_n, u_n the states and inputs of the run
(the full law).  ``J_n v_n`` is one forward-mode directional derivative of that Function (CasADi
``jtimes``), never the 1.5k x 1.5k matrix.  The measured rho is ``exp(mean g_n)`` over the scored
part of the window: for a run that settles at the fixed point it converges to the spectral radius
there (the power iteration of the product of the Jacobians), for a run that does not it is the
growth rate of a perturbation of the run as it is (its operating point, its jitter pattern).

Why this and not a twin run from a perturbed state: the tangent is the twin run's limit for an
infinitely small perturbation, renormalised every sample, so there is no perturbation size to
choose (too large: the nonlinearity answers; too small: the difference drowns in round-off within
a few hundred samples of a contracting loop) and no second model.

States the study leaves out as pass-through (a unit row: step counters, frozen parameters, event
counters) would hold a perturbation for ever and pin the measurement at 1; they are found at the
start of the window by two random probes (rows with J p = p for both) and the perturbation is kept
at zero there.  With U frozen (``measured_rho_U_frozen``, adaptive laws only) the perturbation is
also kept at zero on U: the loop with U as a parameter, as ``spectral_radius_U_frozen``.

Window: the last ``samples`` samples of the run (from the sample on which every history holds run
data), ending at its last sample or, for a run that faulted, where its error first exceeds the
error it was started with after its closest approach to rest (:func:`scored_end`); the first half
of the window aligns the perturbation with the dominant mode and is not scored (:data:`BURN_IN`).  ``spread`` is the difference of the rates of
the two halves of the scored part: how far the measurement has settled.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any, Callable, Iterable

import casadi as ca
import numpy as np

from workbench.control.variants import apply_controller_variant
from workbench.sim.closed_loop import ClosedLoop, build_closed_loop
from workbench.spec.specs import Scenario
from workbench.studies.stability.linearisation import analysis_design, has_root

MEASURE_SAMPLES = 2000   # largest window of the tangent recursion [samples] (the last of the run)
BURN_IN = 0.5            # share of the window that aligns the perturbation and is not scored
TANGENT_CHUNK = 100      # samples per evaluation of the tangent chain
UNIT_ROW_TOL = 1e-12     # |(J p)_i - p_i| <= this x max |p|: row i is a unit row (pass-through)
MIN_SCORED = 50          # fewer scored samples than this: no measurement (the perturbation has not
                         # aligned with the dominant mode: fixed U = 0, paper-hold, h = 0.2 s, d = 5
                         # scores 19 samples before its divergence and reads 0.91 against rho 1.043)
METHOD = ("largest Lyapunov exponent of the run: tangent recursion v <- J v / |J v| along the simulated states, "
          "J v by forward-mode AD of the analysed one-sample map; exp(mean log |J v|) over the scored samples")


# ------------------------------------------------------------------ the tangent recursion
def tangent_function(trajectory_step: ca.Function, linear_step: ca.Function) -> ca.Function:
    """``tangent_step(z, V, u) -> (z_next, JV)``: the next state of the run (``trajectory_step``,
    its first output) and the directional derivatives dF/dz (z, u) V of ``linear_step`` (first
    output) along the columns of V.  Both Functions take (z, u); ``linear_step`` is inlined, so the
    derivative follows only the graph of z_next (as :class:`LoopJacobian` does)."""
    nz, nu = trajectory_step.size1_in(0), trajectory_step.size1_in(1)
    z, u = ca.MX.sym("z", nz), ca.MX.sym("u", nu)
    V = ca.MX.sym("V", nz, 1)
    zn = trajectory_step(z, u)[0] if trajectory_step.n_out() > 1 else trajectory_step(z, u)
    zl = linear_step.call([z, u], True, False)[0]
    return ca.Function("tangent_step", [z, V, u], [zn, ca.jtimes(zl, z, V)], ["z", "V", "u"], ["z_next", "JV"])


def tangent_chunk(tangent: ca.Function, chunk: int, columns: int) -> ca.Function:
    """``tangent_chunk(z0, V0, U[nu x chunk], keep[nz x columns]) -> (z_end, V_end, G[columns x chunk])``:
    ``chunk`` samples of the recursion, each column of V restricted to its ``keep`` mask before and
    after the derivative (J restricted to the kept states), renormalised every sample, G the
    log-growths."""
    nz, nu = tangent.size1_in(0), tangent.size1_in(2)
    z0, V0 = ca.MX.sym("z0", nz), ca.MX.sym("V0", nz, columns)
    U, keep = ca.MX.sym("U", nu, chunk), ca.MX.sym("keep", nz, columns)
    z, V, G = z0, V0, []
    for k in range(chunk):
        cols, gs = [], []
        zn = None
        for j in range(columns):
            zn, jv = tangent(z, V[:, j] * keep[:, j], U[:, k])
            jv = jv * keep[:, j]
            nr = ca.norm_2(jv)
            cols.append(jv / nr)
            gs.append(ca.log(nr))
        z, V = zn, ca.horzcat(*cols)
        G.append(ca.vertcat(*gs))
    return ca.Function("tangent_chunk", [z0, V0, U, keep], [z, V, ca.horzcat(*G)],
                       ["z0", "V0", "U", "keep"], ["z_end", "V_end", "G"])


def unit_rows(tangent: ca.Function, z: np.ndarray, u: np.ndarray, *, seed: int = 0) -> np.ndarray:
    """The states whose row of dF/dz at (z, u) is the unit row (z_next,i = z_i + terms that do not
    move with z): two random probes p with (J p)_i = p_i (to UNIT_ROW_TOL)."""
    rng = np.random.default_rng(seed)
    n = z.size
    unit = np.ones(n, bool)
    for _ in range(2):
        p = rng.standard_normal(n)
        jp = np.asarray(tangent(z, p, u)[1]).ravel()
        unit &= np.abs(jp - p) <= UNIT_ROW_TOL * np.max(np.abs(p))
    return np.nonzero(unit)[0]


def lyapunov_rates(chunk_fn: ca.Function, z0: np.ndarray, V0: np.ndarray, U: np.ndarray, keep: np.ndarray,
                   score_from: int) -> dict[str, Any]:
    """Run the tangent recursion over the columns of U from (z0, V0) and score the log-growths
    from sample ``score_from`` on: per column the rate exp(mean g), the scored samples and the
    spread (rate of the second half of the scored samples minus that of the first).  Stops at the
    first non-finite growth (the run blew up: what came before is scored)."""
    K = chunk_fn.size2_in(2)
    m = V0.shape[1]
    z, V = np.asarray(z0, float), np.asarray(V0, float)
    steps = U.shape[1]
    G = np.full((m, steps), np.nan)
    for a in range(0, steps, K):
        Uc = U[:, a:a + K]
        pad = K - Uc.shape[1]
        if pad:
            Uc = np.hstack([Uc, np.repeat(Uc[:, -1:], pad, axis=1)])
        zc, Vc, Gc = (np.asarray(r) for r in chunk_fn(z, V, Uc, keep))
        G[:, a:a + K - pad] = Gc[:, :K - pad]
        z, V = zc.ravel(), Vc
        if not (np.all(np.isfinite(Gc)) and np.all(np.isfinite(z))):
            break
    out = []
    for j in range(m):
        g = G[j, score_from:]
        bad = np.nonzero(~np.isfinite(g))[0]
        g = g[:bad[0]] if bad.size else g
        if g.size < MIN_SCORED:
            out.append({"rate": None, "scored": int(g.size), "spread": None})
            continue
        half = g.size // 2
        out.append({"rate": float(np.exp(np.mean(g))), "scored": int(g.size),
                    "spread": float(np.exp(np.mean(g[half:])) - np.exp(np.mean(g[:half])))})
    return {"columns": out, "growth": G}


# ------------------------------------------------------------------ along a simulated run
@dataclass
class TangentModel:
    """The run's closed loop, the tangent Function of the analysed map and its chunks (built once
    per closed-loop Function: every d of a grid shares it)."""

    full: ClosedLoop
    tangent: ca.Function
    chunks: dict[int, ca.Function]

    @classmethod
    def build(cls, scenario: Scenario, controller: str) -> "TangentModel":
        full = build_closed_loop(apply_controller_variant(scenario, controller), dead_band=False)
        # the vertex law is analysed as it runs; a root law without its root (analysis_design)
        lin = build_closed_loop(analysis_design(scenario, controller), dead_band=False) if has_root(full.scenario.controller) else full
        return cls(full=full, tangent=tangent_function(full.run_step, lin.run_step), chunks={})

    def chunk(self, columns: int) -> ca.Function:
        if columns not in self.chunks:
            self.chunks[columns] = tangent_chunk(self.tangent, TANGENT_CHUNK, columns)
        return self.chunks[columns]


def scored_end(x: np.ndarray, ref: np.ndarray, fault: int | None) -> int:
    """The sample at which the measurement window ends: the run's end, or for a run that faulted
    (at sample ``fault``) the first sample after its closest approach to rest at which its position
    or attitude error exceeds the error it was started with (the perturbation the scenario gives
    it): past that the loop is in its nonlinear divergence, no longer a small perturbation of its
    linearisation.  ``x``, ``ref``: state and reference per sample (rows) up to the fault."""
    if fault is None:
        return int(x.shape[0])
    e = np.stack([np.linalg.norm(x[:, :3] - ref[:, :3], axis=1), np.linalg.norm(x[:, 3:6] - ref[:, 3:6], axis=1)])
    e0 = e[:, 0]
    use = e0 > 0
    if not use.any():
        return int(fault)
    r = np.max(e[use] / e0[use, None], axis=0)          # the error relative to the initial one
    low = int(np.argmin(r))
    over = np.nonzero(r[low:] > 1.0)[0]
    return int(low + over[0]) if over.size else int(fault)


def measure_run(scenario: Scenario, controller: str, *, samples: int = MEASURE_SAMPLES, engine: str = "auto",
                model: TangentModel | None = None, seed: int = 0) -> dict[str, Any]:
    """The measured rho of one run of ``scenario`` (a sweep case's scenario, before the controller
    variant) with ``controller``: the run is simulated (``engine``, as the sweep does) to find its
    length (and, when it faults, :func:`scored_end`), then the tangent recursion runs in the CasADi
    VM over the window: the last ``samples`` samples before that end, at most from the sample at
    which every history of the loop holds run data (L + D_max + 2); its last half is scored.

    Returns measured_rho (U as states when the law adapts, as ``spectral_radius``),
    measured_rho_U_frozen (adaptive laws only), spread (rate of the second half of the scored
    samples minus that of the first), window_s, scored_s (the scored part), scored_samples,
    pass_through_states (held at zero), diverged_at_s of the run, method."""
    from workbench.sim.native import chunk_evaluator
    from workbench.sim.simulate import CHUNK, resolve
    if model is None:
        model = TangentModel.build(scenario, controller)
    cl = dataclasses.replace(model.full, scenario=apply_controller_variant(scenario, controller))
    lay = cl.layout
    seq = cl.sequences()
    U = cl.inputs(seq)
    steps = U.shape[1]
    h = float(cl.scenario.controller.h)
    # the run: its length (first fault), its states at the chunk boundaries and its errors
    K0 = min(CHUNK, steps)
    run = chunk_evaluator(cl, resolve(engine), K0)
    sl = cl.output_slices
    z = cl.initial_state(seq)
    saved, xs = {0: z.copy()}, []
    fault = None
    for a in range(0, steps, K0):
        Uc = U[:, a:a + K0]
        pad = K0 - Uc.shape[1]
        if pad:
            Uc = np.hstack([Uc, np.repeat(Uc[:, -1:], pad, axis=1)])
        z, O = run(z, Uc)
        O = O[:, :K0 - pad]
        xs.append(O[sl["x"]].T)
        dead = np.nonzero(O[sl["dead"].start] > 0)[0]
        if dead.size:
            fault = a + int(dead[0])        # the fault's sample: the state after it is dead
            break
        saved[a + K0] = z.copy()
    x = np.vstack(xs)[:steps if fault is None else fault]
    end = scored_end(x, U[:12, :x.shape[0]].T, fault)
    warm = min(lay.L + lay.Ls + 2, end // 2)
    start = max(end - int(samples), warm)
    base = max(k for k in saved if k <= start)
    z0 = saved[base]
    for n in range(base, start):            # to the window's first sample
        z0 = np.asarray(cl.run_step(z0, U[:, n])[0]).ravel()
    adapts = cl.scenario.controller.adaptation != "off"
    passing = unit_rows(model.tangent, z0, U[:, start], seed=seed)
    keep = np.ones((lay.size, 2 if adapts else 1))
    keep[passing, :] = 0.0
    if adapts:
        ua, ub, _ = lay.offsets["U"]
        keep[ua:ub, 1] = 0.0
    rng = np.random.default_rng(seed + 1)
    V0 = rng.standard_normal(keep.shape) * keep
    V0 = V0 / np.linalg.norm(V0, axis=0)
    score_from = int(round(BURN_IN * (end - start)))
    res = lyapunov_rates(model.chunk(keep.shape[1]), z0, V0, U[:, start:end], keep, score_from)
    cols = res["columns"]
    return {"measured_rho": cols[0]["rate"], "measured_rho_U_frozen": cols[1]["rate"] if adapts else None,
            "spread": cols[0]["spread"], "spread_U_frozen": cols[1]["spread"] if adapts else None,
            "window_s": [start * h, end * h], "scored_s": [(start + score_from) * h, end * h],
            "scored_samples": cols[0]["scored"], "pass_through_states": int(passing.size),
            "diverged_at_s": None if fault is None else (fault + 1) * h, "method": METHOD}


# ------------------------------------------------------------------ over a sweep's cases
def cell_key(rec: dict[str, Any]) -> tuple[str, float, int]:
    k = rec["key"]
    return (str(k["controller"]), round(float(k["h"]), 12), int(k["d"]))


def measure_records(records: Iterable[dict[str, Any]], *, cells: Iterable[tuple[str, float, int]] | None = None,
                    samples: int = MEASURE_SAMPLES, engine: str = "auto", jobs: int = 1,
                    progress: Callable[[int, int], None] | None = None) -> dict[tuple[str, float, int], dict[str, Any]]:
    """The measured rho of each (controller, h, d) cell of a sweep's case records (``cases/*.json``:
    key, scenario), restricted to ``cells`` when given.  Within a cell each condition (noise,
    M_lower, delta-d, gain, ...) is measured on its first seed (a hold without noise or jitter runs
    the same for every seed); the cell's measured_rho is the largest over its conditions, with the
    case id that gave it.  One tangent model per closed-loop Function; the run is replayed with the
    engine that ran the case (``engine`` when the record does not say).

    ``jobs`` > 1: the runs of each closed-loop Function (one tangent model) go to one of that many
    worker processes; the cells are put together in the same order as with jobs = 1, so the numbers
    are the same."""
    want = None if cells is None else {(c, round(float(h), 12), int(d)) for c, h, d in cells}
    first: dict[tuple, dict[str, Any]] = {}
    for rec in records:
        ck = cell_key(rec)
        if want is not None and ck not in want:
            continue
        cond = json.dumps({k: v for k, v in rec["key"].items() if k != "seed"}, sort_keys=True, default=str)
        if cond not in first or int(rec["key"]["seed"]) < int(first[cond]["key"]["seed"]):
            first[cond] = rec
    todo = sorted(first.values(), key=lambda r: (cell_key(r), json.dumps(r["key"], sort_keys=True, default=str)))
    # the runs of one closed-loop Function share its tangent model: one group, one worker
    groups: dict[str, list[int]] = {}
    for i, rec in enumerate(todo):
        groups.setdefault(_model_key(rec), []).append(i)
    tasks = [(g, [todo[i] for i in idx], samples, engine) for g, idx in groups.items()]
    measured: list[dict[str, Any] | None] = [None] * len(todo)
    done = 0
    if progress:
        progress(0, len(todo))
    jobs = max(1, min(int(jobs), len(tasks)))

    def collect(results) -> None:
        nonlocal done
        for g, ms in results:
            for i, m in zip(groups[g], ms):
                measured[i] = m
            done += len(ms)
            if progress:
                progress(done, len(todo))

    if jobs == 1:
        collect(map(_measure_group, tasks))
    else:
        from workbench.studies.sweep import ProcessBackend
        with ProcessBackend(jobs) as backend:
            collect(backend.run(_measure_group, tasks))
    out: dict[tuple, dict[str, Any]] = {}
    for rec, m in zip(todo, measured):
        ck = cell_key(rec)
        prev = out.get(ck)
        if prev is None or _worse(m, prev):
            m["conditions"] = (prev or {}).get("conditions", 0) + 1
            out[ck] = m
        else:
            prev["conditions"] += 1
    return out


def _model_key(rec: dict[str, Any]) -> str:
    """The closed-loop Function a case record runs (its controller and the scenario's function key)."""
    from workbench.sim.simulate import function_key
    ctrl = str(rec["key"]["controller"])
    return ctrl + function_key(apply_controller_variant(Scenario.from_dict(rec["scenario"]), ctrl))


def _measure_group(task) -> tuple[str, list[dict[str, Any]]]:
    """(its key, measure_run on each record in order) of one closed-loop Function's records (one
    tangent model)."""
    key, recs, samples, engine = task
    model = None
    out = []
    for rec in recs:
        sc = Scenario.from_dict(rec["scenario"])
        ctrl = str(rec["key"]["controller"])
        if model is None:
            model = TangentModel.build(sc, ctrl)
        # the engine that ran the case (its C library is then in the build cache), else ``engine``
        eng = (rec.get("run") or {}).get("engine") or rec.get("metrics", {}).get("engine") or engine
        m = measure_run(sc, ctrl, samples=samples, engine=eng if eng in ("c", "vm") else engine, model=model)
        m["case_id"] = rec.get("case_id")
        m["seed"] = rec["key"].get("seed")
        out.append(m)
    return key, out


def _worse(a: dict[str, Any], b: dict[str, Any]) -> bool:
    ra, rb = a.get("measured_rho"), b.get("measured_rho")
    if ra is None:
        return False
    return rb is None or ra > rb

