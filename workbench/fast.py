"""The generated-C engine: the closed loop at compiled speed (issue 7).

The per-sample Function ``closed_loop_step`` is iterated with ``mapaccum`` over a chunk of
``CHUNK`` samples and wrapped as ``closed_loop_chunk(z0, U) -> (z_end, out)`` (only the last
state leaves the chunk, every step's outputs do).  That chunk is code-generated, compiled and
loaded through the content-hashed cache of :mod:`workbench.codegen`; ``map(n, "thread")`` of the
loaded chunk runs many scenarios at once.  Evaluation goes through ``Function.buffer()`` so no
numpy <-> DM conversion happens per chunk.

Divergence and NaN detection stay inside the compiled code (the default flags keep IEEE
semantics: no ``-ffinite-math-only``), so the C and VM engines stop at the same sample.
When no C compiler works, :func:`best_engine` answers ``"vm"`` with one warning.
"""

from __future__ import annotations

import hashlib
import os
import threading
import weakref
import warnings
from dataclasses import dataclass
from typing import Callable, Sequence

import casadi as ca
import numpy as np

from . import codegen
from .closed_loop import ClosedLoop

CHUNK = 200
# mapaccum unrolls into nested groups of ``base`` calls, and each level copies every state once
# more; a flat group is cheapest to run but slow to build (base 200: 7 s, base 50: 0.2 s)
CHUNK_BASE = 50
_lock = threading.Lock()
_loaded: dict[tuple, "CompiledChunk"] = {}
_vm_chunks: dict[tuple, ca.Function] = {}
_step_keys: dict[int, tuple] = {}
_engine_checked: str | None = None


class CompilerFallbackWarning(UserWarning):
    """No C compiler: the workbench falls back to the CasADi VM (slower, same results)."""


def best_engine() -> str:
    """``"c"`` when a C compiler works, else ``"vm"`` (warning once per process).

    ``$UUVWB_ENGINE`` (c, vm or loop) overrides the choice."""
    global _engine_checked
    forced = os.environ.get("UUVWB_ENGINE", "").strip().lower()
    if forced in ("c", "vm", "loop"):
        return forced
    if _engine_checked is None:
        _engine_checked = "c" if codegen.compiler_available() else "vm"
        if _engine_checked == "vm":
            warnings.warn("no working C compiler ($CC, gcc or cc): simulating in the CasADi VM "
                          "(same results, about 10x slower)", CompilerFallbackWarning, stacklevel=2)
    return _engine_checked


def chunk_function(cl: ClosedLoop, chunk: int = CHUNK) -> ca.Function:
    """``closed_loop_chunk(z0[nz], U[50 x chunk]) -> (z_end[nz], out[n_out x chunk])``:
    ``chunk`` samples of the closed loop through ``mapaccum``, keeping only the last state."""
    # ``cl.run_step``: no freeze after a fault (the runners stop at the first fault and drop
    # what follows), so a chunk does not pay a select over all of z every sample.
    step = cl.run_step if cl.run_step is not None else cl.step
    acc = step.mapaccum("closed_loop_acc", chunk, 1, {"base": CHUNK_BASE})
    z0 = ca.MX.sym("z0", step.size1_in(0))
    U = ca.MX.sym("U", step.size1_in(1), chunk)
    Z, O = acc(z0, U)
    return ca.Function("closed_loop_chunk", [z0, U], [Z[:, chunk - 1], O], ["z0", "U"], ["z_end", "out"])


class BufferedCall:
    """Zero-copy evaluation of a Function with 2 dense inputs and 2 dense outputs via
    ``Function.buffer()``.  The numpy arrays are owned here (the buffer points into them)."""

    def __init__(self, f: ca.Function):
        self.f = f
        self._buf, self._trigger = f.buffer()
        # row-major (cols, rows) arrays have the memory layout of column-major (rows, cols)
        self.args = [np.zeros((f.size2_in(i), f.size1_in(i))) for i in range(f.n_in())]
        self.res = [np.zeros((f.size2_out(i), f.size1_out(i))) for i in range(f.n_out())]
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        """Inputs as (rows, cols) arrays; outputs as (rows, cols) views (copy before reuse)."""
        for dst, a in zip(self.args, args):
            dst[...] = np.asarray(a, dtype=float).reshape(dst.shape[::-1], order="F").T
        self._trigger()
        return [r.T for r in self.res]


