"""Standalone C benchmark of one generated CasADi Function (default: the exported controller step).

The Function is generated with ``workbench.base.buildcache.generate_sources``; a small C ``main`` with
fixed-size static work arrays (no malloc anywhere: the generated code allocates nothing and the
harness uses only static storage) sets the inputs, calls the function ``calls`` times and prints
the median and spread of the nanoseconds per call over several repeats, plus a checksum that is
compared with the CasADi VM.

    python benchmarks/controller_step.py [--calls 200000] [--delay 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:
    sys.path.insert(0, str(HERE.parent))

from workbench.base import buildcache as codegen  # noqa: E402

MAIN_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "{name}.h"

#define SZ_ARG {sz_arg}
#define SZ_RES {sz_res}
#define SZ_IW {sz_iw}
#define SZ_W {sz_w}
#define CALLS {calls}L
#define REPEATS {repeats}

{inputs}
{outputs}
static const casadi_real* arg[SZ_ARG + 1];
static casadi_real* res[SZ_RES + 1];
static casadi_int iw[SZ_IW + 1];
static casadi_real w[SZ_W + 1];

static double now_ns(void) {{
  struct timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);  /* CPU time: robust to time-slicing on a shared machine */
  return 1e9 * (double)ts.tv_sec + (double)ts.tv_nsec;
}}

static int cmp(const void* a, const void* b) {{
  double x = *(const double*)a, y = *(const double*)b;
  return (x > y) - (x < y);
}}

int main(void) {{
  double t[REPEATS], sum = 0;
  long k;
  int r, i;
{bind}
  for (r = 0; r < REPEATS; ++r) {{
    double t0 = now_ns();
    for (k = 0; k < CALLS; ++k) {{
      if ({fname}(arg, res, iw, w, 0)) return 1;
    }}
    t[r] = (now_ns() - t0) / (double)CALLS;
  }}
{checksum}
  qsort(t, REPEATS, sizeof(double), cmp);
  printf("%.17g %.6f %.6f %.6f\n", sum, t[REPEATS / 2], t[0], t[REPEATS - 1]);
  return 0;
}}
"""


def _c_array(name: str, values: np.ndarray) -> str:
    vals = ", ".join(repr(float(v)) for v in values) or "0"
    return f"static casadi_real {name}[{max(values.size, 1)}] = {{{vals}}};"


def write_harness(f: ca.Function, inputs: list[np.ndarray], folder: Path, calls: int, repeats: int) -> Path:
    """Write ``<name>.c/.h`` for ``f`` and ``main.c`` calling it with ``inputs`` (dense, column-major)."""
    name = f"{f.name()}_bench"
    codegen.generate_sources([f], name, folder)
    ins, outs, bind, chk = [], [], [], []
    for i in range(f.n_in()):
        v = np.asarray(inputs[i], dtype=float).reshape(f.size_in(i), order="F").ravel(order="F")
        ins.append(_c_array(f"in{i}", v))
        bind.append(f"  arg[{i}] = in{i};")
    for i in range(f.n_out()):
        outs.append(f"static casadi_real out{i}[{max(f.nnz_out(i), 1)}];")
        bind.append(f"  res[{i}] = out{i};")
        chk.append(f"  for (i = 0; i < {f.nnz_out(i)}; ++i) sum += out{i}[i] * (1.0 + 1e-3 * i);")
    main = MAIN_C.format(name=name, fname=f.name(), sz_arg=f.sz_arg(), sz_res=f.sz_res(), sz_iw=f.sz_iw(),
                         sz_w=f.sz_w(), calls=calls, repeats=repeats, inputs="\n".join(ins),
                         outputs="\n".join(outs), bind="\n".join(bind), checksum="\n".join(chk))
    (folder / "main.c").write_text(main)
    return folder / "main.c"


