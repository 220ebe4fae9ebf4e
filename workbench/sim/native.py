"""The generated-C engine: the closed loop at compiled speed.

The per-sample Function (``ClosedLoop.run_step``: ``closed_loop_step`` without the post-fault
freeze) is iterated over a chunk of ``CHUNK`` samples, as a chain of calls in one MX graph
(default) or with ``mapaccum``, and wrapped as ``closed_loop_chunk(z0, U) -> (z_end, out)``
(only the last state leaves the chunk, every step's outputs do).  That chunk is code-generated,
compiled and loaded through the content-hashed cache of :mod:`workbench.base.buildcache`; many
scenarios run at once through ``map(n, "thread")`` of the loaded chunk (or, optionally, the
compiled chunk called from Python threads through ctypes).  Single runs evaluate through
``Function.buffer()``, so no numpy <-> DM conversion happens per chunk.

Divergence and NaN detection stay inside the compiled code (the default flags keep IEEE
semantics: no ``-ffinite-math-only``), so the C and VM engines stop at the same sample.
When no C compiler works, :func:`best_engine` answers ``"vm"`` with one warning.
"""

from __future__ import annotations

import concurrent.futures
import ctypes
import hashlib
import os
import platform
import threading
import weakref
import warnings
from dataclasses import dataclass
from typing import Callable, Sequence

import casadi as ca
import numpy as np

from workbench.base import buildcache as codegen
from workbench.sim.closed_loop import ClosedLoop

CHUNK = 200


AVX2_FLAGS = ("-mavx2",)
# AVX-512 (F + VL) for its 32 vector registers: the scalar code of the SX blocks (RK4 sub-step,
# predictor, gain update) spills far less than with x86's 16 (the RK4 sub-step's stack operands
# 510 -> 294), ~9 % less run time on the case study.  AVX-512F also brings FMA instructions, which
# would round differently from the VM: contraction stays off (-std=c99, and -ffp-contract=off
# said explicitly) and the straight-line (SLP) vectoriser is off, whose add/sub pattern gcc 12
# fuses into vfmsubadd whatever -ffp-contract says (seen on the quaternion of plant_enter).
# 256-bit vectors at most: the copy loops gain nothing from zmm, and on some CPUs zmm lowers the
# clock.
AVX512_FLAGS = ("-mavx512f", "-mavx512vl", "-mprefer-vector-width=256", "-fno-tree-slp-vectorize",
                "-ffp-contract=off")


def host_isa_flags() -> tuple[str, ...]:
    """AVX512_FLAGS on an x86-64 Linux machine whose CPU has AVX-512 F and VL, else AVX2_FLAGS
    (``-mavx2``) where it has AVX2, else ().

    The simulation library is built on, and for, the machine that runs it (its cache key holds
    the flags, so a machine without these extensions computes another key and builds its own).
    AVX2 gives the three-operand VEX forms of the same scalar SSE2 operations: the register
    copies x86's two-operand forms need before each destructive op disappear (about 19 % of the
    chunk's instructions, callgrind) and the copy loops move 4 doubles at once; AVX-512 adds the
    registers (AVX512_FLAGS).  The arithmetic is the same: no FMA, no reassociation, so the
    library's numbers equal the VM's bit for bit as before."""
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        return ()
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("flags"):
                    have = set(line.split(":", 1)[-1].split())
                    if {"avx512f", "avx512vl"} <= have:
                        return AVX512_FLAGS
                    return AVX2_FLAGS if "avx2" in have else ()
    except OSError:
        pass
    return ()


# Flags of the simulation library: strict warnings (codegen.STRICT_FLAGS) plus the project's
# optimisation flags (codegen.OPT_FLAGS, measured there) and this machine's vector ISA.
OPT_FLAGS = codegen.OPT_FLAGS + host_isa_flags()
# valgrind (benchmarks/instructions.py) runs no AVX-512 instruction: profiles build with AVX2 instead
CALLGRIND_FLAGS = codegen.OPT_FLAGS + (AVX2_FLAGS if host_isa_flags() else ())
# mapaccum unrolls into nested groups of ``base`` calls, and each level copies every state once
# more; a flat group is cheapest to run but slow to build (base 200: 7 s, base 50: 0.2 s)
CHUNK_BASE = 50
CHUNK_FORM = "chain"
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


