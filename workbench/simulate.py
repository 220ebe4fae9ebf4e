"""Run a closed loop and collect a :class:`SimulationResult`.

Engines: ``vm`` iterates the per-sample Function with ``mapaccum`` in the CasADi VM, in chunks
so that a diverged run stops early; ``loop`` is the plain per-step Python path kept only as a
debug/reference path (tests check both agree to 1e-10).
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from .closed_loop import DEAD_REASONS, ClosedLoop, apply_controller_variant, build_closed_loop
from .results import SimulationResult, versions
from .sampling import SampleSequences
from .specs import Scenario

ENGINES = ("vm", "loop")
CHUNK = 200


def _collect(cl: ClosedLoop, out: np.ndarray, seq: SampleSequences, variant: str, engine: str,
             wall: float) -> SimulationResult:
    """Build the result from the raw outputs (one column per step), truncated at a fault."""
    sl = cl.output_slices
    dead = out[sl["dead"]][0]
    bad = np.nonzero(dead > 0)[0]
    fault, diverged_at = None, None
    m = out.shape[1]
    if bad.size:
        m = int(bad[0]) + 1
        fault = DEAD_REASONS.get(int(dead[bad[0]]), "fault")
        diverged_at = float((bad[0] + 1) * cl.scenario.controller.h)
    g = {k: out[s, :m].T for k, s in sl.items()}
    h = cl.scenario.controller.h
    refs = cl.inputs(seq)[:12, :m].T
    dropped = ((seq.drop[:m] > 0.5) | ~np.all(np.isfinite(seq.noise[:m]), axis=1)).astype(float)
    sc = cl.scenario
    meta = {"scenario": sc.to_dict(), "variant": variant, "versions": versions(), "seed": sc.noise.seed,
            "engine": engine, "wall_time_s": wall, "fault": fault, "diverged_at_s": diverged_at,
            "D_max": sc.delay.D_max}
    return SimulationResult(t=np.arange(m) * h, x=g["x"], ref=refs, tau=g["tau"], tau_applied=g["tau_applied"],
                            x_hat=g["x_hat"], y=g["y"], age=g["age"][:, 0], new_sample=g["new_sample"][:, 0],
                            diag=g["diag"], dead=g["dead"][:, 0], U_norm=g["U_norm"], pos_err=g["pos_err"][:, 0],
                            dropped=dropped, meta=meta)


def run_closed_loop(cl: ClosedLoop, *, engine: str = "vm", variant: str = "default",
                    seq: SampleSequences | None = None,
                    progress: Callable[[int, int], None] | None = None) -> SimulationResult:
    """Simulate ``cl`` over its scenario's horizon.  ``seq`` overrides the seeded draws."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    seq = cl.sequences() if seq is None else seq
    U = cl.inputs(seq)
    z = cl.initial_state(seq)
    steps = U.shape[1]
    t0 = time.perf_counter()
    outs = []
    dead_off = cl.layout.offsets["dead"][0]
    if engine == "loop":
        for n in range(steps):
            z_next, o = cl.step(z, U[:, n])
            z = np.array(z_next).ravel()
            outs.append(np.array(o))
            if progress:
                progress(n + 1, steps)
            if z[dead_off] > 0:
                break
    else:
        chunk = min(CHUNK, steps)
        F = cl.step.mapaccum("closed_loop", chunk)
        for a in range(0, steps, chunk):
            Uc = U[:, a:a + chunk]
            pad = chunk - Uc.shape[1]
            if pad:
                Uc = np.hstack([Uc, np.repeat(Uc[:, -1:], pad, axis=1)])
            Z, O = F(z, Uc)
            O = np.array(O)[:, :chunk - pad]
            outs.append(O)
            z = np.array(Z)[:, chunk - pad - 1]
            if progress:
                progress(min(a + chunk, steps), steps)
            if z[dead_off] > 0:
                break
    wall = time.perf_counter() - t0
    return _collect(cl, np.hstack(outs), seq, variant, engine, wall)


def simulate(scenario: Scenario, variant: str = "default", *, engine: str = "vm",
             progress: Callable[[int, int], None] | None = None) -> SimulationResult:
    """Build the closed loop for ``scenario`` with the controller ``variant`` and run it."""
    cl = build_closed_loop(apply_controller_variant(scenario, variant))
    return run_closed_loop(cl, engine=engine, variant=variant, progress=progress)