def vm_checksum(f: ca.Function, inputs: list[np.ndarray]) -> float:
    res = f(*inputs)
    res = res if isinstance(res, (list, tuple)) else [res]
    s = 0.0
    for r in res:
        v = np.array(ca.DM(r)).ravel(order="F")  # dense column-major, matches the C output buffers
        s += float(np.sum(v * (1.0 + 1e-3 * np.arange(v.size))))
    return s


def compile_harness(folder: Path, function: str, flags: tuple[str, ...] | None = None) -> Path:
    """gcc on ``folder``'s ``main.c`` and ``<function>_bench.c`` (``write_harness``) with ``flags``
    (default ``buildcache.OPT_FLAGS``, without the shared-library ones); the executable."""
    cc = codegen.find_compiler()
    if cc is None:
        raise codegen.CompilerUnavailable("no C compiler")
    flags = harness_flags(flags)
    exe = folder / "bench"
    cmd = [cc, *codegen.STRICT_FLAGS, *flags, str(folder / "main.c"), str(folder / f"{function}_bench.c"), "-o",
           str(exe), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode:
        raise RuntimeError(f"harness build failed ({' '.join(cmd)}):\n{proc.stderr[-3000:]}")
    return exe


def harness_flags(flags: tuple[str, ...] | None = None) -> tuple[str, ...]:
    flags = tuple(codegen.OPT_FLAGS if flags is None else flags)
    return tuple(fl for fl in flags if fl not in ("-fPIC", "-fno-semantic-interposition"))


def run_harness(exe: Path, checksum_vm: float) -> dict:
    """One run of a harness: ns per call (median, min, max over its repeats), its checksum against
    ``checksum_vm``."""
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split()
    checksum, med, lo, hi = (float(v) for v in out)
    return {"ns_median": med, "ns_min": lo, "ns_max": hi, "checksum_c": checksum, "checksum_vm": checksum_vm,
            "matches_vm": bool(abs(checksum - checksum_vm) <= 1e-9 * max(1.0, abs(checksum_vm)))}


def callgrind_instructions(exe: Path) -> int:
    """Instructions of one run of ``exe`` under ``valgrind --tool=callgrind`` (its totals line)."""
    cg = exe.parent / "cg.out"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={cg}", str(exe)], check=True,
                   capture_output=True)
    summary = [ln for ln in cg.read_text().splitlines() if ln.startswith("summary:") or ln.startswith("totals:")]
    return int(summary[-1].split()[1])


def run_c_benchmark(f: ca.Function, inputs: list[np.ndarray], *, calls: int = 200_000, repeats: int = 7,
                    flags: tuple[str, ...] | None = None, folder: Path | None = None) -> dict:
    """Compile and run the standalone harness; ns per call (median, min, max) and the checksum check."""
    folder = Path(tempfile.mkdtemp(prefix="uuvwb-cbench-")) if folder is None else folder
    folder.mkdir(parents=True, exist_ok=True)
    main = write_harness(f, inputs, folder, calls, repeats)
    exe = compile_harness(folder, f.name(), flags)
    r = run_harness(exe, vm_checksum(f, inputs))
    src = (folder / f"{f.name()}_bench.c").read_text() + main.read_text()
    heap_free = not any(k in src for k in ("malloc(", "calloc(", "realloc("))
    return {"function": f.name(), "calls": calls, "repeats": repeats, "flags": list(harness_flags(flags)), **r,
            "sz_w": int(f.sz_w()), "sz_iw": int(f.sz_iw()), "heap_free": heap_free, "folder": str(folder)}