def chunk_function(cl: ClosedLoop, chunk: int = CHUNK, form: str | None = None) -> ca.Function:
    """``closed_loop_chunk(z0[nz], U[50 x chunk]) -> (z_end[nz], out[n_out x chunk])``:
    ``chunk`` samples of the closed loop, keeping only the last state.

    form "chain" (default, CHUNK_FORM): the per-sample Function called ``chunk`` times in one MX
    graph, each state handed to the next call in place; "mapaccum": ``step.mapaccum`` (nested in
    groups of CHUNK_BASE), which accumulates every state and copies it once per nesting level.
    Both call the same per-sample code (its body is generated once; nothing is unrolled in SX)
    and give identical numbers; the chain measured ~10-15 % faster per sample in C (no state
    copies, a 0.3 MB instead of 2.4 MB work array), see benchmarks/README.md.
    """
    form = CHUNK_FORM if form is None else form
    # ``cl.run_step``: no freeze after a fault (the runners stop at the first fault and drop
    # what follows), so a chunk does not pay a select over all of z every sample.
    step = cl.run_step if cl.run_step is not None else cl.step
    z0 = ca.MX.sym("z0", step.size1_in(0))
    U = ca.MX.sym("U", step.size1_in(1), chunk)
    if form == "mapaccum":
        acc = step.mapaccum("closed_loop_acc", chunk, 1, {"base": CHUNK_BASE})
        Z, O = acc(z0, U)
        z_end = Z[:, chunk - 1]
    elif form == "chain":
        z_end, outs = z0, []
        for k in range(chunk):
            z_end, o = step(z_end, U[:, k])
            outs.append(o)
        O = ca.horzcat(*outs)
    else:
        raise ValueError(f"chunk form must be 'chain' or 'mapaccum', got {form!r}")
    return ca.Function("closed_loop_chunk", [z0, U], [z_end, O], ["z0", "U"], ["z_end", "out"])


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


class NativeChunk:
    """Direct ``ctypes`` calls of the compiled ``closed_loop_chunk`` (same machine code as the
    ``casadi.external`` it was loaded as).  ctypes releases the GIL during each call, so Python
    threads, each with its own work arrays, run scenarios in parallel.  An alternative to
    CasADi's ``map(n, "thread")`` (the default batch path); both measured the same speed-up."""

    def __init__(self, so_path, fname: str, f: ca.Function):
        self._dll = ctypes.CDLL(str(so_path))
        self._fn = getattr(self._dll, fname)
        self._fn.restype = ctypes.c_int
        int_size = getattr(self._dll, "uuvwb_closed_loop_casadi_int_size")()
        self._cint = {4: ctypes.c_int32, 8: ctypes.c_int64}[int_size]
        sz = [self._cint() for _ in range(4)]
        getattr(self._dll, fname + "_work")(*[ctypes.byref(v) for v in sz])
        self.sz_arg, self.sz_res, self.sz_iw, self.sz_w = (int(v.value) for v in sz)
        self.nz, self.nu, self.n_out = f.size1_in(0), f.size1_in(1), f.size1_out(1)
        self.chunk = f.size2_in(1)

    def worker(self):
        """A callable ``(z0, U_T, z_end, O_T)`` with its own work arrays (one per thread).
        U_T is (chunk, nu) C-order = U (nu, chunk) column-major; O_T likewise (chunk, n_out)."""
        arg = (ctypes.c_void_p * max(self.sz_arg, 2))()
        res = (ctypes.c_void_p * max(self.sz_res, 2))()
        iw = (self._cint * max(self.sz_iw, 1))()
        w = np.zeros(max(self.sz_w, 1))
        w_ptr = w.ctypes.data_as(ctypes.c_void_p)
        fn = self._fn

        def call(z0: np.ndarray, U_T: np.ndarray, z_end: np.ndarray, O_T: np.ndarray) -> None:
            arg[0], arg[1] = z0.ctypes.data, U_T.ctypes.data
            res[0], res[1] = z_end.ctypes.data, O_T.ctypes.data
            if fn(arg, res, iw, w_ptr, 0):
                raise RuntimeError("closed_loop_chunk returned an error")
        call.keepalive = (arg, res, iw, w)  # type: ignore[attr-defined]
        return call

    def run_batch(self, Z0: np.ndarray, U: np.ndarray, threads: int) -> tuple[np.ndarray, np.ndarray]:
        """(Z0[nz x n], U[nu x chunk*n]) -> (Z_end[nz x n], out[n_out x chunk*n])."""
        n, K = Z0.shape[1], self.chunk
        Z0T = np.ascontiguousarray(Z0.T)
        UT = np.ascontiguousarray(U.T).reshape(n, K, self.nu)
        ZT = np.empty((n, self.nz))
        OT = np.empty((n, K, self.n_out))
        threads = max(1, min(int(threads), n))
        parts = np.array_split(np.arange(n), threads)

        def work(idx):
            call = self.worker()
            for k in idx:
                call(Z0T[k], UT[k], ZT[k], OT[k])
        if threads == 1:
            work(parts[0])
        else:
            with concurrent.futures.ThreadPoolExecutor(threads) as ex:
                list(ex.map(work, parts))
        return ZT.T, OT.reshape(n * K, self.n_out).T


