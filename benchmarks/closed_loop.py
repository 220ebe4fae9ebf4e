"""Closed-loop speed benchmark: the same simulation four ways, side by side.

    python benchmarks/closed_loop.py [--repeats 5] [--sweep 200] [--json] [--quick]

Rows, all measured in this one run on this machine (median and spread of >= 5 repeats):

  (a) numpy-loop   a plain per-step numpy implementation of the same plant, sensor link and
                   controller, written here (checked to give the same trajectory as the VM)
  (b) casadi-loop  a per-step Python loop over the CasADi closed-loop Function
  (c) vm           the chunk (the per-sample Function chained CHUNK times) in the CasADi VM
  (d) c            the same chunk code-generated, compiled and loaded (workbench.sim.native)

for one case-study run, and for a sweep of ``--sweep`` seeded scenarios with (c) and (d), serial
and with ``map(n, "thread")``.  Also: the FLOP count of the run (SX operations actually executed,
the predictor counted with the steps it really took), the scalar FLOP throughput of this machine
(a small C kernel compiled with the project flags), the lower bound FLOPs / throughput, compile
times (cold / cache hit), and the standalone C benchmark of the controller step
(benchmarks/controller_step.py).  ``--json`` prints one JSON object; ``--quick`` runs a tiny size
(CI: proves the script runs, numbers meaningless).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:
    sys.path.insert(0, str(HERE.parent))
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from workbench.base import buildcache as codegen  # noqa: E402
from workbench.sim import native as fast  # noqa: E402
from workbench.control.controller import DIAG_NAMES  # noqa: E402
from workbench.sim.closed_loop import ALIVE, ATTITUDE_FAULT, DELAY_FAULT, DIVERGED, build_closed_loop  # noqa: E402
from workbench.spec.scenario import load_scenario  # noqa: E402
from workbench.sim.simulate import CHUNK, run_closed_loop, simulate_batch  # noqa: E402
from workbench.model.vehicle import COS_THETA_MIN, restoring_matrices  # noqa: E402


# ====================================================================== (a) naive numpy baseline
class NumpyClosedLoop:
    """The closed loop of workbench/closed_loop.py re-written as plain per-step numpy code.

    Supports the configuration of the case study: default reading, ``measured`` or ``off``
    adaptation, ``normalized`` gain with optional leakage and projection, the vertex law (the
    default: a step of kappa to the vertex of the designed quadratic, the fallback (60)) or the root
    law (40) with root sign ``plus``, ``minus`` or ``none``, RK4 plant, ideal actuators, no current.
    Same state, same order of events, same fault codes.
    """

    def __init__(self, cl):
        sc, k = cl.scenario, cl.constants
        c = sc.controller
        root_ok = c.tau2_law == "vertex" or c.root_sign in ("plus", "minus", "none")
        if c.reading != "default" or c.adaptation not in ("measured", "off") or c.gain != "normalized" \
                or not root_ok or sc.plant.integrator not in ("rk4", "rk4-euler-angles") \
                or sc.actuators.model != "ideal" or sc.current.enabled:
            raise NotImplementedError("the numpy baseline covers the case-study configuration only")
        veh = sc.vehicle_params
        self.cl, self.sc, self.k, self.design = cl, sc, k, c
        self.h, self.d_a, self.D_max, self.L, self.Ls = k.h, k.d_a, k.D_max, k.L, cl.layout.Ls
        self.M = 0.5 * (veh.M + veh.M.T)
        self.Minv = np.linalg.inv(veh.M)
        self.D1, self.qd = veh.D1, np.asarray(veh.quadratic_damping)
        self.B1, self.B2 = restoring_matrices(veh)
        self.Kp, self.Kv, self.Ml = k.Kp, k.Kv, k.M_lower
        self.Mlinv = np.linalg.inv(k.M_lower)
        self.Kv_bar = self.Mlinv @ self.Kv
        self.MlMlT = self.Ml @ self.Ml.T
        self.U0 = k.U0
        # W: block weight w_b times the velocity scales of the entry (nu_j: 1/s_j^2; nu_i nu_j and
        # |nu_i| nu_j: 1/(s_i s_j)^2; restoring: 1)
        wb, sv = np.asarray(c.gain_weights, dtype=float), np.asarray(c.velocity_scale, dtype=float)
        self.W = np.empty(90)
        for b in range(15):
            for j in range(6):
                if b < 6 or 7 <= b < 13:
                    i = b if b < 6 else b - 7
                    sc_ = 1.0 / (sv[i] * sv[j]) ** 2
                elif b == 6:
                    sc_ = 1.0 / sv[j] ** 2
                else:
                    sc_ = 1.0
                self.W[6 * b + j] = wb[b] * sc_
        # tau_2 = M_lower x: the vertex law x = -kappa b/(2a) (root sign "none": kappa = 1, the
        # fallback (60) at every sample), or the root (40) x = -b/(2a) + sigma sqrt(disc/6)/(2a)
        self.vertex = c.tau2_law == "vertex" or c.root_sign == "none"
        self.kappa = c.tau2_step if c.tau2_law == "vertex" else 1.0
        self.sigma = 0.0 if self.vertex else (1.0 if c.root_sign == "plus" else -1.0)
        self.n_sub = sc.plant.n_sub
        self.quaternion = sc.plant.integrator == "rk4"
        self.lim = sc.limits

    # ---- vehicle (eqs. (1)-(2))
    @staticmethod
    def J(eta):
        phi, th, psi = eta[3], eta[4], eta[5]
        cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th), np.cos(psi), np.sin(psi)
        tt = np.tan(th)
        R = np.array([[cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st],
                      [sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf],
                      [-st, ct * sf, ct * cf]])
        T = np.array([[1, sf * tt, cf * tt], [0, cf, -sf], [0, sf / ct, cf / ct]])
        out = np.zeros((6, 6))
        out[:3, :3], out[3:, 3:] = R, T
        return out

    @staticmethod
    def J_inv(eta):
        phi, th, psi = eta[3], eta[4], eta[5]
        cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th), np.cos(psi), np.sin(psi)
        R = np.array([[cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st],
                      [sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf],
                      [-st, ct * sf, ct * cf]])
        Ti = np.array([[1, 0, -st], [0, cf, ct * sf], [0, -sf, ct * cf]])
        out = np.zeros((6, 6))
        out[:3, :3], out[3:, 3:] = R.T, Ti
        return out

    @staticmethod
    def skew(a):
        return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])

    @staticmethod
    def k_of(eta):
        """k = R^T e_3 from the Euler angles."""
        phi, th = eta[3], eta[4]
        return np.array([-np.sin(th), np.cos(th) * np.sin(phi), np.cos(th) * np.cos(phi)])

    @staticmethod
    def g_basis(eta):
        kk = NumpyClosedLoop.k_of(eta)
        return np.concatenate([kk, np.zeros(3)]), np.concatenate([np.zeros(3), kk])

    def p_k(self, kk, nu):
        """p = -C(nu) nu - D(nu) nu - g, with g from k = R^T e_3 (either attitude form)."""
        M = self.M
        a = M[:3, :3] @ nu[:3] + M[:3, 3:] @ nu[3:]
        b = M[3:, :3] @ nu[:3] + M[3:, 3:] @ nu[3:]
        C = np.zeros((6, 6))
        C[:3, 3:], C[3:, :3], C[3:, 3:] = -self.skew(a), -self.skew(a), -self.skew(b)
        D = self.D1 + np.diag(np.abs(nu) * self.qd)
        g = self.B1 @ np.concatenate([kk, np.zeros(3)]) + self.B2 @ np.concatenate([np.zeros(3), kk])
        return -C @ nu - D @ nu - g

    def p(self, eta, nu):
        return self.p_k(self.k_of(eta), nu)

    def f(self, x, tau):
        eta, nu = x[:6], x[6:]
        return np.concatenate([self.J(eta) @ nu, self.Minv @ (self.p(eta, nu) + tau)])

    # ---- the same kinematics with the attitude as a unit quaternion q = [w, x, y, z]
    @staticmethod
    def quat(phi, th, psi):
        cf, sf, ct, st = np.cos(phi / 2), np.sin(phi / 2), np.cos(th / 2), np.sin(th / 2)
        cp, sp = np.cos(psi / 2), np.sin(psi / 2)
        return np.array([cf * ct * cp + sf * st * sp, sf * ct * cp - cf * st * sp,
                         cf * st * cp + sf * ct * sp, cf * ct * sp - sf * st * cp])

    @staticmethod
    def R_quat(q):
        w, x, y, z = q
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])

    def f_quat(self, s, tau):
        q, nu = s[3:7], s[7:]
        R = self.R_quat(q)
        w, x, y, z = q
        p, r, t = nu[3:]
        qdot = 0.5 * np.array([-x * p - y * r - z * t, w * p + y * t - z * r, w * r + z * p - x * t,
                               w * t + x * r - y * p])
        return np.concatenate([R @ nu[:3], qdot, self.Minv @ (self.p_k(R[2], nu) + tau)])

    @staticmethod
    def unwrap(a, near):
        d = a - near
        return near + d - 2 * np.pi * np.floor(d / (2 * np.pi) + 0.5)

    def euler(self, q, near):
        w, x, y, z = q / np.linalg.norm(q)
        r31, r32, r33 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
        phi = np.arctan2(r32, r33)
        th = np.arctan2(-r31, np.sqrt(r32 * r32 + r33 * r33))
        psi = np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))
        return np.array([self.unwrap(phi, near[0]), th, self.unwrap(psi, near[2])])

    def plant(self, x, tau):
        dt = self.h / self.n_sub
        f = self.f_quat if self.quaternion else self.f
        s = np.concatenate([x[:3], self.quat(*x[3:6]), x[6:]]) if self.quaternion else x
        for _ in range(self.n_sub):
            k1 = f(s, tau)
            k2 = f(s + dt / 2 * k1, tau)
            k3 = f(s + dt / 2 * k2, tau)
            k4 = f(s + dt * k3, tau)
            s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if self.quaternion:
            return np.concatenate([s[:3], self.euler(s[3:7], x[3:6]), s[7:]])
        return s

    # ---- controller (eqs. (12)-(16), (22)-(24), (29), (37)-(40), (50), (60))
    def regressor(self, eta, nu):
        g1, g2 = self.g_basis(eta)
        cols = [nu[i] * nu for i in range(6)] + [nu] + [abs(nu[i]) * nu for i in range(6)] + [g1, g2]
        return np.concatenate(cols)

    def tracking(self, eta, nu, eta_r, eta_r_dot):
        eta_t = eta - eta_r
        w = self.J_inv(eta) @ (-eta_r_dot + self.Kp @ eta_t)
        return eta_t, w, nu + w

    def predictor_step(self, x, tau, U):
        eta, nu = x[:6], x[6:]
        nu1 = nu + self.h * (self.Mlinv @ (U @ self.regressor(eta, nu) + tau))
        eta1 = eta + self.h * (self.J(eta) @ nu)
        return np.concatenate([eta1, nu1])

    def gain_update(self, U, G, Phi, d, active):
        c = self.design
        if not active:
            return U
        gamma = min(c.gamma_max, c.gamma_c / (d + 1) ** 2)
        W = self.W   # the weighting of the normalised gain, entry by entry
        Un = U - gamma / (2 * self.h ** 2 * (1 + Phi @ (W * Phi))) * (self.MlMlT @ (G * W[None, :]))
        if c.leakage > 0:
            Un = Un - c.leakage * (Un - self.U0)
        if c.projection_radius > 0:
            R = c.projection_radius
            for i in range(15):
                sl = slice(6 * i, 6 * i + 6)
                Di = Un[:, sl] - self.U0[:, sl]
                Un[:, sl] = self.U0[:, sl] + Di * min(1.0, R / max(np.sqrt(np.sum(Di * Di)), 1e-300))
        return Un

    def control_law(self, xh, ref_a, ref_b, U):
        h = self.h
        eta, nu = xh[:6], xh[6:]
        eta_t, w, nu_t = self.tracking(eta, nu, ref_a[:6], ref_a[6:])
        eta1 = eta + h * (self.J(eta) @ nu)
        eta1_t, w1, _ = self.tracking(eta1, nu, ref_b[:6], ref_b[6:])
        r = U @ self.regressor(eta, nu)
        tau1 = -r - self.Kv @ nu_t - self.Ml @ (w1 - w) / h
        a = h ** 2
        b = 2 * h * ((np.eye(6) - h * self.Kv_bar) @ nu_t)
        e = (np.eye(6) - h * self.Kp) @ eta_t
        c = eta1_t @ eta1_t - e @ e
        disc = b @ b - 4 * a * c
        if self.vertex:
            fallback = False
            x = -self.kappa * b / (2 * a)
        else:
            fallback = disc < 0
            root = np.sqrt(max(disc, 0.0) / 6) / (2 * a)
            x = -b / (2 * a) + (0.0 if fallback else self.sigma * root)
        tau = tau1 + self.Ml @ x
        nu_d = nu + h * (self.Mlinv @ (r + tau))
        nut_d = nu_d + w1
        dQ = (eta1_t @ eta1_t + nut_d @ nut_d) - (eta_t @ eta_t + nu_t @ nu_t)
        return tau, np.array([disc, float(fallback), self.sigma, dQ]), nu_d, nut_d

    # ---- the loop
    def run(self, U_in: np.ndarray, z0: np.ndarray) -> np.ndarray:
        """Per-step outputs x (12 x steps) until the first fault (inclusive), like the engines."""
        lay = self.cl.layout
        P = {name: lay.get(z0, name).copy() for name, _ in lay.blocks}
        n, x, y, s = float(P["n"][0, 0]), P["x"][:, 0].copy(), P["y"][:, 0].copy(), float(P["s"][0, 0])
        # nd_hist and rho only feed rho (root sign "oppose-residual"), which this baseline does not cover
        Xh, Th, XHh, Rh = P["X_hist"], P["tau_hist"], P["xhat_hist"], P["ref_hist"]
        U = P["U"].copy()
        h, d_a, L, Ls, D_max = self.h, self.d_a, self.L, self.Ls, self.D_max
        xs = []
        for col in range(U_in.shape[1]):
            u = U_in[:, col]
            ref_now, ref_a, ref_b = u[0:12], u[12:24], u[24:36]
            d, noise, drop = int(u[36]), u[37:49], u[49]
            # sensor link
            cand = (x if d == 0 else Xh[:, d - 1]) if 0 <= d <= Ls else np.zeros(12)
            cand = cand + noise
            finite = bool(np.all(np.abs(cand) <= 1e6))     # the controller's Y_LIMIT
            new = drop < 0.5 and finite and n - d > s and 0 <= d and d + d_a <= D_max
            if new:
                y, s = cand, n - d
            age = int(n - s)
            ref_s = (ref_now if age == 0 else Rh[:, age - 1]) if age <= L else np.zeros(12)
            # controller: adaptation from the newest sample, predictor, control law
            N = age + d_a
            delay_fault = N > D_max
            if self.design.adaptation == "measured":
                j = age + d_a
                ok = new and n - age - 1 - d_a >= 0 and j <= L - 1
                xk = XHh[:, j] if j < L else np.zeros(12)
                Phi = self.regressor(xk[:6], xk[6:])
                _, _, e = self.tracking(y[:6], y[6:], ref_s[:6], ref_s[6:])
                G = -2 * h * np.outer(self.Mlinv.T @ e, Phi)
                U = self.gain_update(U, G, Phi, age + d_a, ok)
            xh = y.copy()
            for jj in range(D_max - 1, -1, -1):
                if jj < N:
                    xh = self.predictor_step(xh, Th[:, jj], U)
            tau = self.control_law(xh, ref_a, ref_b, U)[0]
            # plant with the actuator delay
            tau_applied = tau if d_a == 0 else Th[:, d_a - 1]
            x_next = self.plant(x, tau_applied)
            pos_err = np.linalg.norm(x[:3] - ref_now[:3])
            state_ok = bool(np.all(np.abs(x_next) < self.lim.max_state)) and pos_err < self.lim.max_pos_err_m
            att_ok = abs(np.cos(x_next[4])) > COS_THETA_MIN
            code = DELAY_FAULT if delay_fault else (DIVERGED if not state_ok else
                                                    (ATTITUDE_FAULT if not att_ok else ALIVE))
            xs.append(x.copy())
            if code != ALIVE:
                break
            Xh = np.hstack([x[:, None], Xh[:, :-1]])
            Th = np.hstack([tau[:, None], Th[:, :-1]])
            XHh = np.hstack([xh[:, None], XHh[:, :-1]])
            Rh = np.hstack([ref_now[:12, None], Rh[:, :-1]])
            x, n = x_next, n + 1
        return np.array(xs).T


# ====================================================================== FLOP count
_NOT_FLOPS = {ca.OP_CONST, ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_PARAMETER, ca.OP_ASSIGN}
_MX_FREE = {ca.OP_CONST, ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_PARAMETER, ca.OP_ASSIGN, ca.OP_GETNONZEROS,
            ca.OP_SETNONZEROS, ca.OP_ADDNONZEROS, ca.OP_HORZCAT, ca.OP_VERTCAT, ca.OP_DIAGCAT, ca.OP_RESHAPE,
            ca.OP_HORZSPLIT, ca.OP_VERTSPLIT, ca.OP_DIAGSPLIT, ca.OP_SUBREF, ca.OP_SUBASSIGN, ca.OP_TRANSPOSE,
            ca.OP_PROJECT, ca.OP_SPARSITY_CAST}


def _is_flop(op: int) -> bool:
    return op not in _NOT_FLOPS


def _is_sin(op: int) -> bool:
    return op == ca.OP_SIN


def _is_cos(op: int) -> bool:
    return op == ca.OP_COS


def sx_flops(f: ca.Function, pred=_is_flop) -> int:
    """Operations of an SX Function for which ``pred(op)`` holds (default: every unary/binary
    arithmetic op counts 1)."""
    return sum(1 for k in range(f.n_instructions()) if pred(f.instruction_id(k)))


def sx_sincos_calls(f: ca.Function) -> int:
    """libm calls for sin/cos of an SX Function: gcc merges sin x and cos x of one argument into
    one sincos call, and every angle here needs both, so max(#sin, #cos)."""
    return max(sx_flops(f, _is_sin), sx_flops(f, _is_cos))


def mx_flops(f: ca.Function, skip: frozenset[str] = frozenset(), sx_count=sx_flops) -> int:
    """Arithmetic operations of an MX Function, calls expanded (Switch branches and the
    Functions named in ``skip`` counted 0: the caller adds them with their real multiplicity).
    ``sx_count`` counts an SX Function (default: its FLOPs; MX-level ops count only then)."""
    if f.is_a("SXFunction"):
        return sx_count(f)
    if not f.is_a("MXFunction"):
        return 0
    total = 0
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op in _MX_FREE:
            continue
        e = f.instruction_MX(k)
        if op == ca.OP_CALL:
            g = e.which_function()
            if g.name() not in skip and g.class_name() != "Switch":
                total += mx_flops(g, skip, sx_count)
        elif sx_count is not sx_flops:
            continue
        elif op == ca.OP_MTIMES:
            a, b = e.dep(1), e.dep(2)
            total += 2 * a.size1() * a.size2() * b.size2()
        else:
            total += max(e.nnz(), 1)
    return total


def _switch_branches(step: ca.Function, inner: str) -> tuple[ca.Function | None, ca.Function | None]:
    """(taken, skipped): the branches of the Switch (``workbench.control.branches.call_if``) whose
    true branch is named ``inner``."""
    for g in step.find_functions():
        if g.class_name() == "Switch":
            branch = {h.name(): h for h in g.find_functions(1)}
            if inner in branch:
                other = [h for name, h in branch.items() if name != inner]
                return branch[inner], (other[0] if other else None)
    return None, None


def run_flops(cl, predictor_steps: np.ndarray, adapted: np.ndarray) -> dict:
    """FLOPs of a run: every closed-loop step, plus the predictor links each step executed, plus
    the adaptation's branch at each step (the gain update (50) and the gain check where it ran,
    the gain check alone where it did not).  Also the libm sincos calls, counted the same way."""
    step = cl.run_step if cl.run_step is not None else cl.step   # what the chunk runs
    funcs = {g.name(): g for g in step.find_functions()}
    n_links = float(np.sum(np.minimum(predictor_steps, cl.constants.D_max)))
    n_adapt = float(np.sum(adapted > 0))
    n_keep = float(predictor_steps.size) - n_adapt
    taken, skipped = _switch_branches(step, "gain_adaptation")
    out = {"predictor_links": n_links, "adaptations": n_adapt, "steps": int(predictor_steps.size),
           "sx_functions": {name: sx_flops(g) for name, g in funcs.items() if g.is_a("SXFunction")}}
    for key, count in (("", sx_flops), ("sincos_", sx_sincos_calls)):
        base = mx_flops(step, sx_count=count)
        link = count(funcs["predictor_step"])
        adapt = mx_flops(taken, sx_count=count) if taken is not None else 0
        keep = mx_flops(skipped, sx_count=count) if skipped is not None else 0
        out.update({f"{key}per_step_without_predictor": base, f"{key}predictor_link": link,
                    f"{key}adaptation": adapt, f"{key}no_adaptation": keep,
                    f"{key}total": base * predictor_steps.size + link * n_links + adapt * n_adapt + keep * n_keep})
    return out


SCALAR_KERNEL = r"""
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
int main(int argc, char **argv) {
  /* argv[1]: iterations per repeat.  Prints, best of 5 each:
     FLOP/s of 12 independent chains of one multiply and one add (scalar throughput);
     s per operation of ONE dependent multiply-add chain (latency of a dependent op);
     s per iteration of a dependent chain x = 0.5 + 0.3 sin x + 0.2 cos x (sincos, mul, add, mul, add);
     s per iteration of 4 independent such chains (sincos throughput) */
  volatile double seed = 1.0;
  double a[12], m = 0.999999, c = 1e-7, best = 1e30, lat = 1e30, trig = 1e30, trig4 = 1e30, sum = 0, x;
  double y0, y1, y2, y3;
  long i, n = argc > 1 ? atol(argv[1]) : 20000000L, nt = n / 20 + 1;
  int r, j;
  for (r = 0; r < 5; ++r) {
    double t0;
    for (j = 0; j < 12; ++j) a[j] = seed + j;
    t0 = now();
    for (i = 0; i < n; ++i) {
      a[0] = a[0] * m + c; a[1] = a[1] * m + c; a[2] = a[2] * m + c; a[3] = a[3] * m + c;
      a[4] = a[4] * m + c; a[5] = a[5] * m + c; a[6] = a[6] * m + c; a[7] = a[7] * m + c;
      a[8] = a[8] * m + c; a[9] = a[9] * m + c; a[10] = a[10] * m + c; a[11] = a[11] * m + c;
    }
    t0 = now() - t0;
    if (t0 < best) best = t0;
    for (j = 0; j < 12; ++j) sum += a[j];
    x = seed;
    t0 = now();
    for (i = 0; i < n; ++i) x = x * m + c;
    t0 = now() - t0;
    if (t0 / (2.0 * n) < lat) lat = t0 / (2.0 * n);
    sum += x;
    x = seed * 0.5;
    t0 = now();
    for (i = 0; i < nt; ++i) x = 0.5 + 0.3 * sin(x) + 0.2 * cos(x);
    t0 = now() - t0;
    if (t0 / nt < trig) trig = t0 / nt;
    sum += x;
    y0 = seed * 0.1; y1 = seed * 0.2; y2 = seed * 0.3; y3 = seed * 0.4;
    t0 = now();
    for (i = 0; i < nt; ++i) {
      y0 = 0.5 + 0.3 * sin(y0) + 0.2 * cos(y0); y1 = 0.5 + 0.3 * sin(y1) + 0.2 * cos(y1);
      y2 = 0.5 + 0.3 * sin(y2) + 0.2 * cos(y2); y3 = 0.5 + 0.3 * sin(y3) + 0.2 * cos(y3);
    }
    t0 = now() - t0;
    if (t0 / (4.0 * nt) < trig4) trig4 = t0 / (4.0 * nt);
    sum += y0 + y1 + y2 + y3;
  }
  printf("%.6e %.6e %.6e %.6e %.3f\n", 24.0 * n / best, lat, trig, trig4, sum);
  return 0;
}
"""


class ScalarKernel:
    """The scalar-rate kernel above, compiled once with the project flags minus vectorisation and
    FMA (``-fno-tree-vectorize -fno-tree-slp-vectorize -ffp-contract=off``), run on demand so
    its measurements can interleave with the timed runs (this machine is shared: its rate moves
    by up to 2x between minutes)."""

    def __init__(self, flags: tuple[str, ...]):
        cc = codegen.find_compiler()
        self.dir = Path(tempfile.mkdtemp(prefix="uuvwb-flops-"))
        _TEMP_DIRS.append(self.dir)
        (self.dir / "k.c").write_text(SCALAR_KERNEL)
        fl = [f for f in flags if f not in ("-fPIC", "-fno-semantic-interposition", "-ftree-vectorize")]
        subprocess.run([cc, *fl, "-fno-tree-vectorize", "-fno-tree-slp-vectorize", "-ffp-contract=off",
                        str(self.dir / "k.c"), "-o", str(self.dir / "k"), "-lm"], check=True, capture_output=True)

    def measure(self, iterations: int = 4_000_000) -> dict:
        """{"flops_per_s", "dep_op_s", "dep_sincos_s", "sincos_s"}: one run of the kernel (best of 5
        inside); sincos_s is the throughput cost of one sincos call (independent calls)."""
        out = subprocess.run([str(self.dir / "k"), str(iterations)], check=True, capture_output=True,
                             text=True).stdout.split()
        thr, lat, trig, trig4 = (float(v) for v in out[:4])
        # the trig chain is sincos + 2 dependent ops (mul, add); its sincos share is the rest.
        # An independent chain spends 4 flops besides its sincos.
        return {"flops_per_s": thr, "dep_op_s": lat, "dep_sincos_s": max(trig - 2 * lat, lat),
                "sincos_s": max(trig4 - 4.0 / thr, 1.0 / thr)}


# latency weights of the critical-path bound: arithmetic counts one dependent op, sin/cos one
# dependent sincos; cheaper ops (fabs, negation, comparisons, selects) count 0 -- every weight is
# at most the real latency, so the bound stays a lower bound
_ARITH = {ca.OP_ADD, ca.OP_SUB, ca.OP_MUL, ca.OP_DIV, ca.OP_SQ, ca.OP_SQRT, ca.OP_TWICE, ca.OP_FMIN,
          ca.OP_FMAX, ca.OP_INV, ca.OP_POW, ca.OP_CONSTPOW, ca.OP_EXP, ca.OP_LOG}
_TRIG = {ca.OP_SIN, ca.OP_COS, ca.OP_TAN}


def longest_paths(f: ca.Function, chain_in: int, chain_out: int, w_op: float, w_trig: float) -> np.ndarray:
    """L[i, j]: the longest weighted dependency path of the SX Function ``f`` from element j of
    input ``chain_in`` to element i of output ``chain_out`` (-inf without a path)."""
    n_in = f.nnz_in(chain_in)
    L = np.full((f.nnz_out(chain_out), n_in), -np.inf)
    for j in range(n_in):
        ready: dict[int, float] = {}
        for k in range(f.n_instructions()):
            op = f.instruction_id(k)
            if op == ca.OP_INPUT:
                i_in, nz = f.instruction_input(k)[0], f.instruction_input(k)[1]
                ready[f.instruction_output(k)[0]] = 0.0 if (i_in == chain_in and nz == j) else -np.inf
            elif op in (ca.OP_CONST, ca.OP_PARAMETER):
                ready[f.instruction_output(k)[0]] = -np.inf
            elif op == ca.OP_OUTPUT:
                o, nz = f.instruction_output(k)[0], f.instruction_output(k)[1]
                if o == chain_out:
                    L[nz, j] = ready[f.instruction_input(k)[0]]
            else:
                t = max(ready[i] for i in f.instruction_input(k) if i >= 0)
                ready[f.instruction_output(k)[0]] = t + (w_op if op in _ARITH else w_trig if op in _TRIG else 0.0)
    return L


def chain_critical_path(L: np.ndarray, repeats: int) -> float:
    """Longest path through ``repeats`` chained calls x <- f(x) (max-plus products of L)."""
    r = np.zeros(L.shape[1])
    for _ in range(repeats):
        r = np.max(L + r[None, :], axis=1)
    return float(np.max(r))


def plant_chain_bound(cl, steps: int, kern: dict) -> dict:
    """The critical-path lower bound of a run: the state x_{n+1} = plant(x_n, tau_n) is one chain
    of ``steps`` x n_sub RK4 sub-steps, whatever the controller does, so no schedule can finish
    before its longest dependency path (weighted by measured latencies) has been walked."""
    funcs = {g.name(): g for g in cl.run_step.find_functions()}
    sub = funcs.get("rk4_substep")
    if sub is None:
        return {"path_s": float("nan")}
    L = longest_paths(sub, 0, 0, kern["dep_op_s"], kern["dep_sincos_s"])
    n_sub = cl.scenario.plant.n_sub
    total = chain_critical_path(L, steps * n_sub)
    return {"path_s": total, "substeps": steps * n_sub, "per_substep_s": float(np.max(L))}


# ====================================================================== timing helpers
def timed(fn, repeats: int) -> tuple[list[float], object]:
    ts, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return ts, out


def row(name: str, case: str, ts: list[float], steps: int, note: str = "") -> dict:
    med = statistics.median(ts)
    return {"engine": name, "case": case, "median_s": med, "min_s": min(ts), "max_s": max(ts),
            "spread": (max(ts) - min(ts)) / med if med > 0 else 0.0, "repeats": len(ts),
            "us_per_step": med / steps * 1e6, "note": note}


def casadi_loop(cl, U, z0):
    """(b): the per-sample Function called once a step from Python (stops at a fault)."""
    dead = cl.layout.offsets["dead"][0]
    z, outs = z0, []
    for n in range(U.shape[1]):
        zn, o = cl.step(z, U[:, n])
        z = np.array(zn).ravel()
        outs.append(np.array(o).ravel())
        if z[dead] > 0:
            break
    return np.array(outs).T


def sweep_scenarios(sc, n: int):
    """``n`` Monte-Carlo cases of ``sc``: different seeds (noise, delay draws); same Function."""
    return [sc.replace(noise=sc.noise.replace(seed=sc.noise.seed + i)) for i in range(n)]


def main(argv: list[str] | None = None) -> int:
    keep = os.environ.get("UUVWB_CACHE")
    try:
        return _main(argv)
    finally:
        for d in _TEMP_DIRS:
            shutil.rmtree(d, ignore_errors=True)
        if keep is None:
            os.environ.pop("UUVWB_CACHE", None)
        else:
            os.environ["UUVWB_CACHE"] = keep


_TEMP_DIRS: list[Path] = []


def _parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description="closed-loop speed: numpy loop, CasADi loop, VM and generated C")
    ap.add_argument("--scenario", default="paper-case-study")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sweep", type=int, default=200, help="scenarios in the sweep")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--quick", action="store_true", help="tiny size for CI (numbers meaningless)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--cache", default=None, help="codegen cache root (default $UUVWB_CACHE or ~/.cache/uuvwb)")
    return ap.parse_args(argv)