def controller_inputs_at(cl, n_target_age: int = 3, start: int = 150) -> tuple[ca.Function, list[np.ndarray], int]:
    """The controller_step Function of ``cl`` and its inputs at the first step >= ``start`` of a VM
    run whose sample age (predictor steps with d_a = 0) equals ``n_target_age``; checked against the
    tau the closed loop computed there."""
    ctrl = cl.controller
    lay, sl = cl.layout, cl.output_slices
    U = cl.inputs()
    z0 = cl.initial_state()
    Z, O = cl.step.mapaccum("cl_probe", U.shape[1])(z0, U)
    Z, O = np.array(Z), np.array(O)
    ages = O[sl["age"]][0]
    N_steps = O[sl["diag"]][4]
    cand = [n for n in range(start, U.shape[1]) if N_steps[n] == n_target_age and O[sl["new_sample"]][0][n] > 0]
    if not cand:
        cand = [n for n in range(start, U.shape[1]) if N_steps[n] == n_target_age]
    n = cand[0]
    z = z0 if n == 0 else Z[:, n - 1]
    P = {name: lay.get(z, name) for name, _ in lay.blocks}
    u = U[:, n]
    age = int(ages[n])
    ref_now = u[0:12]
    refs = np.hstack([ref_now[:, None], P["ref_hist"]])
    args = [np.array([[float(n)]]), O[sl["y"], n][:, None], np.array([[float(age)]]),
            np.array([[O[sl["new_sample"], n][0]]]), np.array([[float(n - age)]]), P["tau_hist"], P["xhat_hist"],
            P["nd_hist"], refs[:, age][:, None], u[12:24][:, None], u[24:36][:, None], P["U"], P["rho"],
            np.vstack([P["s"], P["y"], P["guard"]])]
    tau = np.array(ctrl(*args)[0]).ravel()
    if not np.allclose(tau, O[sl["tau"], n], rtol=0, atol=1e-12):
        raise AssertionError("controller inputs reconstructed from the closed loop do not reproduce its tau")
    return ctrl, args, n


def pre_guard_controller_step(cl) -> ca.Function:
    """The controller step as it was before its guards, the stuck check, the saturation and the
    safe command were added, rebuilt here from today's building blocks (the predictor (12)-(16),
    the stand-in gradient and gain update (50), the control law (28)-(40)) for the design of
    ``cl``: the arriving sample is used as it is (no range, age or stamp checks), the adaptation
    a short-circuit ``if_else`` on ``new`` and the history, no status, no gain check, no
    saturation.  Inputs (n, y, age, new, tau_hist, xhat_hist, nd_hist, ref_s, ref_a, ref_b, U,
    rho), outputs (tau, U_next, x_hat, nd, rho_next, diag): the interface of that step.  Measured
    (measured/residual) adaptation and the default predictor only."""
    from workbench.control.controller import (control_law_function, gain_update_function,
                                              measured_gradient_function, select_column)
    from workbench.control.predictor import predictor_function
    from workbench.model.vehicle import N_PHI
    design, k = cl.scenario.controller, cl.constants
    if design.adaptation not in ("measured", "residual") or design.predictor_U != "adaptive":
        raise ValueError("the pre-guard baseline covers the measured/residual adaptation with the adaptive predictor")
    L, d_a = k.L, k.d_a
    law = control_law_function(design, k)
    pred = predictor_function(k.M_lower, k.h, k.D_max)
    grad = measured_gradient_function(design, k, factor=True)
    upd1 = gain_update_function(design, k, rank_one=True)
    S = ca.MX.sym
    n, y, age, new = S("n"), S("y", 12), S("age"), S("new")
    Th, Xh, NDh = S("tau_hist", 6, L), S("xhat_hist", 12, L), S("nd_hist", 12, L)
    ref_s, ref_a, ref_b = S("ref_s", 12), S("ref_a", 12), S("ref_b", 12)
    U, rho = S("U", 6, N_PHI), S("rho", 6)
    N = age + d_a
    delay_fault = N > k.D_max
    j = age + d_a
    ok = new * (n - age - 1 - d_a >= 0) * (j <= L - 1)
    g, Phi, rho_m = grad(y, ref_s, select_column(Xh, j, L), select_column(NDh, j, L))
    U_cur = ca.if_else(ok, upd1(U, g, Phi, age + d_a), U, True)
    rho_next = ca.if_else(ok, rho_m, rho)
    x_hat = pred(y, Th[:, :k.D_max], N, U_cur)
    tau, _tau1, _tau2, dg, nu_d, nut_d = law(x_hat, ref_a, ref_b, U_cur, rho_next)
    diag = ca.vertcat(dg, N, delay_fault, ok)
    return ca.Function("controller_step_pre_guard", [n, y, age, new, Th, Xh, NDh, ref_s, ref_a, ref_b, U, rho],
                       [tau, U_cur, x_hat, ca.vertcat(nu_d, nut_d), rho_next, diag],
                       ["n", "y", "age", "new", "tau_hist", "xhat_hist", "nd_hist", "ref_s", "ref_a", "ref_b", "U", "rho"],
                       ["tau", "U_next", "x_hat", "nd", "rho_next", "diag"])


