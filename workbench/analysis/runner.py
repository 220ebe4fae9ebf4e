"""One place where the analysis runs a closed loop: ``run(scenario, variant, engine)``.

Engines ``auto``/``c``/``loop`` go through :func:`workbench.simulate.simulate` (``auto`` resolved
by ``commands.simulate.resolve_engine``, as ``uuvwb simulate`` does).  For ``vm`` the analysis
iterates ``closed_loop_step.mapaccum`` in chunks itself, as the foundation's VM engine did: the
chunk Function the simulator now builds for the VM (``fast.chunk_function``, fully unrolled)
took 8.2 s to construct per closed loop against 0.02 s to evaluate a 200-sample chunk
(measured on the case study), and a sweep builds a new closed loop for every case.  Results are
identical (same per-sample Function, same chunking, same ``_collect``).
"""

from __future__ import annotations

import time

import numpy as np

from ..closed_loop import apply_controller_variant, build_closed_loop
from ..results import SimulationResult
from ..specs import Scenario

CHUNK = 200


def run(scenario: Scenario, variant: str = "default", engine: str = "vm") -> SimulationResult:
    """Simulate ``scenario`` with the controller ``variant``."""
    from .. import simulate as sim
    if engine != "vm":
        from ..commands.simulate import resolve_engine
        eng = resolve_engine(engine)
        if eng not in sim.ENGINES:
            eng = "vm"
        if eng != "vm":
            return sim.simulate(scenario, variant, engine=eng)
    cl = build_closed_loop(apply_controller_variant(scenario, variant))
    seq = cl.sequences()
    U = cl.inputs(seq)
    z = cl.initial_state(seq)
    steps = U.shape[1]
    chunk = min(CHUNK, steps)
    F = cl.step.mapaccum("closed_loop", chunk)
    dead_off = cl.layout.offsets["dead"][0]
    outs = []
    t0 = time.perf_counter()
    for a in range(0, steps, chunk):
        Uc = U[:, a:a + chunk]
        pad = chunk - Uc.shape[1]
        if pad:
            Uc = np.hstack([Uc, np.repeat(Uc[:, -1:], pad, axis=1)])
        Z, O = F(z, Uc)
        outs.append(np.array(O)[:, :chunk - pad])
        z = np.array(Z)[:, chunk - pad - 1]
        if z[dead_off] > 0:
            break
    return sim._collect(cl, np.hstack(outs), seq, variant, "vm", time.perf_counter() - t0)