def measure_compile_times(a: argparse.Namespace, steps: int, log) -> dict:
    """Compile times: cold (private empty cache) and a cache hit, in fresh processes.  Leaves
    UUVWB_CACHE pointing at the library just built, which the rest of the benchmark uses."""
    cold_root = Path(tempfile.mkdtemp(prefix="uuvwb-bench-cache-"))
    _TEMP_DIRS.append(cold_root)
    probe = ("import sys,time,json; sys.path.insert(0, %r);"
             "from workbench.spec.scenario import load_scenario; from workbench.sim.closed_loop import build_closed_loop;"
             "from workbench.sim import native as fast; t=time.perf_counter(); sc=load_scenario(%r)%s;"
             "c=fast.compile_chunk(build_closed_loop(sc), %d);"
             "print(json.dumps({'total_s': time.perf_counter()-t, 'hit': c.library.cache_hit,"
             "'generate_s': c.library.generate_s, 'compile_s': c.library.compile_s}))")
    code = probe % (str(HERE.parent), a.scenario, ".replace(duration_s=2.0)" if a.quick else "", min(CHUNK, steps))
    env = dict(os.environ, UUVWB_CACHE=str(cold_root))
    compile_times = {}
    for label in ("cold", "cached"):
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        compile_times[label] = json.loads(out.stdout.strip().splitlines()[-1])
        log(f"compile {label}: {compile_times[label]}")
    os.environ["UUVWB_CACHE"] = str(cold_root)
    return compile_times


