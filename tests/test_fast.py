"""The generated-C engine (workbench/fast.py): same numbers as the VM, same early stop, cache,
batch over scenarios, and the fallback when no compiler works.  No timings here (see
benchmarks/closed_loop.py)."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

from workbench.base import buildcache as codegen
from workbench.sim import native as fast
from workbench.sim.closed_loop import build_closed_loop
from workbench.sim.simulate import run_closed_loop, simulate_batch

needs_gcc = pytest.mark.skipif(not codegen.compiler_available(), reason="no C compiler")
FIELDS = ("x", "tau", "tau_applied", "x_hat", "y", "age", "new_sample", "diag", "dead", "U_norm", "pos_err")


def assert_same(a, b, tol=1e-10):
    assert len(a.t) == len(b.t)
    assert a.meta["fault"] == b.meta["fault"] and a.meta["diverged_at_s"] == b.meta["diverged_at_s"]
    for name in FIELDS:
        A, B = getattr(a, name), getattr(b, name)
        assert np.max(np.abs(A - B), initial=0.0) <= tol * max(1.0, np.abs(A).max(initial=0.0)), name


@pytest.fixture
def short_case(case_study):
    # 250 steps: one full chunk of 200 and a padded one; the chunk (and library) of the full run
    return case_study.replace(duration_s=25.0)


@pytest.mark.gcc
@needs_gcc
def test_c_engine_equals_vm(short_case):
    cl = build_closed_loop(short_case)
    c = run_closed_loop(cl, engine="c")
    v = run_closed_loop(cl, engine="vm")
    assert len(c.t) == 250 and c.meta["engine"] == "c" and v.meta["engine"] == "vm"
    assert_same(c, v)


def _variant_cases():
    """Closed loops that the other tests simulate on the VM (``auto`` is the VM in the tests), each
    with several of their features so that one compile covers them: the literal reading (it stops
    at a controller fault, as in the case study); the root's minus sign with the paper's gain, the
    projection and the ideal adaptation on the Euler plant; the eight thrusters with the residual
    adaptation and a stuck sensor (the run stops at its detection); the rigid-body lower bound
    without the predictor, with an actuator delay and dropped samples."""
    from workbench.control.variants import apply_controller_variant
    from workbench.spec.scenario import load_scenario
    sc = load_scenario("paper-case-study").replace(duration_s=20.0)
    thr = load_scenario("paper-case-study-thrusters").replace(duration_s=20.0)
    rb = apply_controller_variant(load_scenario("rigid-body-bound").replace(duration_s=20.0), "no-predictor")
    root = sc.controller.replace(tau2_law="root", root_sign="minus", gain="paper", alpha=1e-3, projection_radius=0.5,
                                 adaptation="ideal")
    return {
        "literal": apply_controller_variant(sc, "literal"),
        "root-minus-paper-gain-ideal-euler": sc.replace(plant=sc.plant.replace(integrator="euler"), controller=root),
        "thrusters-residual-stuck-sensor": thr.replace(faults={"stuck_start": 150, "stuck_steps": 40},
                                                       controller=thr.controller.replace(adaptation="residual")),
        "rigid-body-no-predictor-actuator-delay-drops": rb.replace(
            delay=rb.delay.replace(actuator_steps=2), noise=rb.noise.replace(drop_probability=0.2, seed=2)),
    }


@pytest.mark.gcc
@needs_gcc
@pytest.mark.parametrize("name", list(_variant_cases()))
def test_c_engine_equals_vm_on_the_variants(name):
    sc = _variant_cases()[name]
    cl = build_closed_loop(sc)
    c, v = run_closed_loop(cl, engine="c"), run_closed_loop(cl, engine="vm")
    assert c.meta["engine"] == "c" and len(c.t) > 20
    assert_same(c, v)


def lossy(sc, seed):
    """Dropped samples: 8 in a row age the newest sample beyond D_max = 7, a delay fault."""
    return sc.replace(noise=sc.noise.replace(seed=seed, drop_probability=0.4))


@pytest.mark.gcc
@needs_gcc
def test_c_engine_stops_at_the_same_fault_as_vm_and_loop(short_case):
    """A run that faults in the second chunk is truncated at the same sample by every engine."""
    cl = build_closed_loop(lossy(short_case, 6))
    c, v, lp = (run_closed_loop(cl, engine=e) for e in ("c", "vm", "loop"))
    assert c.meta["fault"] == "delay beyond D_max" and 200 < len(c.t) < 250
    assert_same(c, v)
    assert_same(c, lp)


@pytest.mark.gcc
@needs_gcc
def test_nan_state_is_detected_in_compiled_code(short_case):
    """The default flags keep IEEE semantics, so the NaN check inside the C code stays valid."""
    cl = build_closed_loop(short_case)
    assert not any("finite-math" in f or "fast-math" in f for f in codegen.OPT_FLAGS + fast.OPT_FLAGS)
    run = fast.chunk_evaluator(cl, "c")
    z0 = cl.initial_state()
    a, _, _ = cl.layout.offsets["x"]
    z0[a + 7] = np.nan
    _, out = run(z0, cl.inputs()[:, :200])
    dead = out[cl.output_slices["dead"]][0]
    assert dead[0] == 1.0      # diverged at the first sample; the runners stop there


@pytest.mark.gcc
@needs_gcc
def test_simulation_library_has_no_fused_multiply_add(short_case):
    """The library's ISA flags may bring FMA instructions (AVX-512F has them): none may be in the
    machine code (a fused a*b+c rounds once, the VM twice), and the C run equals the VM's bit for bit."""
    import shutil
    import subprocess
    cl = build_closed_loop(short_case)
    lib = fast.compile_chunk(cl).library
    if shutil.which("objdump"):
        asm = subprocess.run(["objdump", "-d", "--no-show-raw-insn", str(lib.so_path)], capture_output=True,
                             text=True, check=True).stdout
        fused = [ln for ln in asm.splitlines() if re.search(r"\s(vfn?m(add|sub)\w*|vfm(addsub|subadd)\w*)\s", ln)]
        assert not fused, fused[:3]
    c, v = run_closed_loop(cl, engine="c"), run_closed_loop(cl, engine="vm")
    for name in FIELDS:
        assert np.array_equal(getattr(c, name), getattr(v, name), equal_nan=True), name