def pre_guard_inputs(f_guarded: ca.Function, args: list[np.ndarray], f_pre: ca.Function) -> list[np.ndarray]:
    """The pre-guard step's inputs at the sample of ``args`` (the guarded step's: the same
    values without t_s and the guard state), checked to give the same tau where the guarded step
    neither saturated nor faulted."""
    names = f_guarded.name_in()
    pre = [args[names.index(nm)] for nm in f_pre.name_in()]
    out = dict(zip(f_guarded.name_out(), f_guarded(*args)))
    if float(out["status"]) == 0 and np.allclose(np.array(out["tau"]), np.array(out["tau_law"]), rtol=0, atol=0):
        tau_pre = np.array(f_pre(*pre)[0]).ravel()
        if not np.array_equal(tau_pre, np.array(out["tau"]).ravel()):
            raise AssertionError("the pre-guard step does not reproduce the guarded step's tau at this sample")
    return pre


def callgrind_per_call(f: ca.Function, inputs: list[np.ndarray], folder: Path,
                       flags: tuple[str, ...] | None = None) -> float | None:
    """Instructions per call of ``f`` in the standalone harness under ``valgrind --tool=callgrind``
    (load-independent, unlike a time): two builds of 500 and 1500 calls, the difference over 1000
    calls (start-up and checksum cancel).  None without valgrind."""
    import shutil
    if shutil.which("valgrind") is None:
        return None
    counts = []
    for calls in (500, 1500):
        sub = folder / f"cg{calls}"
        sub.mkdir(parents=True, exist_ok=True)
        write_harness(f, inputs, sub, calls, 1)
        counts.append(callgrind_instructions(compile_harness(sub, f.name(), flags)))
    return (counts[1] - counts[0]) / 1000.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-case-study")
    ap.add_argument("--calls", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--delay", type=int, default=3, help="predictor steps d of the benchmarked sample")
    ap.add_argument("--flags", default=None, help="optimisation flags (default: workbench.base.buildcache.OPT_FLAGS)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    from workbench.sim.closed_loop import build_closed_loop
    from workbench.spec.scenario import load_scenario
    cl = build_closed_loop(load_scenario(a.scenario))
    f, args, n = controller_inputs_at(cl, a.delay)
    r = run_c_benchmark(f, args, calls=a.calls, repeats=a.repeats,
                        flags=tuple(a.flags.split()) if a.flags else None)
    r.update({"step": n, "d": a.delay})
    if a.json:
        print(json.dumps(r))
    else:
        print(f"{r['function']} at step {n} (d = {a.delay}): {r['ns_median']:.0f} ns/call median "
              f"[{r['ns_min']:.0f}, {r['ns_max']:.0f}] over {a.repeats} x {a.calls} calls, flags {' '.join(r['flags'])}; "
              f"static work {r['sz_w']} doubles, heap-free source: {r['heap_free']}; checksum matches VM: {r['matches_vm']}")
    return 0 if r["matches_vm"] else 1


if __name__ == "__main__":
    sys.exit(main())