def measure_single_run(cl, a: argparse.Namespace, case: str, log) -> dict:
    """One run: (a) numpy, (b) per-step CasADi loop, (c) VM and (d) C through the simulate machinery.

    The rows time the engine (meta wall_time_s: the chunk loop); the "+overhead" rows add building
    the inputs and the result object around it.  Blocks of (scalar kernel, 1 warm-up + 3 C runs,
    1 VM run): on this shared machine the speed of a core moves by up to 2x between seconds (a
    busy sibling hyper-thread), so the ratios are taken per block -- C against the kernel and the
    VM measured in the same few hundred ms -- and their median reported."""
    U, z0 = cl.inputs(), cl.initial_state()
    steps = U.shape[1]
    kernel = ScalarKernel(tuple(codegen.STRICT_FLAGS) + tuple(fast.OPT_FLAGS))
    kern_iters = 400_000 if a.quick else 4_000_000
    run_closed_loop(cl, engine="c")                       # load the library once
    ts_c, res_c = timed(lambda: run_closed_loop(cl, engine="c"), a.repeats)
    ts_vm, res_vm = timed(lambda: run_closed_loop(cl, engine="vm"), a.repeats)
    kern_runs, walls_c, walls_vm, blocks = [], [], [], []
    n_blocks = a.repeats if a.quick else max(a.repeats, 9)   # ~0.2 s a block: more of them, steadier medians
    for _ in range(n_blocks):
        kern_runs.append(kernel.measure(kern_iters))
        run_closed_loop(cl, engine="c")   # warm again: the kernel's process evicted caches
        wc = [run_closed_loop(cl, engine="c").meta["wall_time_s"] for _ in range(3)]
        wv = run_closed_loop(cl, engine="vm").meta["wall_time_s"]
        walls_c += wc
        walls_vm.append(wv)
        blocks.append({"c_s": statistics.median(wc), "vm_s": wv, **kern_runs[-1]})
    same_c_vm = max(float(np.max(np.abs(getattr(res_c, f) - getattr(res_vm, f))))
                    for f in ("x", "tau", "x_hat", "diag", "U_norm"))
    log(f"C vs VM max |diff| = {same_c_vm:.3g}")
    ts_b, _ = timed(lambda: casadi_loop(cl, U, z0), a.repeats)
    npl = NumpyClosedLoop(cl)
    ts_a, x_np = timed(lambda: npl.run(U, z0), a.repeats)
    m = min(x_np.shape[1], res_vm.x.shape[0])
    np_err = float(np.max(np.abs(x_np[:, :m].T - res_vm.x[:m]))) if m else float("inf")
    np_ok = x_np.shape[1] == res_vm.x.shape[0] and np_err < 1e-8
    log(f"numpy baseline vs VM: {x_np.shape[1]} vs {res_vm.x.shape[0]} samples, max |x diff| = {np_err:.3g}")
    rows = [row("numpy-loop", case, ts_a, steps, "(a) per-step numpy, same model and controller"),
            row("casadi-loop", case, ts_b, steps, "(b) per-step Python loop over closed_loop_step"),
            row("vm", case, walls_vm, steps, "(c) chained chunk in the CasADi VM"),
            row("c", case, walls_c, steps, "(d) generated-C chained chunk"),
            row("vm+overhead", case, ts_vm, steps, "(c) including input/result assembly"),
            row("c+overhead", case, ts_c, steps, "(d) including input/result assembly")]
    return {"rows": rows, "blocks": blocks, "kern_runs": kern_runs, "walls_c": walls_c, "res_vm": res_vm,
            "same_c_vm": same_c_vm, "np_ok": bool(np_ok), "np_err": np_err}