@dataclass
class CompiledChunk:
    """A loaded library holding ``closed_loop_chunk`` for one closed-loop Function."""

    chunk: int
    function: ca.Function           # the external (compiled) chunk
    library: codegen.BuiltLibrary

    def mapped(self, n: int, threads: int | None) -> ca.Function:
        """The chunk over ``n`` scenarios: ``map(n, "thread", threads)`` (serial when threads <= 1)."""
        if threads is None or threads <= 1:
            return self.function.map(n, "serial")
        return self.function.map(n, "thread", int(threads))


def _step_key(cl: ClosedLoop) -> str:
    """Content hash of the per-sample Function a chunk is built from (memoised per ClosedLoop)."""
    entry = _step_keys.get(id(cl))
    if entry is not None and entry[0]() is cl:
        return entry[1]
    step = cl.run_step if cl.run_step is not None else cl.step
    key = hashlib.sha256(step.serialize().encode()).hexdigest()
    _step_keys[id(cl)] = (weakref.ref(cl), key)
    return key


def compile_chunk(cl: ClosedLoop, chunk: int = CHUNK, *, root=None,
                  opt_flags: Sequence[str] = codegen.OPT_FLAGS) -> CompiledChunk:
    """Generate, compile (or reuse from the cache) and load the chunk of ``cl``.

    Loaded libraries are kept per process; on disk the codegen cache decides (content hash).
    Raises :class:`workbench.codegen.CompilerUnavailable` without a compiler."""
    mem_key = (_step_key(cl), chunk, tuple(opt_flags), str(root))
    with _lock:
        hit = _loaded.get(mem_key)
        if hit is None:
            f = chunk_function(cl, chunk)
            # the serialised Function (hashed by codegen) fixes the code; seeds, delays and
            # initial states are run-time data, so every Monte-Carlo case shares one library
            key_data = {"what": "closed_loop_chunk", "chunk": chunk}
            lib = codegen.build_library([f], "uuvwb_closed_loop", key_data=key_data, root=root, opt_flags=opt_flags)
            hit = _loaded[mem_key] = CompiledChunk(chunk=chunk, function=lib["closed_loop_chunk"], library=lib)
        return hit


def _chunk(cl: ClosedLoop, engine: str, chunk: int) -> ca.Function:
    if engine == "c":
        return compile_chunk(cl, chunk).function
    if engine != "vm":
        raise ValueError(f"no chunk evaluator for engine {engine!r}")
    key = (_step_key(cl), chunk)
    with _lock:
        f = _vm_chunks.get(key)
        if f is None:
            f = _vm_chunks[key] = chunk_function(cl, chunk)
        return f


def chunk_evaluator(cl: ClosedLoop, engine: str, chunk: int = CHUNK) -> Callable[[np.ndarray, np.ndarray], tuple]:
    """``(z0, Uc) -> (z_end, out)`` for one chunk in the given engine ("c" or "vm")."""
    call = BufferedCall(_chunk(cl, engine, chunk))

    def run(z0, Uc):
        z_end, out = call(z0, Uc)
        return z_end[:, 0].copy(), out.copy()
    return run


def batch_evaluator(cl: ClosedLoop, n: int, engine: str, threads: int | None,
                    chunk: int = CHUNK) -> Callable[[np.ndarray, np.ndarray], tuple]:
    """``(Z0[nz x n], U[50 x chunk*n]) -> (Z_end[nz x n], out[n_out x chunk*n])`` over ``n``
    scenarios sharing ``cl.step``, through ``map(n, "thread", threads)``."""
    base = _chunk(cl, engine, chunk)
    f = base.map(n, "serial") if threads is None or threads <= 1 else base.map(n, "thread", int(threads))
    call = BufferedCall(f)

    def run(Z0, U):
        z_end, out = call(Z0, U)
        return z_end.copy(), out.copy()
    return run
