"""Predictive stability analysis: the linearised one-sample closed loop against the simulated maps.

For each controller and sampling period h one closed loop is built (:func:`build_closed_loop`, the
very Function the simulation runs, in its ``run_step`` form without the freeze after a fault) and
one Jacobian Function ``dz_next/dz (z, u)`` of it; the delay d is data in ``u``, so every d of the
grid reuses the same Function.  For each (h, d):

1. the fixed point of the map under a hold reference and constant delay is found by Newton (with
   U = 0 it is offset from the reference: the predictor and the law do not know the net buoyancy
   W - B, so the vehicle rests where the proportional action balances it);
2. the Jacobian at the fixed point is restricted to the states that evolve: the step counters
   (n, s), the fault code and frozen parameters (U without adaptation) are pass-through states and
   are left out, and states whose row or column is exactly zero (unused history columns, the
   reference history) are removed, which leaves the non-zero spectrum unchanged;
3. the spectral radius rho, the margin 1 - rho and the dominant mode (which degree of freedom,
   and whether its eigenvector lives in the plant, the predictor histories or the adaptation) are
   reported, with U frozen and with U as states when the controller adapts.

What the numbers mean:

* ``spectral_radius`` / ``stable``: the root-free linearisation with U as states when the
  controller adapts.  With leakage sigma every entry of U that the gradient does not reach at the
  fixed point (the regressor has two non-zero entries at rest: the restoring-force columns) is a
  decoupled mode at exactly 1 - sigma, so rho >= 0.999 for the default law whatever the loop does:
  the margin 1 - rho is then the leakage, not a property of the loop.  ``spectral_radius_U_frozen``
  is the loop with U held at its fixed-point value (the plant, link and predictor modes); where
  the two differ by more than the 1 - sigma floor, the adaptation itself couples into the loop
  (e.g. default, h = 0.1 s, d = 8: 0.994 frozen, 1.021 with U).  Without leakage (paper-gain) the
  fixed points form a continuum along U: those modes sit at 1 and are counted as neutral.
* ``certified``: the sufficient sector (small-gain) test of the full law with its root, locally
  (:func:`sector_certificate`); ``jsr``: bounds on the joint spectral radius under the scenario's
  delay jitter (:func:`jsr_bounds`): ``lower`` necessary (closed walks of the delay graph: > 1
  proves that some jitter pattern destabilises the linearisation), ``upper`` sufficient (one
  quadratic Lyapunov function per delay-graph node by SDP, on an exact block reduction),
  ``certified`` = upper < 1 (every admissible jitter pattern contracts); ``stable_switched``:
  ``stable`` and the jitter's necessary condition (JSR lower bound < 1).
* Misses against simulation come from what a linearisation at rest cannot see: quadratic drag
  |nu_i| nu has zero slope at rest (sway, roll and yaw have no linear damping on the default
  vehicle), so a loop whose linearisation grows slowly can settle into a millimetre limit cycle
  that the sweep classes ``stable`` (rms error <= 0.1 m); and a manoeuvre moves the loop away
  from the hold point (:func:`ltv_profile`: the frozen-time rho along the run).

The linearised law is the default law with the tau_2 root of eq. (40) left out (``root_sign =
"none"``): the root sqrt(max(disc, 0)/6)/(2a), added equally to all six axes, is positively
homogeneous of degree one in the error and has no derivative at zero error.  It is handled as a
sector-bounded nonlinearity (:func:`root_sector_gain`, :func:`sector_certificate`).

See docs/verification.md and the chapter "Stability Analysis of Nonlinear Discrete-Time Adaptive
Control Systems with Large Dead-Times - Theory and a Case Study", Sections 7.1-7.3.
"""

from __future__ import annotations

import itertools
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

import casadi as ca
import numpy as np
import scipy.linalg

from workbench.base.records import Provenance, Record, record
from workbench.control.variants import apply_controller_variant
from workbench.sim.closed_loop import N_INPUT, ClosedLoop, build_closed_loop
from workbench.spec.specs import Scenario

DOF_NAMES = ("surge", "sway", "heave", "roll", "pitch", "yaw")
# where a block of the closed-loop state lives (StateLayout block -> part)
BLOCK_PART = {"x": "plant", "X_hist": "plant", "y": "plant", "tau_hist": "predictor", "xhat_hist": "predictor",
              "nd_hist": "predictor", "ref_hist": "predictor", "U": "adaptation", "rho": "adaptation"}
PASS_THROUGH = ("n", "s", "dead")
N0 = 100_000          # step index at which the loop is linearised (past every warm-up condition)
NEWTON_TOL = 1e-10    # max |z_next - z| at the fixed point (states in SI units)
ZERO_TOL = 1e-12      # relative size below which a Jacobian entry counts as a structural zero
NEUTRAL_TOL = 1e-9    # |lambda - 1| of an adaptation mode along a continuum of fixed points
U_ROW_CHUNKS = 6      # blocks of U_next rows differentiated apart (LoopJacobian.build)


# ------------------------------------------------------------------ the map and its Jacobian
def has_root(design) -> bool:
    """Whether the law's tau_2 carries the root term of eq. (40) (tau2_law = "root" with a sign):
    the vertex law (the default) is linear in nu~ and has no non-smooth part."""
    return getattr(design, "tau2_law", "root") == "root" and design.root_sign != "none"


def analysis_design(scenario: Scenario, controller: str, *, root: bool = False) -> Scenario:
    """``scenario`` with the controller variant applied and, unless ``root``, the tau_2 root term
    of eq. (40) left out (the fallback (60) law at every sample).  A law without the root (the
    vertex law) is analysed as it is."""
    sc = apply_controller_variant(scenario, controller)
    if not root and has_root(sc.controller):
        sc = sc.replace(controller=sc.controller.replace(root_sign="none"))
    return sc