def measure_sweep(sc, a: argparse.Namespace, steps: int, log) -> tuple[list[dict], dict]:
    """The sweep: (c) and (d), serial and threaded.  Returns (rows, CPU/wall per variant)."""
    scs = sweep_scenarios(sc, a.sweep)
    sweep_case = f"sweep of {a.sweep} x {steps} steps"
    rows, cpu_ratio = [], {}
    variants = [("c", 1, "map"), ("c", a.threads, "map"), ("c", a.threads, "ctypes"), ("vm", 1, "map"),
                ("vm", a.threads, "map")]
    for eng, th, via in variants:
        reps = a.repeats if eng == "c" or a.quick else 3
        walls, util = [], []
        for _ in range(reps):
            c0, w0 = time.process_time(), time.perf_counter()
            rs = simulate_batch(scs, engine=eng, threads=th, via=via)
            util.append((time.process_time() - c0) / (time.perf_counter() - w0))
            walls.append(sum(r.meta["wall_time_s"] for r in rs))
        label = f"{eng}-sweep-{'serial' if th == 1 else f'{th}-threads'}" + ("-ctypes" if via == "ctypes" else "")
        cpu_ratio[label] = statistics.median(util)  # process CPU time / wall time of the whole call
        how = ("compiled chunk via ctypes from Python threads" if via == "ctypes" else
               "map(n, 'thread') over the chunk" if th > 1 else "map(n) over the chunk")
        rows.append(row(label, sweep_case, walls, steps * a.sweep, how))
        log(f"{label}: median {statistics.median(walls) * 1e3:.1f} ms")
    return rows, cpu_ratio