@pytest.mark.gcc
@needs_gcc
def test_library_is_cached_and_reused(short_case, tmp_path):
    cl = build_closed_loop(short_case)
    first = fast.compile_chunk(cl, root=tmp_path)
    fast._loaded.clear()                      # a new process would start with nothing loaded
    second = fast.compile_chunk(cl, root=tmp_path)
    assert second.library.cache_hit and second.library.folder == first.library.folder
    # another seed is run-time data: same Function, same library
    other = build_closed_loop(short_case.replace(noise=short_case.noise.replace(seed=7)))
    assert fast.compile_chunk(other, root=tmp_path).library.folder == first.library.folder


@pytest.mark.gcc
@needs_gcc
@pytest.mark.parametrize("engine,via", [("c", "map"), ("c", "ctypes"), ("vm", "map")])
def test_batch_equals_single_runs(short_case, engine, via):
    """map(n, "thread") over scenarios gives each scenario's own run, early stops included."""
    scs = [lossy(short_case, s) for s in (2, 5, 6, 1)]    # no fault, faults at 119, 217, 250
    scs.insert(2, short_case.replace(limits=short_case.limits.replace(max_pos_err_m=0.3)))  # another Function
    batch = simulate_batch(scs, engine=engine, threads=2, via=via)
    assert [r.meta["engine"] for r in batch] == [engine] * len(scs)
    for sc, r in zip(scs, batch):
        assert_same(r, run_closed_loop(build_closed_loop(sc), engine="vm"))
    assert [len(r.t) for r in batch] == [250, 119, 250, 217, 250]
    assert [r.meta["fault"] is None for r in batch] == [True, False, True, False, False]


def test_best_engine_falls_back_to_vm_with_one_warning(monkeypatch):
    monkeypatch.delenv("UUVWB_ENGINE", raising=False)
    monkeypatch.setattr(fast, "_engine_checked", None)
    monkeypatch.setattr(codegen, "compiler_available", lambda: False)
    with pytest.warns(fast.CompilerFallbackWarning, match="CasADi VM"):
        assert fast.best_engine() == "vm"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert fast.best_engine() == "vm"         # once per process


def test_best_engine_prefers_c_and_honours_override(monkeypatch):
    monkeypatch.delenv("UUVWB_ENGINE", raising=False)
    monkeypatch.setattr(fast, "_engine_checked", None)
    monkeypatch.setattr(codegen, "compiler_available", lambda: True)
    assert fast.best_engine() == "c"
    monkeypatch.setenv("UUVWB_ENGINE", "vm")
    assert fast.best_engine() == "vm"


def test_unknown_engine_is_rejected(short_case):
    with pytest.raises(ValueError, match="engine"):
        run_closed_loop(build_closed_loop(short_case), engine="gpu")


def test_function_key_separates_what_is_compiled_from_run_time_data(short_case):
    """Scenarios with equal function_key share the batch's closed loop: their Functions must be
    identical; a compiled constant (a limit) must change the key."""
    from workbench.sim.simulate import function_key
    sc = short_case
    same = [sc.replace(noise=sc.noise.replace(seed=3, std=2e-3)), sc.replace(eta0=[0.0] * 6, duration_s=5.0),
            sc.replace(delay=sc.delay.replace(pattern="none")),
            sc.replace(reference=sc.reference.replace(delta=[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))]
    ref = build_closed_loop(sc).step.serialize()
    for other in same:
        assert function_key(other) == function_key(sc)
        assert build_closed_loop(other).step.serialize() == ref
    changed = sc.replace(limits=sc.limits.replace(max_pos_err_m=1.0))
    assert function_key(changed) != function_key(sc)
    assert build_closed_loop(changed).step.serialize() != ref


def test_chunk_forms_agree(short_case):
    """The chained chunk (default) and the mapaccum chunk are the same computation."""
    cl = build_closed_loop(lossy(short_case, 6))
    U, z0 = cl.inputs()[:, :200], cl.initial_state()
    a = fast.BufferedCall(fast.chunk_function(cl, 200, "chain"))(z0, U)
    a = [x.copy() for x in a]
    b = fast.BufferedCall(fast.chunk_function(cl, 200, "mapaccum"))(z0, U)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    with pytest.raises(ValueError, match="chunk form"):
        fast.chunk_function(cl, 10, "unrolled")