@dataclass
class LoopJacobian:
    """The one-sample closed-loop map of one scenario (controller, h, D_max) and its Jacobian.

    ``jacobian(z, u)`` is ``ca.jacobian`` of the ``run_step`` Function's z_next with respect to z;
    the delay is the entry ``u[36]``, so one Function serves every d <= D_max."""

    loop: ClosedLoop
    jacobian: ca.Function
    build_time_s: float = 0.0
    _buffer: Any = field(default=None, repr=False)
    sector: dict[str, Any] | None = None       # root_sector_gain of this design (computed once)
    root_sign: str = "plus"                    # the analysed law's root sign before it was left out

    @classmethod
    def build(cls, scenario: Scenario) -> "LoopJacobian":
        """The Jacobian is built in pieces, which gives the same matrix as one ``ca.jacobian`` of
        z_next (to round-off) at a fraction of the build time:

        * with adaptation, the 540 rows of U_next (structurally dense: the gradient reads almost
          every state) are differentiated in U_ROW_CHUNKS blocks of rows, each by the column blocks
          (before U, U, after U), the other rows in one piece: CasADi's colouring of one 1.5k x 1.5k
          pattern with a dense 540-row block costs ~4x more than that of the blocks (6 s against
          1.3-1.8 s for the default law at h = 0.1 s, D_max = 17; the same matrix to the last bit);
        * without adaptation, U is a frozen parameter (its rows are unit rows, the analysis leaves
          it out as pass-through): its columns are not differentiated and stay zero, which cuts
          the build ~10x and each evaluation ~9x (fixed U = 0: 7 s to 0.7 s, 0.48 s to 0.055 s)."""
        t0 = time.perf_counter()
        cl = build_closed_loop(scenario)
        lay = cl.layout
        ua, ub = lay.offsets["U"][:2]
        frozen_U = scenario.controller.adaptation == "off"
        # z as three symbols (before U, U, after U), so the columns of U can be left out
        z1, zU, z2 = ca.MX.sym("z1", ua), ca.MX.sym("zU", ub - ua), ca.MX.sym("z2", lay.size - ub)
        z, u = ca.vertcat(z1, zU, z2), ca.MX.sym("u", N_INPUT)
        # inlined: the derivative follows only the graph of z_next (the outputs' square roots,
        # |position error| and |U_i|_F, have no derivative at zero and would give 0 * inf = NaN
        # in a reverse sweep through the call node)
        zn = cl.run_step.call([z, u], True, False)[0]
        if frozen_U:
            J = ca.horzcat(ca.jacobian(zn, z1), ca.MX(lay.size, ub - ua), ca.jacobian(zn, z2))
        else:
            n = U_ROW_CHUNKS
            cuts = [0, ua] + [ua + (ub - ua) * k // n for k in range(1, n)] + [ub, lay.size]
            rows = []
            for a, b in zip(cuts[:-1], cuts[1:]):
                if b <= a:
                    continue
                if ua <= a < ub:     # a block of U_next rows: by column blocks too
                    rows.append(ca.horzcat(*[ca.jacobian(zn[a:b], v) for v in (z1, zU, z2)]))
                else:
                    rows.append(ca.jacobian(zn[a:b], z))
            J = ca.vertcat(*rows)
        jac = ca.Function("closed_loop_jacobian", [z, u], [J], ["z", "u"], ["dz_next_dz"])
        return cls(loop=cl, jacobian=jac, build_time_s=time.perf_counter() - t0)

    @property
    def layout(self):
        return self.loop.layout

    def step(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.asarray(self.loop.run_step(z, u)[0]).ravel()

    def jac(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The dense Jacobian at (z, u) (evaluated into a numpy buffer: DM.full() of a 1.5k x 1.5k
        result costs ~0.5 s, this ~0.1 s)."""
        if self._buffer is None:
            sp = self.jacobian.sparsity_out(0)
            rows, cols = sp.get_triplet()
            buf, trigger = self.jacobian.buffer()
            self._buffer = (buf, trigger, np.asarray(rows), np.asarray(cols), np.zeros(sp.nnz()), sp.shape)
        buf, trigger, rows, cols, nz, shape = self._buffer
        zc, uc = np.ascontiguousarray(z, dtype=float), np.ascontiguousarray(u, dtype=float)
        buf.set_arg(0, memoryview(zc))
        buf.set_arg(1, memoryview(uc))
        buf.set_res(0, memoryview(nz))
        trigger()
        A = np.zeros(shape)
        A[rows, cols] = nz
        return A


def hold_input(scenario: Scenario, d: int) -> np.ndarray:
    """The per-step input u of a hold at the reference start point with constant sensor delay d,
    no noise, no drop."""
    ref = np.concatenate([np.asarray(scenario.reference.start, dtype=float), np.zeros(6)])
    return np.concatenate([ref, ref, ref, [float(d)], np.zeros(12), [0.0]])


def block_indices(layout, names: Iterable[str]) -> np.ndarray:
    off = layout.offsets
    return np.concatenate([np.arange(off[n][0], off[n][1]) for n in names]) if names else np.zeros(0, int)


def initial_guess(lj: LoopJacobian, d: int, x_rest: np.ndarray | None = None) -> np.ndarray:
    """z at rest at the reference (or at x_rest): every history holds that state, zero inputs,
    U = U_0, step counters at N0 with the newest sample one step old."""
    lay = lj.layout
    sc = lj.loop.scenario
    x = np.concatenate([sc.reference.start, np.zeros(6)]) if x_rest is None else np.asarray(x_rest, float)
    ref = np.concatenate([sc.reference.start, np.zeros(6)])
    L = lay.L
    parts = {"n": [[N0]], "x": x[:, None], "X_hist": np.tile(x[:, None], (1, lay.Ls)), "y": x[:, None],
             "s": [[N0 - 1 - d]], "tau_hist": np.zeros((6, L)), "xhat_hist": np.tile(x[:, None], (1, L)),
             "nd_hist": np.zeros((12, L)), "ref_hist": np.tile(ref[:, None], (1, L)),
             "U": lj.loop.constants.U0, "rho": np.zeros((6, 1)), "dead": [[0]],
             "guard": np.zeros(dict(lay.blocks)["guard"])}   # tau_last, hold, event counters
    return np.concatenate([np.asarray(parts[n], dtype=float).ravel(order="F") for n, _ in lay.blocks])


def _reset_counters(lay, z: np.ndarray, d: int) -> np.ndarray:
    off = lay.offsets
    z[off["n"][0]] = N0
    z[off["s"][0]] = N0 - 1 - d
    z[off["dead"][0]] = 0
    return z


def core_states(A: np.ndarray, candidates: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split the candidate states of the Jacobian A into (core, decoupled, pass_through).

    Repeatedly, a state whose row or column (within the remaining set) has no off-diagonal entry
    is taken out: expanding det(lambda I - A) along that row or column leaves (lambda - A_ii)
    times the determinant of the rest, so it contributes the eigenvalue A_ii alone.  A state whose
    row is exactly the unit row (z_next,i = z_i: a frozen parameter, e.g. U without adaptation or
    the stored residual when nothing measures it) is pass-through and is left out of the spectrum;
    the others (e.g. an adaptive entry of U that the gradient does not reach, decaying as 1 - sigma
    under leakage) are ``decoupled``: their eigenvalue is A_ii.  Unused history columns and the
    reference history (zero rows or columns) come out as decoupled with eigenvalue 0."""
    cand = np.asarray(candidates, dtype=int)
    S = A[np.ix_(cand, cand)]
    # entries below ZERO_TOL x the largest count as zero: round-off of terms that vanish at the fixed
    # point (e.g. the gradient factor, ~1e-13 there) must not couple the states they multiply
    B = np.abs(S) > ZERO_TOL * max(1.0, float(np.max(np.abs(S))) if S.size else 1.0)
    np.fill_diagonal(B, False)
    rowcnt, colcnt = B.sum(axis=1), B.sum(axis=0)
    alive = np.ones(cand.size, dtype=bool)
    queue = list(np.nonzero((rowcnt == 0) | (colcnt == 0))[0])
    decoupled, passing = [], []
    while queue:
        i = queue.pop()
        if not alive[i]:
            continue
        alive[i] = False
        if rowcnt[i] == 0 and S[i, i] == 1.0:
            passing.append(cand[i])
        else:
            decoupled.append(cand[i])
        for j in np.nonzero(B[i] & alive)[0]:       # i no longer feeds j
            colcnt[j] -= 1
            if colcnt[j] == 0:
                queue.append(j)
        for j in np.nonzero(B[:, i] & alive)[0]:    # j no longer reads i
            rowcnt[j] -= 1
            if rowcnt[j] == 0:
                queue.append(j)
    return cand[alive], np.asarray(sorted(decoupled), dtype=int), np.asarray(sorted(passing), dtype=int)


@dataclass
class FixedPoint:
    z: np.ndarray
    u: np.ndarray
    A: np.ndarray               # full Jacobian at z
    free: np.ndarray            # states that are not pass-through (counters, fault code, frozen U)
    core: np.ndarray            # coupled states (see core_states)
    decoupled: np.ndarray       # states that contribute their diagonal entry as an eigenvalue
    passing: np.ndarray         # pass-through states found from the Jacobian (unit rows)
    iterations: int
    residual: float
    jacobian_evals: int


def fixed_point(lj: LoopJacobian, d: int, *, adapt_U: bool | None = None, tol: float = NEWTON_TOL,
                max_iter: int = 40) -> FixedPoint:
    """Newton's method for z* = F(z*) of the one-sample map under a hold reference with constant
    delay d (counters held at n = N0, s = N0 - 1 - d: a new sample every step).

    ``adapt_U``: U is a state (default: when the controller adapts); otherwise U is a frozen
    parameter and stays at U_0.  The Newton matrix is reused while the residual falls by 10x a
    step (chord iterations cost one evaluation of the map, ~0.5 ms, a Jacobian ~0.3 s); singular
    directions (U without leakage: a continuum of fixed points) are handled by least squares."""
    lay = lj.layout
    design = lj.loop.scenario.controller
    if adapt_U is None:
        adapt_U = design.adaptation != "off"
    u = hold_input(lj.loop.scenario, d)
    z = _reset_counters(lay, initial_guess(lj, d), d)
    fixed = list(PASS_THROUGH) + ([] if adapt_U else ["U"])
    free = np.setdiff1d(np.arange(lay.size), block_indices(lay, fixed))
    A = lj.jac(z, u)
    evals = 1
    core, dec, passing = core_states(A, free)
    # Newton on the coupled states and the decoupled ones that act on others; the rest (constant
    # images, unused history columns) are filled by a few passes of the map that leave those fixed
    if dec.size:
        acts = dec[(A[np.ix_(core, dec)] != 0).any(axis=0)]
    else:
        acts = dec
    newton = np.union1d(core, acts)
    rest = np.setdiff1d(np.setdiff1d(free, passing), newton)

    def settle(z):
        for _ in range(lay.L + lay.Ls + 2):
            zn = lj.step(z, u)
            if np.array_equal(zn[rest], z[rest]):
                break
            z[rest] = zn[rest]
        return z

    z = settle(z)
    I = np.eye(newton.size)

    def newton_solver(A):
        Mx = A[np.ix_(newton, newton)] - I
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                lu = scipy.linalg.lu_factor(Mx, check_finite=False)
            except (ValueError, np.linalg.LinAlgError):
                lu = None

        def solve(r):
            if lu is not None:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    step = scipy.linalg.lu_solve(lu, r, check_finite=False)
                if np.all(np.isfinite(step)) and np.max(np.abs(step)) < 1e6:
                    return step
            # singular (a continuum of fixed points, e.g. U without leakage): minimum-norm step
            return np.linalg.lstsq(Mx, r, rcond=1e-10)[0]
        return solve

    solve = newton_solver(A)
    res_prev, it, res = np.inf, 0, np.inf
    for it in range(1, max_iter + 1):
        zn = lj.step(z, u)
        r = zn[newton] - z[newton]
        res = float(np.max(np.abs(r))) if r.size else 0.0
        if not np.isfinite(res) or res <= tol:
            break
        if res > 0.1 * res_prev:     # slow chord step: refresh the Newton matrix
            A = lj.jac(z, u)
            evals += 1
            solve = newton_solver(A)
        z[newton] = z[newton] - solve(r)
        z = _reset_counters(lay, z, d)
        res_prev = res
    z = settle(z)
    A = lj.jac(z, u)
    evals += 1
    core, dec, passing = core_states(A, free)
    return FixedPoint(z=z, u=u, A=A, free=free, core=core, decoupled=dec, passing=passing, iterations=it,
                      residual=res, jacobian_evals=evals)


# ------------------------------------------------------------------ spectra and modes
def state_labels(layout) -> list[tuple[str, str, str]]:
    """(block, part, degree of freedom) for every entry of z."""
    out = []
    for name, (a, b) in layout.blocks:
        part = BLOCK_PART.get(name, "counter")
        for j in range(a * b):
            row = j % a
            if name == "U" or a == 6:
                dof = DOF_NAMES[row]
            elif a == 12:
                dof = DOF_NAMES[row % 6]
            else:
                dof = "-"
            out.append((name, part, dof))
    return out


def _where_mode_lives(vec: np.ndarray, idx: np.ndarray, labels: list[tuple[str, str, str]]) -> dict[str, Any]:
    """The DOF, part (plant / predictor / adaptation) and state block holding most of the energy
    |v_i|^2 of the eigenvector ``vec`` (entries on the states ``idx``)."""
    v = np.abs(vec) ** 2
    v = v / v.sum()
    share: dict[str, float] = {}
    dofs: dict[str, float] = {}
    blocks: dict[str, float] = {}
    for wgt, i in zip(v, idx):
        b, p, dof = labels[i]
        share[p] = share.get(p, 0.0) + wgt
        blocks[b] = blocks.get(b, 0.0) + wgt
        if dof != "-":
            dofs[dof] = dofs.get(dof, 0.0) + wgt
    part = max(share, key=share.get)
    return {"dof": max(dofs, key=dofs.get) if dofs else None, "part": part, "part_share": float(share[part]),
            "block": max(blocks, key=blocks.get)}


def dominant_mode(A: np.ndarray, idx: np.ndarray, labels: list[tuple[str, str, str]]) -> dict[str, Any]:
    """Spectral radius of A restricted to ``idx`` and where the dominant eigenvector lives."""
    if idx.size == 0:
        return {"spectral_radius": 0.0, "eigenvalue": [0.0, 0.0], "dof": None, "part": None, "block": None,
                "part_share": None, "states": 0}
    Ar = A[np.ix_(idx, idx)]
    w, V = np.linalg.eig(Ar)
    k = int(np.argmax(np.abs(w)))
    where = _where_mode_lives(V[:, k], idx, labels)
    return {"spectral_radius": float(np.abs(w[k])), "eigenvalue": [float(w[k].real), float(abs(w[k].imag))],
            **where, "states": int(idx.size)}


def stable_prefix(flags: dict[Any, bool]) -> Any:
    """The largest key with every key <= it stable (None when the smallest is not)."""
    last = None
    for key in sorted(flags):
        if not flags[key]:
            break
        last = key
    return last


def spectrum(A: np.ndarray, core: np.ndarray, decoupled: np.ndarray, labels: list[tuple[str, str, str]],
             exclude_blocks: tuple[str, ...] = ()) -> dict[str, Any]:
    """Spectral radius over the core (restricted to the states outside ``exclude_blocks``) and the
    decoupled diagonal entries, with the dominant mode.  Eigenvalues within NEUTRAL_TOL of 1 whose
    eigenvector lies in the adaptation are neutral (a continuum of fixed points: U without
    leakage) and are counted, not scored."""
    idx = np.asarray([i for i in core if labels[i][0] not in exclude_blocks], dtype=int)
    dec = np.asarray([i for i in decoupled if labels[i][0] not in exclude_blocks], dtype=int)
    out = {"states": int(idx.size), "neutral_modes": 0}
    w = np.zeros(0, complex)
    V = np.zeros((idx.size, 0), complex)
    if idx.size:
        w, V = np.linalg.eig(A[np.ix_(idx, idx)])
    part_of = np.array([labels[i][1] for i in idx])
    neutral = np.zeros(w.size, bool)
    for k in np.nonzero(np.abs(w - 1) < NEUTRAL_TOL)[0]:
        v = np.abs(V[:, k]) ** 2
        neutral[k] = v[part_of == "adaptation"].sum() > 0.5 * v.sum()
    out["neutral_modes"] = int(neutral.sum())
    dd = np.abs(A[dec, dec]) if dec.size else np.zeros(0)
    dec_neutral = np.abs(dd - 1) < NEUTRAL_TOL
    out["neutral_modes"] += int(dec_neutral.sum())
    dd = np.where(dec_neutral, 0.0, dd)
    mods = np.where(neutral, 0.0, np.abs(w))
    rho_core = float(mods.max()) if mods.size else 0.0
    rho_dec = float(dd.max()) if dd.size else 0.0
    if rho_dec > rho_core:
        j = dec[int(np.argmax(dd))]
        b, p, dof = labels[j]
        out.update(spectral_radius=rho_dec, eigenvalue=[float(A[j, j]), 0.0], dof=None if dof == "-" else dof,
                   part=p, block=b, part_share=1.0, decoupled=True)
        return out
    if not mods.size:
        out.update(spectral_radius=0.0, eigenvalue=[0.0, 0.0], dof=None, part=None, block=None, part_share=None,
                   decoupled=False)
        return out
    k = int(np.argmax(mods))
    where = _where_mode_lives(V[:, k], idx, labels)
    out.update(spectral_radius=float(mods[k]), eigenvalue=[float(w[k].real), float(abs(w[k].imag))],
               **where, decoupled=False)
    return out


def analyse_cell(lj: LoopJacobian, d: int, controller: str, labels: list | None = None, *,
                 certify: bool = False, jsr_length: int = 0, jsr_sdp: str = "auto",
                 jsr_sdp_max_states: int = 32, jsr_sdp_time_s: float = 60.0) -> dict[str, Any]:
    """One (h, d) cell: fixed point, spectral radius of the linearisation (U as states and U
    frozen when the controller adapts), dominant mode, fixed-point offset."""
    t0 = time.perf_counter()
    labels = state_labels(lj.layout) if labels is None else labels
    sc = lj.loop.scenario
    adapts = sc.controller.adaptation != "off"
    fp = fixed_point(lj, d)
    full = spectrum(fp.A, fp.core, fp.decoupled, labels)
    frozen = spectrum(fp.A, fp.core, fp.decoupled, labels, exclude_blocks=("U",)) if adapts else full
    rho = full["spectral_radius"]
    x = lj.layout.get(fp.z, "x").ravel()
    ref = np.asarray(sc.reference.start, dtype=float)
    cell = {"controller": controller, "h": float(sc.controller.h), "d": int(d), "T_d": float(sc.controller.h * d),
            "spectral_radius": rho, "margin": 1.0 - rho, "stable": bool(rho < 1.0), "certified": None,
            "spectral_radius_U_frozen": frozen["spectral_radius"],
            "spectral_radius_U_states": full["spectral_radius"] if adapts else None,
            "adapts": adapts, "dominant": {k: full[k] for k in ("eigenvalue", "dof", "part", "block", "part_share",
                                                                  "decoupled")},
            "dominant_U_frozen": {k: frozen[k] for k in ("eigenvalue", "dof", "part", "block")},
            "states": full["states"], "neutral_modes": full["neutral_modes"],
            "fixed_point": {"position_offset_m": float(np.linalg.norm(x[:3] - ref[:3])),
                            "attitude_offset_rad": float(np.linalg.norm(x[3:6] - ref[3:6])),
                            "iterations": fp.iterations, "residual": fp.residual,
                            "jacobian_evaluations": fp.jacobian_evals,
                            "U_norm": float(np.linalg.norm(lj.layout.get(fp.z, "U")))},
            "wall_time_s": 0.0}
    cell["law"] = ("vertex" if getattr(sc.controller, "tau2_law", "root") == "vertex" else "root")
    root_law = cell["law"] == "root" and lj.root_sign != "none"
    if certify and root_law:
        cell.update(certificate_for_cell(lj, fp, full))
    elif certify:
        cell["certificate"] = {"certified": None, "reason": "the law has no root term (vertex law): the "
                               "linearisation is the law's own, rho < 1 is local asymptotic stability"}
    amp = min(int(sc.delay.amplitude), int(d)) if sc.delay.pattern != "none" else 0
    if jsr_length and amp > 0:
        mats, _ = switched_modes(lj, fp, int(d), amp)
        cell["jsr"] = jsr_bounds(mats, int(d), amp, int(jsr_length), sdp=jsr_sdp, sdp_max_states=jsr_sdp_max_states,
                                 sdp_time_s=jsr_sdp_time_s)
        cell["jsr"]["amplitude"] = amp
    else:
        cell["jsr"] = None
    # constant-delay verdict and the jitter's necessary condition together
    cell["stable_switched"] = bool(cell["stable"] and (cell["jsr"] is None or cell["jsr"]["lower"] < 1.0))
    cell["_fp"] = fp
    cell["wall_time_s"] = time.perf_counter() - t0
    return cell


def certificate_for_cell(lj: LoopJacobian, fp: FixedPoint, spec: dict[str, Any]) -> dict[str, Any]:
    """The sector bound of the root and the small-gain certificate of one cell (see
    :func:`sector_certificate`), on the coupled states of the linearisation."""
    if lj.sector is None:   # at the hold attitude (the fixed point's, up to the offset)
        lj.sector = root_sector_gain(lj.loop.scenario.controller, lj.loop.constants,
                                     np.asarray(lj.loop.scenario.reference.start)[3:6])
    sector = lj.sector
    B = root_injection(lj, fp)
    C, e_star = error_output(lj, fp)
    K = fp.core
    extra = [i for i in np.setdiff1d(np.nonzero(B)[0], K) if np.any(fp.A[K, i] != 0)]
    K = np.union1d(K, np.asarray(extra, dtype=int))
    Ak, Bk, Ck = fp.A[np.ix_(K, K)], B[K], C[:, K]
    cert = sector_certificate(Ak, Bk, sector["W"] @ Ck, 1.0)
    cert["method"] = "small gain |W C (zI - A)^-1 B|_inf < 1 for |psi| <= |W e| (bounded-real LMI on a balanced truncation)"
    if np.max(np.abs(np.linalg.eigvals(Ak))) < 1:
        g1 = Ck @ np.linalg.solve(np.eye(K.size) - Ak, Bk)
        Q = sector["Q"]
        # the DC loop gain of the root: psi of the steady error a constant psi = 1 produces
        cert["root_dc_loop_gain"] = float(np.sqrt(max(g1 @ Q @ g1, 0.0)) / (2 * np.sqrt(6) * lj.loop.constants.h ** 2))
        cert["cone_k_times_hinf"] = float(sector["k"] * hinf_norm_estimate(Ak, Bk, Ck))
    e_norm = float(np.linalg.norm(e_star))
    if cert.get("certified") and e_norm > 1e-9:
        cert["scope"] = ("offset fixed point (e* != 0): the cone bound holds about e = 0, not about the fixed "
                         "point, so the verdict is ultimate boundedness near it, with a ball that grows with "
                         "k |e*|, not convergence")
    else:
        cert["scope"] = "local asymptotic stability of the full law at this fixed point (rest of the loop linearised)"
    cert["e_star_norm"] = e_norm
    sec = {k: v for k, v in sector.items() if k not in ("W", "Q")}
    return {"certified": cert.get("certified"), "sector": sec, "certificate": cert}


# ------------------------------------------------------------------ the study
@dataclass(frozen=True)
class StabilityPlan:
    """The grid of the study: sampling periods h, constant sensor delays d, controller variants.
    D_max (history length) is that of a sweep over the same delays (2 max d + d_a + 1), so the
    linearised Function is the one the sweep simulates."""

    h: tuple[float, ...]
    delay_steps: tuple[int, ...]
    controllers: tuple[str, ...] = ("fixed-zero", "fixed-ustar", "default")
    certify: bool = True
    jsr_length: int | None = None      # product length for the jitter bound; None: 4 when the scenario jitters; 0: none
    jsr_sdp: str = "auto"              # the SDP upper bound: "auto" (when the lower bound is < 1), "always", "off"
    jsr_sdp_max_states: int = 32       # largest reduced block the SDP is run on
    jsr_sdp_time_s: float = 60.0       # the SDP bisection's time budget per cell
    gain_scale: float | None = None    # adaptation gain x factor (alpha of paper-gain, gamma of the default)

    def __post_init__(self) -> None:
        from workbench.base.errors import SpecError
        from workbench.control.variants import CONTROLLER_VARIANTS
        if not self.h or any(not (0 < float(v) <= 2) for v in self.h):
            raise SpecError("h", "needs at least one value in (0, 2]")
        if not self.delay_steps or any(int(d) < 0 for d in self.delay_steps):
            raise SpecError("delay_steps", "needs at least one value >= 0")
        for c in self.controllers:
            if c not in CONTROLLER_VARIANTS:
                raise SpecError("controller", f"unknown controller {c!r} (valid: {', '.join(CONTROLLER_VARIANTS)})")
        if self.jsr_length is not None and not (0 <= int(self.jsr_length) <= 8):
            raise SpecError("jsr_length", f"must be in 0..8 (0: no jitter bounds), got {self.jsr_length}")
        if self.jsr_sdp not in ("auto", "always", "off"):
            raise SpecError("jsr_sdp", f"must be auto, always or off, got {self.jsr_sdp!r}")
        if not 1 <= int(self.jsr_sdp_max_states) <= 200:
            raise SpecError("jsr_sdp_max_states", f"must be in 1..200, got {self.jsr_sdp_max_states}")
        if not float(self.jsr_sdp_time_s) > 0:
            raise SpecError("jsr_sdp_time_s", f"must be > 0, got {self.jsr_sdp_time_s}")
        if self.gain_scale is not None and not float(self.gain_scale) > 0:
            raise SpecError("gain_scale", f"must be > 0, got {self.gain_scale}")

    def to_dict(self) -> dict[str, Any]:
        return {"h": [float(v) for v in self.h], "delay_steps": [int(d) for d in self.delay_steps],
                "controllers": list(self.controllers), "certify": bool(self.certify), "jsr_length": self.jsr_length,
                "jsr_sdp": self.jsr_sdp, "jsr_sdp_max_states": int(self.jsr_sdp_max_states),
                "jsr_sdp_time_s": float(self.jsr_sdp_time_s),
                "gain_scale": self.gain_scale}


def grid_scenario(base: Scenario, plan: StabilityPlan, h: float, d: int) -> Scenario:
    """The base scenario at one grid point, as the sweep builds it (same D_max), no noise."""
    from workbench.studies.sweep import SweepPlan, scenario_for
    sp = SweepPlan(h=tuple(plan.h), delay_steps=tuple(plan.delay_steps), seeds=1)
    amp = min(base.delay.amplitude, int(d))
    sc = scenario_for(base, sp, float(h), int(d), 0.0, base.controller.m_lower, amp, base.noise.seed)
    if plan.gain_scale is not None:
        from workbench.studies.sweep import scale_gain
        sc = scale_gain(sc, float(plan.gain_scale))
    return sc


def boundaries(cells: list[dict[str, Any]], key: str = "stable") -> dict[str, dict[str, Any]]:
    """Per controller: d*(h), the largest d with every d' <= d stable, and h*(d), the largest h
    with every h' <= h stable (None: the smallest value is already unstable)."""
    out: dict[str, dict[str, Any]] = {}
    for ctrl in dict.fromkeys(c["controller"] for c in cells):
        mine = [c for c in cells if c["controller"] == ctrl]
        hs = sorted({c["h"] for c in mine})
        ds = sorted({c["d"] for c in mine})
        flag = {(c["h"], c["d"]): bool(c[key]) for c in mine}
        out[ctrl] = {"d_star": {f"{h:g}": stable_prefix({d: flag[(h, d)] for d in ds if (h, d) in flag}) for h in hs},
                     "h_star": {str(d): stable_prefix({h: flag[(h, d)] for h in hs if (h, d) in flag}) for d in ds}}
    return out


@record("stability", schema=1)
@dataclass(frozen=True)
class StabilityStudy(Record):
    """What ``uuvwb stability`` found, saved as ``DIR/stability.json``.

    plan: :meth:`StabilityPlan.to_dict`; cells: one row per (controller, h, d) (see
    :func:`analyse_cell`: spectral_radius / stable of the root-free linearisation, certified,
    spectral_radius_U_frozen / _U_states, dominant mode, fixed point, sector, certificate, jsr);
    boundaries: {controller: {"d_star": {h: d*}, "h_star": {d: h*}}} (:func:`boundaries`);
    h_max_conditions: h_max of (55)-(57) for the scenario's design; timing: seconds."""

    scenario: str
    plan: dict[str, Any]
    cells: tuple[dict[str, Any], ...]
    boundaries: dict[str, Any]
    h_max_conditions: float | None
    timing: dict[str, Any] = field(default_factory=dict)
    agreement: tuple[dict[str, Any], ...] = ()      # :func:`agreement` per controller, when compared
    sweep: str | None = None                        # the sweep folder it was compared with

    @property
    def controllers(self) -> list[str]:
        return list(dict.fromkeys(c["controller"] for c in self.cells))

    def with_agreement(self, sweep: Any, where: str | None = None) -> "StabilityStudy":
        """This study with its agreement against ``sweep`` (a SweepSummary, cells or case records)."""
        import dataclasses
        keys = ["stable"] + (["stable_switched"] if any(c.get("jsr") for c in self.cells) else [])
        rows = tuple(agreement(self, sweep, c, key=k) for k in keys for c in self.controllers)
        return dataclasses.replace(self, agreement=rows, sweep=where)

    def with_miss_explanations(self, base: Scenario, *, every: int = 10, limit: int = 6) -> "StabilityStudy":
        """The agreement rows with an LTV profile (:func:`ltv_profile`) of each cell the
        linearisation calls stable and the simulation does not (at most ``limit`` per row): the
        base scenario at that cell with its own manoeuvre, jitter, noise and first seed."""
        import dataclasses
        from workbench.studies.sweep import SweepPlan, scenario_for
        plan = StabilityPlan(**{k: v for k, v in self.plan.items() if k in ("h", "delay_steps", "controllers")})
        sp = SweepPlan(h=tuple(plan.h), delay_steps=tuple(plan.delay_steps), seeds=1)
        rows = []
        for a in self.agreement:
            a = dict(a, misses=[dict(m) for m in a["misses"]])
            todo = [m for m in a["misses"] if m["predicted"] == "stable" and m["simulated"] == "unstable"][:limit]
            for m in todo:
                sc = scenario_for(base, sp, m["h"], m["d"], float(np.max(base.noise.std)), base.controller.m_lower,
                                  min(base.delay.amplitude, m["d"]), base.noise.seed)
                r = ltv_profile(sc, a["controller"], every=every)
                m["ltv"] = {k: r[k] for k in ("max_rho_manoeuvre", "max_rho_after", "fraction_rho_above_1",
                                              "diverged_at_s")}
            rows.append(a)
        return dataclasses.replace(self, agreement=tuple(rows))

    def cell(self, controller: str, h: float, d: int) -> dict[str, Any]:
        for c in self.cells:
            if c["controller"] == controller and abs(c["h"] - h) < 1e-12 and c["d"] == d:
                return c
        raise KeyError((controller, h, d))


def _analyse_group(args: tuple) -> tuple[list[dict[str, Any]], float]:
    """One (controller, h): build its LoopJacobian and analyse every d of the plan (a pool task)."""
    base, plan, ctrl, h, jsr_length = args
    full = apply_controller_variant(grid_scenario(base, plan, h, max(plan.delay_steps)), ctrl)
    sc = analysis_design(grid_scenario(base, plan, h, max(plan.delay_steps)), ctrl)
    lj = LoopJacobian.build(sc)
    lj.root_sign = full.controller.root_sign if has_root(full.controller) else "none"
    labels = state_labels(lj.layout)
    cells = []
    for d in plan.delay_steps:
        cell = analyse_cell(lj, int(d), ctrl, labels, certify=plan.certify, jsr_length=jsr_length,
                            jsr_sdp=plan.jsr_sdp, jsr_sdp_max_states=plan.jsr_sdp_max_states,
                            jsr_sdp_time_s=plan.jsr_sdp_time_s)
        cell.pop("_fp", None)
        cells.append(cell)
    return cells, lj.build_time_s


def run_stability(base: Scenario, plan: StabilityPlan, *,
                  progress: Callable[[int, int], None] | None = None, jobs: int = 1) -> StabilityStudy:
    """Every cell of ``plan``: one LoopJacobian per (controller, h), every d as data.

    ``jobs`` > 1: the (controller, h) groups run on that many worker processes (each builds its own
    Functions; the cells come back in the plan's order, the same numbers as with jobs = 1)."""
    from workbench.studies.conditions import scenario_conditions
    t_start = time.perf_counter()
    cells: list[dict[str, Any]] = []
    total = len(plan.controllers) * len(plan.h) * len(plan.delay_steps)
    builds = []
    done = 0
    jitter = base.delay.pattern != "none" and base.delay.amplitude > 0
    jsr_length = (4 if jitter else 0) if plan.jsr_length is None else int(plan.jsr_length)
    if progress:
        progress(0, total)
    groups = [(base, plan, ctrl, h, jsr_length) for ctrl in plan.controllers for h in plan.h]
    jobs = max(1, min(int(jobs), len(groups)))

    def collect(results):
        nonlocal done
        for group_cells, build_s in results:
            cells.extend(group_cells)
            builds.append(build_s)
            done += len(group_cells)
            if progress:
                progress(done, total)
    if jobs == 1:
        collect(map(_analyse_group, groups))
    else:
        from workbench.studies.sweep import ProcessBackend
        with ProcessBackend(jobs) as backend:
            collect(backend.pool.imap(_analyse_group, groups, chunksize=1))
    cond = scenario_conditions(base)
    times = [c["wall_time_s"] for c in cells]
    return StabilityStudy(
        scenario=base.name, plan=plan.to_dict(), cells=tuple(cells), boundaries=boundaries(cells),
        h_max_conditions=cond.h_max,
        timing={"total_s": time.perf_counter() - t_start, "jacobian_builds_s": builds,
                "per_cell_s_median": float(np.median(times)) if times else None,
                "per_cell_s_max": float(np.max(times)) if times else None},
        provenance=Provenance.capture(scenario=base.to_dict(), seeds=()))


# ------------------------------------------------------------------ the tau_2 root as a sector nonlinearity
def discriminant_quadratic_form(design, constants, attitude: np.ndarray | None = None) -> np.ndarray:
    """Q (12 x 12) with disc = b^T b - 4 a c = e^T Q e + O(|e|^3) near zero error, e = (eta~, nu~) of
    eqs. (22)-(23) at the predicted state, hold reference at ``attitude`` (roll, pitch, yaw).

    Obtained from the control law Function itself (the discriminant it reports in ``diag``):
    x_hat(e) = [eta_r + eta~; nu~ - J^{-1}(eta) Kp eta~], Q = Hessian / 2 at e = 0 (CasADi).
    Independent closed form (tests): Q = [[0, -4h^3 (I - h Kp)^T J], [-4h^3 J^T (I - h Kp),
    4h^2 ((I - h Kv_bar)^T (I - h Kv_bar) - h^2 J^T J)]]."""
    from workbench.control.controller import control_law_function
    from workbench.model.vehicle import J_inv_expr, N_PHI
    law = control_law_function(design, constants)
    att = np.zeros(3) if attitude is None else np.asarray(attitude, dtype=float)
    eta_r = ca.DM(np.r_[0.0, 0.0, 0.0, att])
    e = ca.SX.sym("e", 12)
    eta = eta_r + e[:6]
    nu = e[6:] - ca.mtimes(J_inv_expr(eta), ca.mtimes(ca.DM(constants.Kp), e[:6]))
    ref = ca.vertcat(eta_r, ca.DM.zeros(6))
    disc = law(ca.vertcat(eta, nu), ref, ref, ca.DM.zeros(6, N_PHI), ca.DM.zeros(6))[3][0]
    H = ca.Function("disc_hessian", [e], [ca.hessian(disc, e)[0]])(np.zeros(12))
    Q = 0.5 * np.asarray(H)
    return 0.5 * (Q + Q.T)


def root_sector_gain(design, constants, attitude: np.ndarray | None = None) -> dict[str, Any]:
    """The sector of the tau_2 root of eq. (40): psi = sqrt(max(disc, 0)/6)/(2a), a = h^2, added to
    all six axes of x = M_lower^{-1} tau_2.  With disc = e^T Q e (+ O(|e|^3)):

    * cone bound 0 <= psi <= k |e|, k = sqrt(lambda_max(Q)^+ / 6) / (2 h^2) (in force units
      |M_lower 1 psi| <= k |M_lower 1| |e|);
    * the sharper quadratic constraint psi^2 <= e^T Q_+ e / (24 h^4), Q_+ the positive part of Q
      (max(e^T Q e, 0) <= e^T Q_+ e): |psi| <= |W e| with W = Q_+^{1/2} / (2 sqrt(6) h^2).

    psi is positively homogeneous of degree 1 (psi(s e) = s psi(e), s >= 0) and not Lipschitz
    where disc crosses zero with Q e != 0: a sector bound about e = 0, not an incremental one."""
    h = constants.h
    Q = discriminant_quadratic_form(design, constants, attitude)
    lam, V = np.linalg.eigh(Q)
    c = 2.0 * np.sqrt(6.0) * h * h
    k = float(np.sqrt(max(lam[-1], 0.0)) / c)
    W = (V * np.sqrt(np.clip(lam, 0.0, None))) @ V.T / c
    ml1 = float(np.linalg.norm(constants.M_lower @ np.ones(6)))
    return {"lambda_max_Q": float(lam[-1]), "lambda_min_Q": float(lam[0]), "k": k, "k_force": k * ml1,
            "positive_eigenvalues_Q": int(np.sum(lam > 0)), "W": W, "Q": Q}


def root_injection(lj: LoopJacobian, fp: FixedPoint) -> np.ndarray:
    """B: d z_next / d psi, where the root psi enters the loop.  The law adds M_lower 1 psi to
    tau_n, so it reaches the stored input (tau_hist column 0), the designed next velocities
    (nd_hist column 0: nu_design and nut_design grow by h 1 psi, since nu_design = nu + h
    M_lower^{-1}(r + tau)), the guard state's tau_last and, without an actuator delay, the plant step (d plant / d tau at the
    fixed point, from the plant Function the loop composes).  Checked in the tests against the
    difference of the full and the root-free law at points with a small positive root."""
    lay = lj.layout
    k = lj.loop.constants
    off = lay.offsets
    v = k.M_lower @ np.ones(6)
    B = np.zeros(lay.size)
    a = off["tau_hist"][0]
    B[a:a + 6] = v
    a = off["nd_hist"][0]
    B[a:a + 12] = k.h
    a = off["guard"][0]          # tau_last of the controller's guard state (the last valid tau)
    B[a:a + 6] = v
    if k.d_a == 0:
        x = lay.get(fp.z, "x").ravel()
        tau = lay.get(fp.z, "tau_hist")[:, 0]          # tau* at the fixed point
        xs, ts = ca.MX.sym("x", 12), ca.MX.sym("tau", 6)
        Jt = ca.Function("plant_tau", [xs, ts], [ca.jacobian(lj.loop.plant(xs, ts), ts)])(x, tau)
        a = off["x"][0]
        B[a:a + 12] = np.asarray(Jt) @ v
    return B


def error_output(lj: LoopJacobian, fp: FixedPoint) -> tuple[np.ndarray, np.ndarray]:
    """(C, e*): C = d e / d z, e = (eta~, nu~) of eqs. (22)-(23) at the predicted state x_hat, which the
    step stores as xhat_hist column 0 (so d x_hat / d z is a block of rows of the Jacobian), and
    e* the error at the fixed point (zero when the model is exact: U = U*)."""
    from workbench.control.functional import tracking_errors
    lay = lj.layout
    off = lay.offsets
    a = off["xhat_hist"][0]
    dxh = fp.A[a:a + 12, :]
    xh = lay.get(fp.z, "xhat_hist")[:, 0]
    xs = ca.SX.sym("x", 12)
    ref = np.asarray(lj.loop.scenario.reference.start, dtype=float)
    et, _, nt = tracking_errors(xs[:6], xs[6:], ca.DM(ref), ca.DM.zeros(6), ca.DM(lj.loop.constants.Kp))
    De = np.asarray(ca.Function("e_of_xhat", [xs], [ca.jacobian(ca.vertcat(et, nt), xs)])(xh))
    return De @ dxh, np.asarray(ca.Function("e", [xs], [ca.vertcat(et, nt)])(xh)).ravel()


def hinf_norm_estimate(A: np.ndarray, B: np.ndarray, C: np.ndarray, n_grid: int = 2048) -> float:
    """sup over the unit circle of |C (zI - A)^{-1} B| (B one column), on a grid refined around
    its peak (a numerical estimate from below; the certificate uses the LMI)."""
    w, V = np.linalg.eig(A)
    Vi_B = np.linalg.solve(V, B)
    CV = C @ V

    def gain(th):
        z = np.exp(1j * np.asarray(th))[:, None]
        return np.linalg.norm((Vi_B[None, :] / (z - w[None, :])) @ CV.T, axis=1)

    th = np.linspace(0, np.pi, n_grid)
    th = np.union1d(th, np.clip(np.abs(np.angle(w)), 0, np.pi))
    g = gain(th)
    best = float(np.max(g))
    for j in np.argsort(g)[-5:]:
        lo, hi = th[max(j - 1, 0)], th[min(j + 1, th.size - 1)]
        fine = np.linspace(lo, hi, 201)
        best = max(best, float(np.max(gain(fine))))
    return best


def balanced_truncation(A, B, C, budget: float, r_max: int = 20):
    """Square-root balanced truncation of the stable (A, B, C): the reduced model and the bound
    |G - G_r|_inf <= 2 sum of the discarded Hankel singular values.  Order: the smallest with that
    tail <= budget, at most r_max."""
    Wc = scipy.linalg.solve_discrete_lyapunov(A, np.outer(B, B))
    Wo = scipy.linalg.solve_discrete_lyapunov(A.T, C.T @ C)

    def sqrtm_psd(W):
        W = 0.5 * (W + W.T)
        s, U = np.linalg.eigh(W)
        return U * np.sqrt(np.clip(s, 0, None))

    Lc, Lo = sqrtm_psd(Wc), sqrtm_psd(Wo)
    U, sv, Vt = np.linalg.svd(Lo.T @ Lc)
    tails = 2 * np.concatenate([np.cumsum(sv[::-1])[::-1], [0.0]])   # tails[r] = 2 sum_{i >= r} sigma_i
    r = next((i for i in range(1, sv.size + 1) if tails[i] <= budget), sv.size)
    r = min(r, r_max, sv.size)
    S = np.diag(1 / np.sqrt(sv[:r]))
    T = Lc @ Vt[:r].T @ S
    Ti = S @ U[:, :r].T @ Lo.T
    return Ti @ A @ T, Ti @ B, C @ T, float(tails[r]), sv


def bounded_real_lmi(A, B, C, gamma: float) -> dict[str, Any]:
    """Bounded-real lemma: P > 0 with [A'PA - P + C'C, A'PB; B'PA, B'PB - gamma^2] < 0 proves
    |C (zI - A)^{-1} B|_inf < gamma (cvxpy, Clarabel, SCS as a fallback)."""
    try:
        import cvxpy as cp
    except ImportError:
        return {"status": "cvxpy not installed: pip install 'uuv-workbench[lmi]' (cvxpy, clarabel, scs)",
                "feasible": None}
    n = A.shape[0]
    B = B.reshape(n, 1)
    P = cp.Variable((n, n), symmetric=True)
    eps = 1e-7
    M = cp.bmat([[A.T @ P @ A - P + C.T @ C, A.T @ P @ B], [B.T @ P @ A, B.T @ P @ B - gamma ** 2 * np.eye(1)]])
    cons = [P >> eps * np.eye(n), 0.5 * (M + M.T) << -eps * np.eye(n + 1)]
    prob = cp.Problem(cp.Minimize(0), cons)
    for solver in ("CLARABEL", "SCS"):
        try:
            prob.solve(solver=solver)
        except (cp.error.SolverError, Exception):
            continue
        if prob.status in ("optimal", "optimal_inaccurate", "infeasible", "infeasible_inaccurate"):
            break
    ok = prob.status == "optimal"
    if ok:   # check the certificate itself, not the solver's word
        Pv = 0.5 * (P.value + P.value.T)
        Mv = np.block([[A.T @ Pv @ A - Pv + C.T @ C, A.T @ Pv @ B], [B.T @ Pv @ A, B.T @ Pv @ B - gamma ** 2]])
        ok = bool(np.linalg.eigvalsh(Pv)[0] > 0 and np.linalg.eigvalsh(0.5 * (Mv + Mv.T))[-1] < 0)
    return {"status": prob.status, "feasible": ok, "solver": solver}


def sector_certificate(A: np.ndarray, B: np.ndarray, C: np.ndarray, k: float) -> dict[str, Any]:
    """Small-gain certificate for z+ = A z + B psi, 0 <= psi <= k |C z| (the root as a cone-bounded
    feedback): the loop is stable for every such psi if k |G|_inf < 1, G = C (zI - A)^{-1} B.
    Sufficient, never necessary.  |G|_inf is bounded above by the bounded-real LMI on a balanced
    truncation plus its tail bound, so the verdict is a proof (up to round-off); the grid estimate
    of |G|_inf is reported beside it."""
    rho = float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0
    out: dict[str, Any] = {"method": "small gain k |G|_inf < 1 (bounded-real LMI on a balanced truncation)",
                           "k": k, "rho_linear": rho}
    if rho >= 1.0:
        out.update(certified=False, reason="the root-free linearisation is not Schur stable (psi = 0 is in the sector)")
        return out
    g_est = hinf_norm_estimate(A, B, C)
    out["hinf_estimate"] = g_est
    out["k_times_hinf_estimate"] = k * g_est
    if k * g_est >= 1.0:
        out.update(certified=False, reason=f"k |G|_inf >= {k * g_est:.3g} > 1 already on the frequency grid")
        return out
    try:
        # half of the estimated margin 1/k - |G|_inf may go to the truncation
        Ar, Br, Cr, tail, sv = balanced_truncation(A, B, C, budget=0.5 * (1.0 / k - g_est) if k > 0 else 1.0)
    except (np.linalg.LinAlgError, ValueError) as exc:
        out.update(certified=None, reason=f"balanced truncation failed: {exc}")
        return out
    gamma = 1.0 / k - tail if k > 0 else np.inf
    out.update(reduced_order=int(Ar.shape[0]), full_order=int(A.shape[0]), truncation_bound=tail)
    if not np.isfinite(gamma):
        out.update(certified=True, reason="k = 0: no root term")
        return out
    if gamma <= 0:
        out.update(certified=False, reason="truncation bound exceeds 1/k")
        return out
    lmi = bounded_real_lmi(Ar, Br, Cr, gamma)
    out["lmi"] = lmi
    out["certified"] = lmi["feasible"]
    out["reason"] = ("|G_r|_inf < 1/k - tail proved by the LMI" if lmi["feasible"] else
                     f"LMI not feasible at gamma = 1/k - tail = {gamma:.4g}") if lmi["feasible"] is not None else lmi["status"]
    return out


# ------------------------------------------------------------------ delay jitter: a switched system
def delay_modes(d0: int, amplitude: int) -> list[tuple[int, int]]:
    """The modes (age, new) of the one-sample map under sensor delays d in [d0 - a, d0 + a]: a new
    sample arrives (new = 1) with age = d when d <= the previous age, else the held sample ages by one."""
    lo, hi = d0 - amplitude, d0 + amplitude
    return [(a, 1) for a in range(lo, hi + 1)] + [(a, 0) for a in range(lo + 1, hi + 1)]


def _mode_point(lay, z: np.ndarray, u: np.ndarray, age: int, new: int) -> tuple[np.ndarray, np.ndarray]:
    """(z, u) that put the map in mode (age, new) at the fixed point z (counters and the delay input)."""
    z, u = z.copy(), u.copy()
    off = lay.offsets
    z[off["n"][0]] = N0
    if new:
        z[off["s"][0]] = N0 - age - 1
        u[36] = age
    else:
        z[off["s"][0]] = N0 - age         # the held sample is `age` steps old at this step
        u[36] = age                       # the arriving one (of n - age = s) is not newer
    return z, u


def switched_modes(lj: LoopJacobian, fp: FixedPoint, d0: int, amplitude: int) -> tuple[dict, np.ndarray]:
    """Jacobians of every delay mode at the nominal fixed point, restricted to the states that
    evolve in some mode: the free states less the zero rows and columns of every mode (unused
    history columns) and the unit rows of every mode (frozen parameters).  (Each mode has its own
    fixed point under a constant delay; the modes' linear parts at the nominal one decide whether
    the switched error dynamics contract.)"""
    lay = lj.layout
    mats = {}
    for age, new in delay_modes(d0, amplitude):
        z, u = _mode_point(lay, fp.z, fp.u, age, new)
        mats[(age, new)] = lj.jac(z, u)
    free = np.asarray(fp.free, dtype=int)
    pattern = sum(np.abs(M[np.ix_(free, free)]) for M in mats.values())
    keep = (pattern.sum(axis=0) > 0) & (pattern.sum(axis=1) > 0)
    unit = np.ones(free.size, bool)
    for M in mats.values():
        S = M[np.ix_(free, free)]
        unit &= (np.count_nonzero(S, axis=1) == 1) & (np.diag(S) == 1.0)
    idx = free[keep & ~unit]
    return {m: M[np.ix_(idx, idx)] for m, M in mats.items()}, idx


def delay_graph_edges(d0: int, amplitude: int) -> list[tuple[int, tuple[int, int], int]]:
    """The delay graph as edges (node, mode, next node); a node is the age of the sample the
    controller holds.  From age a, a sample with delay d' <= a is newer (mode (d', 1), next node
    d'); otherwise the held one ages (mode (a + 1, 0)), which is possible only below d0 + a.  The
    walks of this graph are the admissible jitter patterns (the same rule as :func:`_walks`)."""
    lo, hi = d0 - amplitude, d0 + amplitude
    edges = []
    for a in range(lo, hi + 1):
        edges += [(a, (dn, 1), dn) for dn in range(lo, a + 1)]
        if a < hi:
            edges.append((a, (a + 1, 0), a + 1))
    return edges


def _walks(d0: int, amplitude: int, length: int) -> Iterable[tuple[tuple[int, int], ...]]:
    """Closed walks (mode sequences) of the delay graph: ages return to where they started."""
    lo, hi = d0 - amplitude, d0 + amplitude
    seen = set()
    for start in range(lo, hi + 1):
        for ds in itertools.product(range(lo, hi + 1), repeat=length):
            a, seq = start, []
            for dn in ds:
                if dn <= a:
                    a, new = dn, 1
                else:
                    a, new = a + 1, 0
                seq.append((a, new))
            if a == start:
                key = tuple(seq)
                if key not in seen:
                    seen.add(key)
                    yield key


JSR_RANK_TOL = 1e-12    # singular values below this x the largest count as zero in the invariant-subspace steps


def _common_image(Ms: list[np.ndarray], tol: float = JSR_RANK_TOL) -> tuple[np.ndarray, float, float]:
    """Orthonormal basis R of the smallest subspace that contains every image A_m R (iterated
    from R_1 = sum of the images of all modes): invariant under every mode, and every product of
    the quotient maps on R^n / R is strictly lowering (nilpotent), so the JSR and every nonzero
    eigenvalue of every product live on R.  Returns (R, largest dropped singular value, smallest
    kept one), both relative to the largest: the gap between them says how clean the cut is."""
    n = Ms[0].shape[0]
    R = np.eye(n)
    dropped, kept = 0.0, 1.0
    while R.shape[1]:
        U, s, _ = np.linalg.svd(np.hstack([M @ R for M in Ms]), full_matrices=False)
        if not s.size or s[0] == 0:
            return np.zeros((n, 0)), dropped, kept
        r = int(np.sum(s > tol * s[0]))
        if r < s.size:
            dropped = max(dropped, float(s[r] / s[0]))
        kept = min(kept, float(s[r - 1] / s[0]))
        if r >= R.shape[1]:
            break
        R = U[:, :r]
    return R, dropped, kept


def jsr_reduction(mats: dict, *, tol: float = JSR_RANK_TOL) -> list[dict[str, Any]]:
    """Exact reduction of the switched system {A_m} for its joint spectral radius: a list of
    diagonal blocks whose largest JSR is the system's (under any switching rule).

    1. strongly connected components of the union of the modes' sparsity patterns: one
       permutation makes every mode block triangular (the same for all modes), and the JSR of a
       block-triangular family is the largest over its diagonal blocks;
    2. per block, a diagonal similarity (balancing of sum |A_m|; the JSR is similarity invariant);
    3. per block, the smallest subspace invariant under every mode that holds all their images
       (:func:`_common_image`), then the same for the transposes (the quotient by the largest
       common subspace that every product long enough maps to zero): both remove only directions
       whose block of every long product is zero.

    Exact up to round-off: pattern entries below ZERO_TOL x the largest count as zero, singular
    values below ``tol`` x the largest as zero (the largest dropped and smallest kept ratio are
    reported).  Blocks whose matrices are all zero (JSR 0) are left out."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components
    modes = list(mats)
    Ms = [np.asarray(mats[m], dtype=float) for m in modes]
    if not Ms or Ms[0].shape[0] == 0:
        return []
    scale = max(float(np.max(np.abs(M))) for M in Ms) or 1.0
    nz = [np.abs(M) > ZERO_TOL * scale for M in Ms]
    pattern = np.logical_or.reduce(nz)
    _, lab = connected_components(csr_matrix(pattern), directed=True, connection="strong")
    out = []
    for b in np.unique(lab):
        idx = np.nonzero(lab == b)[0]
        if not pattern[np.ix_(idx, idx)].any():
            continue
        Bs = [np.where(z[np.ix_(idx, idx)], M[np.ix_(idx, idx)], 0.0) for M, z in zip(Ms, nz)]
        row = {"states": idx, "states_before": int(idx.size), "dropped_singular_value": 0.0,
               "kept_singular_value": 1.0}
        if idx.size > 1:
            S = sum(np.abs(B) for B in Bs)
            _, (sc, _) = scipy.linalg.matrix_balance(S, permute=False, separate=True)
            Bs = [(B * sc[None, :]) / sc[:, None] for B in Bs]
            R, d1, k1 = _common_image(Bs, tol)
            Bs = [R.T @ B @ R for B in Bs]
            d2, k2 = 0.0, 1.0
            if R.shape[1]:
                L, d2, k2 = _common_image([B.T for B in Bs], tol)
                Bs = [L.T @ B @ L for B in Bs]
            row.update(dropped_singular_value=max(d1, d2), kept_singular_value=min(k1, k2))
            if Bs[0].shape[0] == 0:
                continue
        row["size"] = int(Bs[0].shape[0])
        row["mats"] = dict(zip(modes, Bs))
        out.append(row)
    return out


def closed_walks(edges: list, length: int) -> list[tuple[Any, ...]]:
    """The mode sequences of the closed walks of length ``length`` of the graph ``edges``
    [(node, mode, next node)], each once (a sequence that closes from two nodes counts once)."""
    out_of: dict[Any, list] = {}
    for a, m, b in edges:
        out_of.setdefault(a, []).append((m, b))
    seen: dict[tuple, None] = {}

    def extend(start, node, seq):
        if len(seq) == length:
            if node == start:
                seen.setdefault(tuple(seq), None)
            return
        for m, b in out_of.get(node, ()):
            extend(start, b, seq + [m])
    for start in out_of:
        extend(start, start, [])
    return list(seen)


def _walk_lower(mats: dict, walks: dict[int, list]) -> tuple[float, Any]:
    """max rho(A_k ... A_1)^(1/k) over the closed walks ``walks`` {k: [mode sequence]}."""
    n = next(iter(mats.values())).shape[0]
    lower, arg = 0.0, None
    for k, ws in walks.items():
        for walk in ws:
            Pm = np.eye(n)
            for m in walk:
                Pm = mats[m] @ Pm
            r = float(np.max(np.abs(np.linalg.eigvals(Pm)))) ** (1.0 / k)
            if r > lower or arg is None:
                lower, arg = max(r, lower), (walk if r >= lower else arg)
    return lower, arg


def _scalar_jsr(values: dict, walks: dict[int, list]) -> tuple[np.ndarray, list]:
    """JSR of many scalar switched systems at once ({mode: vector of the scalars}): the largest
    geometric mean |a_k ... a_1|^(1/k) over closed walks.  Exact when ``walks`` holds every length
    up to the number of nodes (a closed walk splits into simple cycles and scalars commute)."""
    n = next(iter(values.values())).size
    best, arg = np.zeros(n), [None] * n
    for k, ws in walks.items():
        for walk in ws:
            p = np.ones(n)
            for m in walk:
                p = p * values[m]
            r = np.abs(p) ** (1.0 / k)
            for i in np.nonzero(r > best)[0]:
                arg[i] = walk
            best = np.maximum(best, r)
    return best, arg


def graph_lyapunov_gamma(mats: dict, edges: list, P: dict) -> float:
    """The decay rate a set of quadratic forms V_a = x' P_a x proves on the graph ``edges``
    [(a, mode, b)]: the smallest gamma with A_m' P_b A_m <= gamma^2 P_a on every edge (the largest
    generalised eigenvalue).  For any P_a > 0, V_b(A_m x) <= gamma^2 V_a(x) along every walk, so
    |x_k| <= c gamma^k |x_0| (c^2 the condition number of the P's): JSR <= gamma.  Computed from P
    itself, so the bound does not rest on the solver's tolerances."""
    g2 = 0.0
    for a, m, b in edges:
        M = mats[m]
        X = M.T @ P[b] @ M
        w = scipy.linalg.eigh(0.5 * (X + X.T), P[a], eigvals_only=True)
        g2 = max(g2, float(w[-1]))
    return float(np.sqrt(max(g2, 0.0)))


SOLVER_TIME_LIMIT = {"CLARABEL": "time_limit", "SCS": "time_limit_secs"}


def graph_lyapunov_sdp(mats: dict, edges: list, gamma: float, *, solvers: tuple[str, ...] = ("CLARABEL", "SCS"),
                       time_limit: float | None = None) -> dict[str, Any]:
    """One feasibility SDP: P_a >= I for every node a of ``edges`` and A_m' P_b A_m <= gamma^2 P_a on
    every edge (a, m, b) (cvxpy; Clarabel, SCS as a fallback), each solver stopped after
    ``time_limit`` seconds.  Returns the solver's status, the solver used, the verified rate of
    the P found (:func:`graph_lyapunov_gamma`; also from a stopped solve's iterate) and the time."""
    import cvxpy as cp
    t0 = time.perf_counter()
    nodes = sorted({a for a, _, _ in edges} | {b for _, _, b in edges}, key=repr)
    n = next(iter(mats.values())).shape[0]
    P = {a: cp.Variable((n, n), symmetric=True) for a in nodes}
    cons = [P[a] >> np.eye(n) for a in nodes]
    for a, m, b in edges:
        M = mats[m]
        X = M.T @ P[b] @ M - gamma ** 2 * P[a]
        cons.append(0.5 * (X + X.T) << 0)
    prob = cp.Problem(cp.Minimize(0), cons)
    status, used = "not solved", None
    for solver in solvers:
        opts = {}
        if time_limit is not None:
            left = time_limit - (time.perf_counter() - t0)
            if left <= 0:
                break
            opts[SOLVER_TIME_LIMIT[solver]] = float(left)
        try:
            with warnings.catch_warnings():      # "may be inaccurate": the rate is verified from P below
                warnings.simplefilter("ignore")
                prob.solve(solver=solver, **opts)
        except Exception as exc:   # noqa: BLE001 - a failing solver falls back to the next one
            status, used = f"solver error: {type(exc).__name__}", solver
            continue
        status, used = prob.status, solver
        if prob.status in ("optimal", "optimal_inaccurate", "infeasible", "infeasible_inaccurate"):
            break
    out = {"gamma_tried": float(gamma), "status": status, "solver": used, "gamma": None}
    if status not in ("infeasible", "infeasible_inaccurate") and all(P[a].value is not None for a in nodes):
        Pv = {a: 0.5 * (P[a].value + P[a].value.T) for a in nodes}
        if all(np.linalg.eigvalsh(Pv[a])[0] > 0 for a in nodes):
            out["gamma"] = graph_lyapunov_gamma(mats, edges, Pv)
    out["time_s"] = time.perf_counter() - t0
    return out


def graph_lyapunov_bound(mats: dict, edges: list, lower: float, *, start: float = 1.0, rtol: float = 2e-3,
                         max_solves: int = 8, enough: float | None = None,
                         deadline: float | None = None) -> dict[str, Any]:
    """The smallest gamma (bisection) for which :func:`graph_lyapunov_sdp` finds P's: a sufficient
    upper bound on the JSR of the switched system on the graph.  Starts at ``start`` (1: the
    certificate question), goes up by x1.25 while infeasible, then bisects between the largest
    gamma found infeasible (at least ``lower``, the necessary bound) and the verified rate of the
    best P, until they are within ``rtol`` (1e-6 while they straddle 1), after ``max_solves`` SDPs, once the verified rate is
    <= ``enough`` (a block that only has to stay below another block's bound), or once a solve
    ends after ``deadline`` (time.perf_counter(); the best bound so far is kept)."""
    t0 = time.perf_counter()
    lo, hi, tries = float(lower), None, []
    g = float(start) if start > lo else lo * (1 + rtol)
    while len(tries) < max_solves:
        # a solve gets the time left, but at least 10 s (the first one of a block always runs)
        limit = None if deadline is None else max(deadline - time.perf_counter(), 10.0)
        r = graph_lyapunov_sdp(mats, edges, g, time_limit=limit)
        tries.append(r)
        if r["gamma"] is not None:          # any P > 0 bounds the JSR, even from an inaccurate solve
            hi = r["gamma"] if hi is None else min(hi, r["gamma"])
        if r["gamma"] is None or r["gamma"] > g * (1 + 1e-9):
            lo = max(lo, g)
        if deadline is not None and time.perf_counter() > deadline:
            break
        if hi is None:      # infeasible: next the certificate question (gamma = 1), then up by x1.25
            g = 1.0 if g < 1.0 else g * 1.25
            continue
        # converged, or good enough for the caller; while the bracket straddles 1 (certificate
        # undecided) the bisection goes on to 1e-6
        undecided = lo < 1.0 <= hi
        if (hi - lo <= rtol * hi and not undecided) or hi - lo <= 1e-6 * hi or (enough is not None and hi <= enough):
            break
        g = 0.5 * (lo + hi)
    return {"upper": hi, "bracket": [lo, hi], "solves": len(tries), "solver": tries[-1]["solver"] if tries else None,
            "statuses": sorted({t["status"] for t in tries}), "time_s": time.perf_counter() - t0,
            "stopped_by_time": bool(deadline is not None and time.perf_counter() > deadline)}


def jsr_bounds(mats: dict, d0: int, amplitude: int, max_length: int = 4, *, sdp: str = "auto",
               sdp_max_states: int = 32, sdp_time_s: float = 60.0, edges: list | None = None) -> dict[str, Any]:
    """Bounds on the joint spectral radius of the delay-switched linearisation, on the exact
    reduction of :func:`jsr_reduction` (diagonal blocks; the JSR is the largest block's).

    lower (necessary for stability under every admissible delay pattern): the largest
      rho(A_k ... A_1)^(1/k) over closed walks of the delay graph up to ``max_length`` -- a
      periodic delay pattern that repeats such a walk grows like it, so lower > 1 proves that some
      jitter pattern destabilises the linearisation;
    upper (sufficient): graph-dependent quadratic Lyapunov functions, one P_a per node of the
      delay graph (the age of the held sample), A_m' P_b A_m <= gamma^2 P_a on every edge a -> b,
      the smallest gamma by bisection over SDPs (:func:`graph_lyapunov_bound`), on each block of
      the reduction; upper < 1 proves contraction under every admissible pattern.  (One common P
      cannot work on the loop: the modes that hold the previous sample have rho = 1, but they
      cannot repeat beyond the jitter's amplitude.)  Scalar blocks are exact (lower = upper).

    ``sdp``: "auto" runs the SDP when lower < 1 (with lower >= 1 no certificate can exist),
    "always" on every cell, "off" never; a cell with a block larger than ``sdp_max_states``
    gets no upper bound; the bisection stops once ``sdp_time_s`` is spent (the SDP in progress
    ends first; the bound so far is kept, the bracket says how far it is from converged).  ``edges``: the switching graph (default: the delay graph of d0 +-
    amplitude; one node with every mode a self loop is arbitrary switching: one common P)."""
    t0 = time.perf_counter()
    edges = delay_graph_edges(d0, amplitude) if edges is None else list(edges)
    nodes = {a for a, _, _ in edges} | {c for _, _, c in edges}
    n_states = int(next(iter(mats.values())).shape[0])
    blocks = jsr_reduction(mats)
    walks = {k: closed_walks(edges, k) for k in range(1, max_length + 1)}
    scalar_walks = {k: walks.get(k) or closed_walks(edges, k) for k in range(1, max(max_length, len(nodes)) + 1)}
    big = [b for b in blocks if b["size"] > 1]
    small = [b for b in blocks if b["size"] == 1]
    for b in big:
        b["lower"], b["walk"] = _walk_lower(b["mats"], walks)
    if small:
        vals = {m: np.array([float(b["mats"][m][0, 0]) for b in small]) for m in mats}
        exact, arg = _scalar_jsr(vals, scalar_walks)
        for b, v, w in zip(small, exact, arg):
            b["lower"], b["walk"] = float(v), w
    top = max(blocks, key=lambda b: b["lower"], default=None)
    lower = top["lower"] if top else 0.0
    arg = top["walk"] if top else None
    out = {"lower": lower, "lower_kind": "necessary", "lower_walk": [list(m) for m in arg] if arg else None,
           "max_length": max_length, "modes": len(mats), "states": n_states,
           "upper": None, "upper_kind": "sufficient", "certified": None}
    red = {"kind": "exact", "method": "block-triangular permutation common to all modes (strongly connected "
                                      "components), diagonal similarity, common invariant subspaces",
           "blocks": sorted((b["size"] for b in big), reverse=True), "scalar_blocks": len(small),
           "states_in_blocks": int(sum(b["states_before"] for b in blocks)),
           "largest_dropped_singular_value": max((b["dropped_singular_value"] for b in blocks), default=0.0),
           "smallest_kept_singular_value": min((b["kept_singular_value"] for b in blocks), default=1.0)}
    out["reduction"] = red
    sdp_info: dict[str, Any] = {
        "method": "graph-dependent quadratic Lyapunov functions (one P per node of the switching graph), "
                  "A_m' P_b A_m <= gamma^2 P_a on every edge, bisection on gamma",
        "reduced_size": max(red["blocks"], default=1 if small else 0), "time_s": 0.0, "solver": None, "gamma": None}
    out["sdp"] = sdp_info
    import importlib.util
    if not big:
        out["upper"] = lower
        out["certified"] = bool(lower < 1.0)
        sdp_info["status"] = "exact: only scalar blocks"
    elif sdp == "off":
        sdp_info["status"] = "not attempted (sdp off)"
    elif sdp == "auto" and lower >= 1.0:
        sdp_info["status"] = "not attempted: the necessary bound is >= 1, no certificate can exist"
        out["certified"] = False
    elif importlib.util.find_spec("cvxpy") is None:
        sdp_info["status"] = "cvxpy not installed: pip install 'uuv-workbench[lmi]' (cvxpy, clarabel, scs)"
    elif red["blocks"][0] > sdp_max_states:
        sdp_info["status"] = (f"not attempted: a reduced block has {red['blocks'][0]} states "
                              f"(> {sdp_max_states}, the SDP size limit)")
    else:
        rows: list[dict[str, Any]] = []
        upper: float | None = max((b["lower"] for b in small), default=0.0)
        for b in sorted(big, key=lambda b: -b["lower"]):
            # the block with the largest lower bound is bisected from 1; the others only have to
            # stay below the bound found so far
            # (with more blocks to come, the first one gets half the budget: the others need a solve)
            first = not rows
            share = 0.5 if first and len(big) > 1 else 1.0
            r = graph_lyapunov_bound(b["mats"], edges, b["lower"], start=1.0 if first else max(upper, b["lower"]),
                                     max_solves=8 if first else 6, enough=None if first else upper,
                                     deadline=time.perf_counter() + share * (t0 + sdp_time_s - time.perf_counter()))
            rows.append({"size": b["size"], "states_before": b["states_before"], "lower": b["lower"],
                         "binding": first, **r})
            if r["upper"] is None:
                upper = None
                break
            upper = max(upper, r["upper"])
        sdp_info["blocks"] = rows
        sdp_info["solver"] = next((r["solver"] for r in rows if r["solver"]), None)
        sdp_info["time_s"] = float(sum(r["time_s"] for r in rows))
        if upper is None:
            sdp_info["status"] = "no certificate: no gamma found within the solves made"
            out["certified"] = False if lower >= 1 else None
        else:
            out["upper"] = upper
            out["certified"] = bool(upper < 1.0)
            sdp_info["status"] = ("certificate: every admissible jitter pattern contracts" if upper < 1 else
                                  "no certificate: the smallest gamma found is >= 1")
        sdp_info["gamma"] = out["upper"]
    out["time_s"] = time.perf_counter() - t0
    return out


def jitter_table(cells: Iterable[dict[str, Any]]) -> list[list[Any]]:
    """One row per jittered cell: controller, h, d, amplitude, the JSR bounds (lower necessary,
    upper sufficient), the verdict and the SDP's reduced size and time.  Verdict: "certified"
    (upper < 1: every admissible jitter pattern contracts), "unstable pattern" (lower > 1: some
    pattern destabilises the linearisation), else "undecided"."""
    rows = []
    for c in cells:
        j = c.get("jsr")
        if not j:
            continue
        verdict = ("certified" if j.get("certified") else "unstable pattern" if j["lower"] > 1.0 else "undecided")
        sdp = j.get("sdp") or {}
        rows.append([c["controller"], c["h"], c["d"], j.get("amplitude"), j["lower"], j.get("upper"), verdict,
                     sdp.get("reduced_size"), sdp.get("time_s")])
    return rows


JITTER_TABLE_HEADER = ["controller", "h [s]", "d", "jitter ±", "JSR lower (necessary)", "JSR upper (sufficient, SDP)",
                       "verdict", "largest reduced block", "SDP time [s]"]


# ------------------------------------------------------------------ agreement with simulation
def _sim_cells(sweep: Any) -> list[dict[str, Any]]:
    """Sweep cells from a SweepSummary, a list of cells or a list of case records."""
    from workbench.studies.sweep import summarise
    cells = getattr(sweep, "cells", sweep)
    cells = list(cells)
    if cells and "metrics" in cells[0]:
        cells = summarise(cells)
    return cells


def agreement(study: Any, sweep: Any, controller: str, *, key: str = "stable") -> dict[str, Any]:
    """How the prediction ``key`` of ``study`` (a StabilityStudy or its cells) matches the sweep's
    cells for one controller.  A cell is simulated-stable when the sweep's class is ``stable``.

    recall: predicted-unstable among the simulated-unstable cells (None when none is unstable);
    false_alarm_rate: predicted-unstable among the simulated-stable cells;
    boundary: d*(h) predicted and simulated per h, their distance in grid steps of d."""
    pcells = [c for c in getattr(study, "cells", study) if c["controller"] == controller]
    scells = [c for c in _sim_cells(sweep) if c["controller"] == controller]
    sim, rms = {}, {}
    for c in scells:                      # worst over conditions of the same (h, d)
        k = (round(float(c["h"]), 12), int(c["d"]))
        sim[k] = sim.get(k, True) and c["class"] == "stable"
        rms[k] = c.get("rms_pos_err_last20_m_max")
    pred = {(round(float(c["h"]), 12), int(c["d"])): c for c in pcells}
    common = sorted(set(sim) & set(pred))
    unstable = [k for k in common if not sim[k]]
    stable = [k for k in common if sim[k]]
    def flag(c):
        if key in c:
            return bool(c[key])
        if key == "stable_switched":      # results saved before the field existed
            return bool(c["stable"] and not (c.get("jsr") and c["jsr"]["lower"] >= 1.0))
        raise KeyError(key)
    hits = [k for k in unstable if not flag(pred[k])]
    alarms = [k for k in stable if not flag(pred[k])]
    ds = sorted({k[1] for k in common})
    hs = sorted({k[0] for k in common})

    def dstar(flags, h):
        return stable_prefix({d: flags[(h, d)] for d in ds if (h, d) in flags})

    def idx(v):
        return -1 if v is None else ds.index(v)
    pflag = {k: flag(pred[k]) for k in common}
    bnd = []
    for h in hs:
        p, s_ = dstar(pflag, h), dstar({k: sim[k] for k in common}, h)
        bnd.append({"h": h, "d_star_predicted": p, "d_star_simulated": s_, "grid_steps": abs(idx(p) - idx(s_))})
    misses = [{"h": k[0], "d": k[1], "simulated": "stable" if sim[k] else "unstable",
               "predicted": "stable" if pflag[k] else "unstable", "spectral_radius": pred[k]["spectral_radius"],
               "jsr_lower": (pred[k].get("jsr") or {}).get("lower"), "simulated_rms_last20_m": rms.get(k)}
              for k in common if pflag[k] != sim[k]]
    return {"controller": controller, "key": key, "cells": len(common), "simulated_unstable": len(unstable),
            "recall": len(hits) / len(unstable) if unstable else None,
            "false_alarms": len(alarms), "false_alarm_rate": len(alarms) / len(stable) if stable else None,
            "boundary": bnd, "boundary_within_one_step": all(b["grid_steps"] <= 1 for b in bnd),
            "boundary_max_steps": max((b["grid_steps"] for b in bnd), default=0), "misses": misses}


# ------------------------------------------------------------------ along a trajectory (LTV)
def ltv_profile(scenario: Scenario, controller: str, *, every: int = 10) -> dict[str, Any]:
    """Frozen-time spectral radius of the root-free linearisation along the run the simulation
    makes (full law, the scenario's manoeuvre, jitter and noise): the loop is stepped sample by
    sample with ``run_step`` and, every ``every`` samples, the Jacobian of the root-free map is
    taken at that state and input.  A manoeuvre that drives the loop through states where the
    frozen-time rho exceeds 1 for long can destabilise a cell the hold linearisation calls stable
    (the linear test cannot see amplitude).  Returns the series and its maxima in the manoeuvre
    window and in the final hold."""
    full = build_closed_loop(apply_controller_variant(scenario, controller))
    lj = LoopJacobian.build(analysis_design(scenario, controller))
    lay = lj.layout
    seq = full.sequences()
    U = full.inputs(seq)
    z = full.initial_state(seq)
    free = np.setdiff1d(np.arange(lay.size), block_indices(lay, PASS_THROUGH))
    labels = state_labels(lay)
    t, rho, err = [], [], []
    h = scenario.controller.h
    dead_at = None
    for n in range(U.shape[1]):
        if n % every == 0 and n > lay.L:
            A = lj.jac(z, U[:, n])
            if np.all(np.isfinite(A)):
                core, dec, _ = core_states(A, free)
                rho.append(spectrum(A, core, dec, labels)["spectral_radius"])
                t.append(n * h)
                err.append(float(np.linalg.norm(lay.get(z, "x").ravel()[:3] - U[:3, n])))
        zn, out = full.run_step(z, U[:, n])
        z = np.asarray(zn).ravel()
        if z[lay.offsets["dead"][0]] > 0 or not np.all(np.isfinite(z)):
            dead_at = (n + 1) * h
            break
    t, rho = np.asarray(t), np.asarray(rho)
    ref = scenario.reference
    man = (t >= ref.t_start) & (t <= ref.t_end) if ref.kind != "hold" else np.zeros(t.size, bool)
    tail = t > (ref.t_end if ref.kind != "hold" else 0.0)
    return {"t": t.tolist(), "spectral_radius": rho.tolist(), "position_error_m": err, "diverged_at_s": dead_at,
            "max_rho_manoeuvre": float(rho[man].max()) if man.any() else None,
            "max_rho_after": float(rho[tail].max()) if tail.any() else None,
            "fraction_rho_above_1": float(np.mean(rho > 1)) if rho.size else None}