def measure_controller_step(a: argparse.Namespace, log=print) -> dict:
    """The standalone controller step in C (d = 3), and beside it, in the same run, the pre-guard
    step (benchmarks/controller_step.py ``pre_guard_controller_step``: the same predictor,
    adaptation and law without the guards, stuck check, saturation and safe command) at the same
    sample: rounds of (guarded, pre-guard) runs alternating, the ratio taken per round (the
    machine is shared), its median reported; and both steps' instructions per call (callgrind)."""
    from controller_step import (callgrind_per_call, controller_inputs_at, pre_guard_controller_step,
                                 pre_guard_inputs, run_c_benchmark)
    from historic_step import HistoricStep, HistoricStepUnavailable
    try:
        cl = build_closed_loop(load_scenario(a.scenario))
        f, args, n_at = controller_inputs_at(cl, 3)
        f_pre = pre_guard_controller_step(cl)
        args_pre = pre_guard_inputs(f, args, f_pre)
        calls, repeats = (20_000, 3) if a.quick else (200_000, 5)
        rounds = 1 if a.quick else 3
        # the step as it was before the guards: that commit's own code, compiled here with today's flags
        hdir = Path(tempfile.mkdtemp(prefix="uuvwb-historic-"))
        _TEMP_DIRS.append(hdir)
        try:
            if a.quick:       # --quick proves the script runs; the old tree's build adds ~15 s
                raise HistoricStepUnavailable("not built with --quick")
            hist = HistoricStep(hdir, scenario=a.scenario, delay=3, calls=calls, repeats=repeats)
        except (HistoricStepUnavailable, subprocess.CalledProcessError) as exc:
            hist = None
            log(f"historic step: unavailable ({str(exc).splitlines()[0]})")
        runs: dict[str, list[dict]] = {"guarded": [], "pre_guard": [], "historic": []}
        for r in range(rounds):
            for key, fn, ins in (("guarded", f, args), ("pre_guard", f_pre, args_pre)):
                cdir = Path(tempfile.mkdtemp(prefix="uuvwb-cbench-"))
                _TEMP_DIRS.append(cdir)
                runs[key].append(run_c_benchmark(fn, ins, calls=calls, repeats=repeats, folder=cdir))
            if hist is not None:
                runs["historic"].append(hist.time())
        cstep = dict(runs["guarded"][-1])
        cstep["ns_median"] = statistics.median(x["ns_median"] for x in runs["guarded"])
        cstep["ns_min"] = min(x["ns_min"] for x in runs["guarded"])
        cstep["ns_max"] = max(x["ns_max"] for x in runs["guarded"])
        cstep["matches_vm"] = all(x["matches_vm"] for x in runs["guarded"])
        cstep["step"] = n_at
        cstep["pre_guard_ns_median"] = statistics.median(x["ns_median"] for x in runs["pre_guard"])
        cstep["pre_guard_matches_vm"] = all(x["matches_vm"] for x in runs["pre_guard"])
        cstep["over_pre_guard"] = statistics.median(g["ns_median"] / p["ns_median"]
                                                    for g, p in zip(runs["guarded"], runs["pre_guard"]))
        if hist is not None:
            cstep["historic_commit"] = hist.info["commit"]
            cstep["historic_ns_median"] = statistics.median(x["ns_median"] for x in runs["historic"])
            cstep["historic_matches_vm"] = all(x["matches_vm"] for x in runs["historic"])
            cstep["over_historic"] = statistics.median(g["ns_median"] / p["ns_median"]
                                                       for g, p in zip(runs["guarded"], runs["historic"]))
        if not a.quick:
            cdir = Path(tempfile.mkdtemp(prefix="uuvwb-cgrind-"))
            _TEMP_DIRS.append(cdir)
            cstep["instructions"] = callgrind_per_call(f, args, cdir / "guarded")
            cstep["pre_guard_instructions"] = callgrind_per_call(f_pre, args_pre, cdir / "pre")
            if cstep["instructions"] and cstep["pre_guard_instructions"]:
                cstep["instructions_over_pre_guard"] = cstep["instructions"] / cstep["pre_guard_instructions"]
            if hist is not None:
                cstep["historic_instructions"] = hist.instructions()
                if cstep["instructions"] and cstep["historic_instructions"]:
                    cstep["instructions_over_historic"] = cstep["instructions"] / cstep["historic_instructions"]
        log(f"controller step: {cstep['ns_median']:.0f} ns, pre-guard {cstep['pre_guard_ns_median']:.0f} ns")
    except (RuntimeError, IndexError, ValueError, AssertionError, subprocess.CalledProcessError) as exc:
        cstep = {"error": str(exc), "ns_median": float("nan")}
    return cstep