@dataclass
class CompiledChunk:
    """A loaded library holding ``closed_loop_chunk`` for one closed-loop Function."""

    chunk: int
    function: ca.Function           # the external (compiled) chunk
    library: codegen.BuiltLibrary
    native: NativeChunk | None = None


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
                  opt_flags: Sequence[str] = OPT_FLAGS) -> CompiledChunk:
    """Generate, compile (or reuse from the cache) and load the chunk of ``cl``.

    Loaded libraries are kept per process; on disk the codegen cache decides (content hash).
    Raises :class:`workbench.base.buildcache.CompilerUnavailable` without a compiler."""
    mem_key = (_step_key(cl), chunk, tuple(opt_flags), str(root))
    with _lock:
        hit = _loaded.get(mem_key)
        if hit is None:
            f = chunk_function(cl, chunk)
            # the serialised Function (hashed by codegen) fixes the code; seeds, delays and
            # initial states are run-time data, so every Monte-Carlo case shares one library
            key_data = {"what": "closed_loop_chunk", "chunk": chunk}
            lib = codegen.build_library([f], "uuvwb_closed_loop", key_data=key_data, root=root, opt_flags=opt_flags)
            hit = _loaded[mem_key] = CompiledChunk(chunk=chunk, function=lib["closed_loop_chunk"], library=lib,
                                                   native=NativeChunk(lib.so_path, "closed_loop_chunk", f))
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
                    chunk: int = CHUNK, via: str = "map") -> Callable[[np.ndarray, np.ndarray], tuple]:
    """``(Z0[nz x n], U[50 x chunk*n]) -> (Z_end[nz x n], out[n_out x chunk*n])`` over ``n``
    scenarios sharing ``cl.step``: ``map(n, "thread", threads)`` of the chunk (``map(n)`` when
    threads <= 1) -- of the compiled chunk for "c", of the VM chunk for "vm".  ``via="ctypes"``
    (C only) calls the compiled chunk per scenario from Python threads instead
    (:class:`NativeChunk`); both give the same numbers."""
    threads = 1 if threads is None else int(threads)
    if engine == "c" and via == "ctypes":
        native = compile_chunk(cl, chunk).native
        assert native is not None

        def run_c(Z0, U):
            return native.run_batch(Z0, U, threads)
        return run_c
    if via not in ("map", "ctypes"):
        raise ValueError(f"via must be 'map' or 'ctypes', got {via!r}")
    base = _chunk(cl, engine, chunk)
    f = base.map(n, "serial") if threads <= 1 else base.map(n, "thread", threads)
    call = BufferedCall(f)

    def run(Z0, U):
        z_end, out = call(Z0, U)
        return z_end.copy(), out.copy()
    return run