def speed_ratios(rows: list[dict], run: dict, fl: dict, cl, chain_steps: int, threads: int) -> dict:
    """The ratios the benchmark reports, each from runs measured in this same sitting."""
    med = {r["engine"]: r["median_s"] for r in rows}
    blocks = run["blocks"]
    tl = "serial" if threads == 1 else f"{threads}-threads"
    return {
        "numpy_over_c": med["numpy-loop"] / med["c"],
        "casadi_loop_over_c": med["casadi-loop"] / med["c"],
        "vm_over_c": statistics.median(b["vm_s"] / b["c_s"] for b in blocks),
        "c_over_flop_bound": statistics.median(b["c_s"] * b["flops_per_s"] / fl["total"] for b in blocks),
        # the fastest C run against the bound at the fastest kernel rate: both "best of", which
        # other tenants of this machine can only make slower
        "c_best_over_flop_bound": min(run["walls_c"]) * max(b["flops_per_s"] for b in blocks) / fl["total"],
        "c_over_flop_bound_sincos_at_cost": statistics.median(
            b["c_s"] / ((fl["total"] - 2 * fl["sincos_total"]) / b["flops_per_s"] + fl["sincos_total"] * b["sincos_s"])
            for b in blocks),
        "c_over_critical_path_bound": statistics.median(b["c_s"] / plant_chain_bound(cl, chain_steps, b)["path_s"]
                                                        for b in blocks),
        "sweep_vm_thread_over_c": med[f"vm-sweep-{tl}"] / med[f"c-sweep-{tl}"],
        "sweep_thread_speedup": med["c-sweep-serial"] / med[f"c-sweep-{tl}"],
        "sweep_thread_speedup_ctypes": med["c-sweep-serial"] / med[f"c-sweep-{tl}-ctypes"],
        "sweep_vm_thread_speedup": med["vm-sweep-serial"] / med[f"vm-sweep-{tl}"],
        "sweep_vm_serial_over_c_serial": med["vm-sweep-serial"] / med["c-sweep-serial"],
    }


def print_summary(result: dict) -> None:
    """The human-readable table of a benchmark result."""
    rows, fl, kern, chain, cstep = (result[k] for k in ("rows", "flops", "kernel", "critical_path", "controller_step"))
    thr, bound, bound_trig = result["scalar_flops_per_s"], result["flop_bound_s"], result["flop_bound_sincos_at_cost_s"]
    compile_times = result["compile"]
    print(f"\n{'engine':22s} {'case':34s} {'median':>10s} {'min':>10s} {'max':>10s} {'spread':>7s} {'us/step':>9s}")
    for r in rows:
        print(f"{r['engine']:22s} {r['case']:34s} {r['median_s'] * 1e3:8.2f}ms {r['min_s'] * 1e3:8.2f}ms "
              f"{r['max_s'] * 1e3:8.2f}ms {r['spread'] * 100:6.0f}% {r['us_per_step']:9.2f}")
    print(f"\nFLOPs per run {fl['total'] / 1e6:.2f} M ({fl['per_step_without_predictor']} a step + "
          f"{fl['predictor_link']} per predictor link x {fl['predictor_links']:.0f} links + {fl['adaptation']} per "
          f"adaptation x {fl['adaptations']:.0f} + {fl['no_adaptation']} per step without one); scalar throughput {thr / 1e9:.2f} GFLOP/s -> bound "
          f"{bound * 1e3:.2f} ms")
    tr = [b["flops_per_s"] / 1e9 for b in result["blocks"]]
    print(f"  (kernel runs, one per block of C and VM runs: {min(tr):.2f}-{max(tr):.2f} GFLOP/s; dependent op "
          f"{kern['dep_op_s'] * 1e9:.2f} ns, sincos {kern['sincos_s'] * 1e9:.1f} ns a call, dependent "
          f"{kern['dep_sincos_s'] * 1e9:.1f} ns)")
    print(f"sincos calls per run {fl['sincos_total']:.0f} ({fl['sincos_per_step_without_predictor']} a step); with "
          f"each at its measured cost the bound is {bound_trig * 1e3:.2f} ms")
    print(f"critical path of the plant chain ({chain.get('substeps', 0)} RK4 sub-steps of "
          f"{chain.get('per_substep_s', float('nan')) * 1e9:.0f} ns): {chain['path_s'] * 1e3:.2f} ms")
    for k, v in result["ratios"].items():
        print(f"  {k:28s} {v:8.2f}")
    print(f"controller step (standalone C, d = 3): {cstep.get('ns_median', float('nan')):.0f} ns/call "
          f"[{cstep.get('ns_min', float('nan')):.0f}, {cstep.get('ns_max', float('nan')):.0f}], "
          f"matches VM: {cstep.get('matches_vm')}")
    nan = float("nan")
    print(f"  pre-guard step (same predictor, adaptation and law; no guards, saturation or safe command), same "
          f"sample, alternating rounds: {cstep.get('pre_guard_ns_median', nan):.0f} ns/call; guarded / pre-guard "
          f"{cstep.get('over_pre_guard', nan):.2f} (median of per-round ratios)")
    if "historic_ns_median" in cstep:
        print(f"  the step of {cstep['historic_commit']} (before the guards: that commit's code and defaults, today's "
              f"flags), same rounds: {cstep['historic_ns_median']:.0f} ns/call, matches its VM: "
              f"{cstep['historic_matches_vm']}; guarded / historic {cstep['over_historic']:.2f}")
    if cstep.get("instructions"):
        print(f"  instructions per call (callgrind): guarded {cstep['instructions']:.0f}, pre-guard "
              f"{cstep['pre_guard_instructions']:.0f}, ratio {cstep['instructions_over_pre_guard']:.2f}"
              + (f"; historic {cstep['historic_instructions']:.0f}, ratio {cstep['instructions_over_historic']:.2f}"
                 if cstep.get("instructions_over_historic") else ""))
    print(f"compile: cold {compile_times['cold']['total_s']:.2f} s (generate {compile_times['cold']['generate_s']:.2f} s, "
          f"gcc {compile_times['cold']['compile_s']:.2f} s), cache hit {compile_times['cached']['total_s']:.2f} s")
    print(f"numpy baseline matches the VM trajectory: {result['numpy_matches']} (max |x diff| "
          f"{result['numpy_max_abs_diff']:.2g}); C vs VM {result['c_vs_vm_max_abs_diff']:.2g}")
    print(f"machine: {result['cpu_count']} CPUs, load average {result['load_average'][0]:.2f} (other processes share "
          f"the cores); sweep CPU/wall: " + ", ".join(f"{k} {v:.2f}" for k, v in result["sweep_cpu_over_wall"].items()))


def _main(argv: list[str] | None = None) -> int:
    a = _parse_args(argv)
    if a.cache:
        os.environ["UUVWB_CACHE"] = a.cache
    log = (lambda *m: print(*m, file=sys.stderr, flush=True)) if a.json else (lambda *m: print(*m, flush=True))
    sc = load_scenario(a.scenario)
    if a.quick:
        sc = sc.replace(duration_s=2.0)
        a.repeats, a.sweep = max(2, min(a.repeats, 2)), min(a.sweep, 4)
    if not codegen.compiler_available():
        log("no C compiler: the generated-C rows cannot be measured")
        return 2
    cl = build_closed_loop(sc)
    steps = cl.inputs().shape[1]
    compile_times = measure_compile_times(a, steps, log)
    run = measure_single_run(cl, a, f"{sc.name}, {steps} steps", log)
    res_vm = run["res_vm"]
    # FLOP bound and critical-path bound (kernel runs interleaved with the C rows)
    fl = run_flops(cl, res_vm.diag[:, DIAG_NAMES.index("predictor_steps")], res_vm.diag[:, DIAG_NAMES.index("adapted")])
    kern = {k: statistics.median(r[k] for r in run["kern_runs"]) for k in run["kern_runs"][0]}
    thr = kern["flops_per_s"]
    # the same count with each libm sincos call at its measured throughput cost instead of the
    # 2 flops (sin, cos) the plain count gives it
    bound_trig = (fl["total"] - 2 * fl["sincos_total"]) / thr + fl["sincos_total"] * kern["sincos_s"]
    chain_steps = int(res_vm.x.shape[0]) - 1
    sweep_rows, cpu_ratio = measure_sweep(sc, a, steps, log)
    rows = run["rows"] + sweep_rows
    cstep = measure_controller_step(a, log)
    result = {
        "rows": rows, "ratios": speed_ratios(rows, run, fl, cl, chain_steps, a.threads),
        "controller_step_ns": cstep.get("ns_median"),
        "controller_step_over_pre_guard": cstep.get("over_pre_guard"),
        "controller_step_over_historic": cstep.get("over_historic"),
        "controller_step": cstep, "flops": fl, "scalar_flops_per_s": thr, "flop_bound_s": fl["total"] / thr,
        "flop_bound_sincos_at_cost_s": bound_trig,
        "kernel": kern, "blocks": run["blocks"], "critical_path": plant_chain_bound(cl, chain_steps, kern),
        "compile": compile_times, "load_average": os.getloadavg(), "sweep_cpu_over_wall": cpu_ratio,
        "numpy_matches": run["np_ok"], "numpy_max_abs_diff": run["np_err"],
        "c_vs_vm_max_abs_diff": run["same_c_vm"], "flags": list(fast.OPT_FLAGS), "threads": a.threads,
        "quick": a.quick, "scenario": sc.name, "steps": steps, "cpu_count": os.cpu_count(),
        "compiler": codegen.compiler_version(codegen.find_compiler()), "casadi": ca.__version__,
    }
    if a.json:
        print(json.dumps(result, default=float))
    else:
        print_summary(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
