"""The closed loop as ONE per-sample CasADi Function, iterated in chunks (``workbench.sim.native``:
the calls chained in one graph by default, ``mapaccum`` on request).

plant step (RK4, ZOH, actuator delay) + sensor link (variable delay, noise, drops) + controller
step, over a flat state vector ``z`` whose layout is :class:`StateLayout`.  Delays, noise and
drops are per-step run-time inputs, so one Function serves every delay pattern up to D_max.  The
link delivers the sample of t_{n-d} with its stamp n - d; the controller step itself decides
whether to use it (newest valid sample wins: late, non-finite, out-of-range samples and delays
beyond D_max are rejected and counted, see workbench.control.controller).  A run that diverges
(non-finite or too large a state, too large a position error), has no usable sample in time
(delay beyond D_max), hits the attitude singularity or a controller fault is frozen from that
sample on and reported, never clamped silently.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.control.allocation import allocation_function
from workbench.control.branches import sx_block
from workbench.control.controller import (ATTITUDE_SINGULAR, BAD_INPUT, DIAG_NAMES, EV_STUCK_SAMPLE, SENSOR_STUCK, ControllerConstants,
                                          N_GUARD, gain_block_norms_function, guard_initial, select_column,
                                          controller_constants, controller_step_function)
from workbench.control.saturation import WrenchLimit, wrench_limit
from workbench.control.controller import DELAY_FAULT as STATUS_DELAY_FAULT
from workbench.model.plant import plant_part_function, plant_step_function, split_hold_function
from workbench.model.thrusters import thruster_dynamics, thruster_state_size
from workbench.model.vehicle import COS_THETA_MIN
from workbench.sim.reference import reference_table
from workbench.sim.sampling import SampleSequences, apply_faults, sample_sequences
from workbench.spec.specs import Scenario
from workbench.model.vehicle import N_PHI, N_REG

# dead codes
ALIVE, DIVERGED, DELAY_FAULT, ATTITUDE_FAULT, INPUT_FAULT, SENSOR_FAULT = 0, 1, 2, 3, 4, 5
DEAD_REASONS = {DIVERGED: "diverged", DELAY_FAULT: "delay beyond D_max", ATTITUDE_FAULT: "attitude singularity",
                INPUT_FAULT: "controller fault: bad input", SENSOR_FAULT: "controller fault: sensor stuck"}
# a divergence with the pitch this close to +-90 deg (|cos theta| below it, about 2.9 deg) at t_n,
# t_{n+1} or any sample of the ATT_NEAR_WINDOW_S seconds before is named the attitude singularity
# of the zyx Euler angles (gimbal lock: roll and yaw swing and the run diverges a few seconds later)
ATT_NEAR_COS = 0.05
ATT_NEAR_WINDOW_S = 10.0


def fault_code_named(code: int, theta: np.ndarray, h: float) -> int:
    """``code`` of a run's first fault, DIVERGED renamed ATTITUDE_FAULT when the pitch ``theta``
    (the samples up to the fault) came within ATT_NEAR_COS of the singularity in the window."""
    if code != DIVERGED or theta.size == 0:
        return code
    w = max(1, int(round(ATT_NEAR_WINDOW_S / h)))
    return ATTITUDE_FAULT if np.min(np.abs(np.cos(theta[-w:]))) < ATT_NEAR_COS else code

# per-step input u_n = [ref(t_n), ref(t_{n+d_a}), ref(t_{n+d_a+1}), d_n, noise_n (12), link_n]
# (+ V_c(t_n), the ocean current in NED (3), when the scenario has a current); link_n: LINK_OK the
# sample arrives, LINK_DROP none arrives, LINK_STUCK the sample arrives reading noise_n (a stuck sensor)
LINK_OK, LINK_DROP, LINK_STUCK = 0.0, 1.0, 2.0
N_INPUT = 36 + 1 + 12 + 1
N_INPUT_CURRENT = N_INPUT + 3
OUTPUT_FIELDS = (("x", 12), ("tau", 6), ("tau_applied", 6), ("x_hat", 12), ("y", 12),
                 ("age", 1), ("new_sample", 1), ("diag", len(DIAG_NAMES)), ("dead", 1),
                 ("U_norm", N_REG), ("pos_err", 1), ("status", 1), ("events", 1))


def output_fields(n_thrusters: int = 0) -> tuple[tuple[str, int], ...]:
    """The per-step outputs; with a thruster table as the command's limit also f (thrust per
    thruster [N]: applied over the period with thruster actuators, the thrusts of tau_n with ideal
    ones) and n_sat (thrusters at a limit for tau_n)."""
    return OUTPUT_FIELDS + ((("f", n_thrusters), ("n_sat", 1)) if n_thrusters else ())


@dataclass(frozen=True)
class StateLayout:
    """Named slices of the flat closed-loop state z (column-major blocks)."""

    Ls: int   # true-state history for the sensor delay
    L: int    # controller histories
    n_f: int = 0   # thrusters (0: ideal actuators)
    d_a: int = 0   # actuator delay (the thrust history it needs)
    n_xf: int = 1  # thrust states per thruster (workbench.model.thrusters.thruster_state_size)
    frac: bool = False  # a delay in seconds: the states at t_k - f h the fractional samples are taken from

    @property
    def blocks(self) -> tuple[tuple[str, tuple[int, int]], ...]:
        L = self.L
        # x, X_hist adjacent (the sensor link gathers from both as one 12 x (Ls + 1) slice) and
        # s, y, guard in the order of the controller step's guard input (one slice of z, no copy)
        out = (("n", (1, 1)), ("x", (12, 1)), ("X_hist", (12, self.Ls)), ("s", (1, 1)), ("y", (12, 1)),
               ("guard", (N_GUARD - 13, 1)), ("tau_hist", (6, L)), ("xhat_hist", (12, L)), ("nd_hist", (12, L)), ("ref_hist", (12, L)),
               ("U", (6, N_PHI)), ("rho", (6, 1)), ("dead", (1, 1)))
        if self.frac:  # Xm_hist column j: x(t_{n-j} - f h), f the sensor delay's fraction of a period
            out += (("Xm_hist", (12, self.Ls + 1)),)
        if self.n_f:   # allocated thrusts f_{n-1-j} (actuator delay) and the thrusters' states
            out += (("f_hist", (self.n_f, max(self.d_a, 1))), ("f_act", (self.n_f, self.n_xf)))
        return out

    @property
    def offsets(self) -> dict[str, tuple[int, int, tuple[int, int]]]:
        out, o = {}, 0
        for name, shp in self.blocks:
            size = shp[0] * shp[1]
            out[name] = (o, o + size, shp)
            o += size
        return out

    @property
    def size(self) -> int:
        return sum(a * b for _, (a, b) in self.blocks)

    def unpack(self, z):
        """Dict of named blocks (symbolic or numeric)."""
        out = {}
        for name, (a, b, shp) in self.offsets.items():
            out[name] = ca.reshape(z[a:b], shp[0], shp[1])
        return out

    def span(self, z, first: str, last: str):
        """z over the consecutive blocks ``first`` .. ``last`` as one slice (in generated code a
        pointer into z, where a concatenation of the blocks would be a copy)."""
        return z[self.offsets[first][0]:self.offsets[last][1]]

    def pack(self, parts: dict) -> ca.MX:
        return ca.vertcat(*[ca.vec(parts[name]) for name, _ in self.blocks])

    def get(self, z: np.ndarray, name: str) -> np.ndarray:
        a, b, shp = self.offsets[name]
        return np.asarray(z[a:b]).reshape(shp, order="F")


def _all_below(v, bound):
    """1 when every |v_i| < bound.  NaN compares false, so NaN/inf give 0 (mmax would not:
    fmax ignores NaN)."""
    return ca.sum1(ca.fabs(v) < bound) >= v.shape[0]


def _shift_in(H, col):
    """[col, H[:, :-1]]: push a new column into a history (newest first)."""
    return ca.horzcat(col, H[:, :-1]) if H.shape[1] > 1 else col


@dataclass(frozen=True)
class ClosedLoop:
    """A built closed loop: the per-sample Function and what is needed to run it."""

    scenario: Scenario
    constants: ControllerConstants
    layout: StateLayout
    step: ca.Function
    # the controller_step and plant_step Functions composed into ``step`` (controller_step is
    # inlined there, so it is not among step.find_functions()): what the C export ships
    controller: ca.Function
    plant: ca.Function
    # the same step without the freeze after a fault, for runners that stop at the first fault
    # anyway (the chunks of workbench.sim.native): its outputs up to and including the first fault
    # equal those of ``step``; the freeze (a select over all of z) costs about 20 % of a sample
    run_step: ca.Function | None = None
    # thrusters: the allocation tau -> (f, n_sat) the controller Function includes
    allocation: ca.Function | None = None
    # what the controller step saturates its command at (workbench.control.saturation)
    limit: WrenchLimit = WrenchLimit("none")
    # a delay in seconds: the plant over a run-time fraction c of the period, the Function the step
    # integrates to the fractional sample instants (and, with an actuator fraction, to t_{n+1}):
    # the split hold (x, tau_prev, tau[, v_c], c_a, c) with ideal actuators, (x, f[, v_c], c) with
    # thrusters; what the C export ships as its plant step
    plant_fraction: ca.Function | None = None

    @property
    def n_thrusters(self) -> int:
        """Thrusts per step among the outputs (the controller step's, with a thruster table as its limit)."""
        return self.limit.n_thrusters

    @property
    def output_fields(self) -> tuple[tuple[str, int], ...]:
        return output_fields(self.n_thrusters)

    @property
    def output_slices(self) -> dict[str, slice]:
        out, o = {}, 0
        for name, size in self.output_fields:
            out[name] = slice(o, o + size)
            o += size
        return out

    @property
    def n_output(self) -> int:
        return sum(s for _, s in self.output_fields)

    def sequences(self) -> SampleSequences:
        sc = self.scenario
        return apply_faults(sample_sequences(sc.delay, sc.noise, sc.steps), sc.faults, sc.delay)

    def inputs(self, seq: SampleSequences | None = None) -> np.ndarray:
        """Per-step inputs, shape (N_INPUT, steps)."""
        sc = self.scenario
        seq = self.sequences() if seq is None else seq
        refs = reference_table(sc.reference, sc.controller.h, sc.steps, sc.delay.actuator_steps)
        cols = [refs, seq.sensor_delay[:, None], seq.noise, seq.link[:, None]]
        if sc.current.enabled:
            cols.append(sc.current.table(sc.controller.h, sc.steps))
        return np.hstack(cols).T

    def initial_state(self, seq: SampleSequences | None = None) -> np.ndarray:
        """z_0: the vehicle at (eta0, nu0), the controller holding the sample of t_0 (with noise),
        empty input history, U = U_0."""
        sc = self.scenario
        seq = self.sequences() if seq is None else seq
        x0 = np.concatenate([sc.eta0, sc.nu0])
        lay, L = self.layout, self.layout.L
        refs = reference_table(sc.reference, sc.controller.h, 1, sc.delay.actuator_steps)[0]
        parts = {"n": np.zeros((1, 1)), "x": x0[:, None], "X_hist": np.tile(x0[:, None], (1, lay.Ls)),
                 "y": (x0 + seq.noise0)[:, None], "s": np.zeros((1, 1)),
                 "guard": guard_initial(x0 + seq.noise0, 0.0)[13:, None],
                 "tau_hist": np.zeros((6, L)), "xhat_hist": np.tile(x0[:, None], (1, L)),
                 "nd_hist": np.zeros((12, L)), "ref_hist": np.tile(refs[:12, None], (1, L)),
                 "U": self.constants.U0, "rho": np.zeros((6, 1)), "dead": np.zeros((1, 1))}
        if lay.frac:
            parts["Xm_hist"] = np.tile(x0[:, None], (1, lay.Ls + 1))
        if lay.n_f:
            parts["f_hist"] = np.zeros((lay.n_f, max(lay.d_a, 1)))
            parts["f_act"] = np.zeros((lay.n_f, lay.n_xf))
        return np.concatenate([np.asarray(parts[name], dtype=float).ravel(order="F") for name, _ in lay.blocks])


def build_closed_loop(scenario: Scenario, *, allocation: dict | None = None, dead_band: bool = True) -> ClosedLoop:
    """Compose plant step, sensor link and controller step into one per-sample Function
    ``closed_loop_step(z, u) -> (z_next, out)``.  ``allocation``: keyword options of
    :func:`workbench.control.allocation.allocation_function` (the single-precision export's).
    ``dead_band=False`` leaves the thrusters' dead band out of the plant whatever the vehicle says
    (the linearised studies: the band is a jump, with no derivative at its edges and a zero one
    inside)."""
    sc = scenario
    veh = sc.vehicle_params
    D_max, d_a = sc.delay.D_max, sc.delay.actuator_steps
    veh.require_fully_actuated()
    frac = sc.delay.seconds
    f_a = sc.delay.actuator_frac
    k = controller_constants(sc.controller, veh, d_a, D_max, fractional=frac)
    thr = sc.actuators.model == "thrusters"
    n_f = len(veh.thrusters) if thr else 0
    lay = StateLayout(Ls=D_max, L=k.L, n_f=n_f, d_a=d_a, n_xf=thruster_state_size(veh) if thr else 1, frac=frac)
    cur = sc.current.enabled
    pveh = sc.plant_vehicle_params   # the plant's vehicle (a drawn one: plant.vehicle_draw); the controller's is veh
    if pveh.dead_band and thr and not dead_band:
        pveh = pveh.replace(dead_band=False)
    plant_tau = plant_step_function(pveh, sc.controller.h, sc.plant, current=cur)
    part = plant_part_function(pveh, sc.controller.h, sc.plant, current=cur) if frac else None
    plant_fraction = None
    if frac:
        plant_fraction = thruster_plant_function(pveh, part, cur) if thr else split_hold_function(part)
    limit = wrench_limit(veh, sc.actuators, allocation)
    ctrl = controller_step_function(sc.controller, veh, k, limit)
    alloc = None
    if limit.kind == "thrusters":
        alloc = allocation_function(veh, limit.weights, limit.iterations, **(allocation or {}))
    plant = thruster_plant_function(pveh, plant_tau, cur) if thr else plant_tau
    lim = sc.limits

    z, u = ca.MX.sym("z", lay.size), ca.MX.sym("u", N_INPUT_CURRENT if cur else N_INPUT)
    P = lay.unpack(z)
    ref_now, ref_a, ref_b = u[0:12], u[12:24], u[24:36]
    d, noise, link = u[36], u[37:49], u[49]
    n, x = P["n"], P["x"]
    # ---- sensor link: the sample of t_{n-d} arrives with its stamp n - d; the controller step
    # decides whether to use it (newest valid sample wins)
    cands = ca.reshape(lay.span(z, "x", "X_hist"), 12, lay.Ls + 1)   # [x, X_hist]
    stuck = link > 1.5
    f_s = None
    if frac:
        # a delay in seconds: d = k + f_s, the sample x(t_{n-k} - f_s h) (Xm_hist, integrated to
        # that instant) with the stamp n - k, the fraction carried by the predictor's horizon
        d_real = d
        d = ca.floor(d_real)
        f_s = d_real - d
        gathered = [select_column(P["Xm_hist"], d, lay.Ls + 1), select_column(cands, d, lay.Ls + 1)]
        sample = ca.if_else(f_s > 0, *gathered)
    else:
        gathered = [select_column(cands, d, lay.Ls + 1)]
        sample = gathered[0]
    cand = ca.if_else(stuck, noise, sample + noise)
    arrived = (link < 0.5) + stuck
    cand, arrived = sx_block("sensor_link", [cand, arrived], [u] + gathered)
    ref_s = select_column(ca.horzcat(ref_now, P["ref_hist"]), d, lay.L + 1)
    # ---- controller
    # inlined into this graph (the very controller_step Function, its body spliced in), so U_next
    # goes from the gain update straight into z_next without one more 540-double copy
    res = dict(zip(ctrl.name_out(), ctrl.call(
        [n, cand, d, arrived, n - d, P["tau_hist"], P["xhat_hist"], P["nd_hist"], ref_s, ref_a, ref_b, P["U"],
         P["rho"], lay.span(z, "s", "guard")] + ([f_s + f_a] if frac else []), True, False)))
    tau, U_next, x_hat, nd, rho_next = res["tau"], res["U_next"], res["x_hat"], res["nd"], res["rho_next"]
    diag, guard_next, status, events, U_norm = (res[k_] for k_ in ("diag", "guard_next", "status", "events",
                                                                    "U_norm"))
    s_new, y = guard_next[0], guard_next[1:13]    # the sample the step worked from, its stamp
    held = [u[N_INPUT:N_INPUT + 3]] if cur else []
    extra_parts, extra_out = {}, []
    # tau: the command saturated at the attainable wrench, what the predictor's history holds
    tau_store = tau
    if not thr:
        # ---- plant with the actuator delay: tau_{n-d_a} acts on [t_n, t_{n+1})
        tau_applied = tau if d_a == 0 else P["tau_hist"][:, d_a - 1]
        if f_a > 0.0:
            # a delay in seconds: tau_{n-d_a} arrives at t_n + f_a h, tau_{n-d_a-1} acts before it
            # (the zero-order hold split in two, each part integrated)
            tau_before = P["tau_hist"][:, d_a]
            x_next = plant_fraction(x, tau_before, tau_applied, *held, f_a, 1.0)
        else:
            x_next = plant(x, tau_applied, *held)
        if frac:
            # the state at t_{n+1} - f_s h, where the next fractional samples are taken
            if f_a > 0.0:
                x_mid = plant_fraction(x, tau_before, tau_applied, *held, f_a, 1.0 - f_s)
            else:
                x_mid = part(x, tau_applied, *held, 1.0 - f_s)
            extra_parts = {"Xm_hist": _shift_in(P["Xm_hist"], x_mid)}
        if limit.kind == "thrusters":
            extra_out = [res["f"], res["n_sat"]]
    else:
        # ---- thrusters: f_n of the controller step; f_{n-d_a} (through the lag) acts on [t_n, t_{n+1})
        f_cmd, n_sat = res["f"], res["n_sat"]
        f_in = f_cmd if d_a == 0 else P["f_hist"][:, d_a - 1]
        f_bar, f_act_next = thruster_dynamics(pveh, sc.controller.h, P["f_act"], f_in)
        tau_applied = ca.mtimes(ca.DM(veh.T), f_bar)
        x_next = plant(x, f_bar, *held)
        extra_parts = {"f_hist": _shift_in(P["f_hist"], f_cmd), "f_act": f_act_next}
        if frac:
            extra_parts["Xm_hist"] = _shift_in(P["Xm_hist"], plant_fraction(x, f_bar, *held, 1.0 - f_s))
        extra_out = [f_bar, n_sat]
    # ---- faults (one SX block, workbench.control.branches.sx_block)
    age = n - s_new
    new = ca.fmod(events, EV_STUCK_SAMPLE) == 0   # no rejection bit: the arriving sample was valid and used
    # the divergence check compares the squared error (smooth: norm_2 has a NaN gradient at zero
    # error, which the linearisation of this step, workbench.studies.stability, would carry)
    pos_err2 = ca.sumsqr(x[:3] - ref_now[:3])
    state_ok = _all_below(x_next, lim.max_state) * (pos_err2 < lim.max_pos_err_m ** 2)
    cos_next = ca.fabs(ca.cos(x_next[4]))
    att_ok = cos_next > COS_THETA_MIN
    near_singular = (cos_next < ATT_NEAR_COS) + (ca.fabs(ca.cos(x[4])) < ATT_NEAR_COS)
    code = ca.if_else(status == STATUS_DELAY_FAULT, DELAY_FAULT,
           ca.if_else(status == ATTITUDE_SINGULAR, ATTITUDE_FAULT,
           ca.if_else(status == SENSOR_STUCK, SENSOR_FAULT,
           ca.if_else(state_ok < 0.5, ca.if_else(near_singular > 0, ATTITUDE_FAULT, DIVERGED),
           ca.if_else(att_ok < 0.5, ATTITUDE_FAULT,
           ca.if_else(status == BAD_INPUT, INPUT_FAULT, ALIVE))))))
    dead_out = ca.if_else(P["dead"] > 0, P["dead"], code)
    # (the square root outside the block: its infinite derivative at zero error would give NaN in a
    # reverse sweep through the block, whose other outputs are differentiated)
    age, new, pos_err2, code, dead_out = sx_block("closed_loop_faults", [age, new, pos_err2, code, dead_out],
                                                  [z, u, guard_next, events, x_next, status])
    pos_err = ca.sqrt(pos_err2)
    new_parts = {"n": n + 1, "x": x_next, "X_hist": lay.span(z, "x", "X_hist")[:12 * lay.Ls], "y": y, "s": s_new,
                 "guard": guard_next[13:],
                 "tau_hist": _shift_in(P["tau_hist"], tau_store), "xhat_hist": _shift_in(P["xhat_hist"], x_hat),
                 "nd_hist": _shift_in(P["nd_hist"], nd), "ref_hist": _shift_in(P["ref_hist"], ref_now[:12]),
                 "U": U_next, "rho": rho_next, "dead": code, **extra_parts}
    z_alive = lay.pack(new_parts)
    frozen = dict(P)
    frozen["dead"] = dead_out
    z_frozen = lay.pack(frozen)
    was_dead = P["dead"] > 0
    z_next = ca.if_else(was_dead + (code > 0), z_frozen, z_alive)
    out = ca.vertcat(x, tau, tau_applied, x_hat, y, age, new, diag,
                     dead_out, U_norm, pos_err, status, events, *extra_out)
    step = ca.Function("closed_loop_step", [z, u], [z_next, out], ["z", "u"], ["z_next", "out"])
    run_step = ca.Function("closed_loop_run_step", [z, u], [z_alive, out], ["z", "u"], ["z_next", "out"])
    return ClosedLoop(scenario=sc, constants=k, layout=lay, step=step, run_step=run_step, controller=ctrl,
                      plant=plant, allocation=alloc, limit=limit, plant_fraction=plant_fraction)


def thrust_lag(vehicle, h: float, f_act, f_cmd):
    """Thrusters with first-order lags (or none) over one period with the command f_cmd held,
    f(t) = f_cmd + (f_act - f_cmd) e^{-t/T_i}: the period's mean thrust (what the plant receives as
    its zero-order-hold input: the impulse over the period is exact) and f(t + h).  The exact
    discretisation of workbench.model.thrusters (which also has von Benzon's third order)."""
    return thruster_dynamics(vehicle, h, f_act, f_cmd)


def thruster_plant_function(vehicle, plant_tau: ca.Function, current: bool) -> ca.Function:
    """``plant_step(x, f[, v_c])``: the plant driven by the thrusts, tau = T sat(f).  Inputs of
    ``plant_tau`` after (x, tau[, v_c]) are passed on (the fraction c of ``plant_part_function``:
    ``plant_step(x, f[, v_c], c)``)."""
    x, f = ca.MX.sym("x", 12), ca.MX.sym("f", len(vehicle.thrusters))
    lo, hi = vehicle.thrust_limits
    held = [ca.MX.sym("v_c", 3)] if current else []
    first = 2 + len(held)
    more = [ca.MX.sym(plant_tau.name_in(i), plant_tau.size1_in(i)) for i in range(first, plant_tau.n_in())]
    tau = ca.mtimes(ca.DM(vehicle.T), ca.fmin(ca.fmax(f, ca.DM(lo)), ca.DM(hi)))
    return ca.Function("plant_step", [x, f] + held + more, [plant_tau(x, tau, *held, *more)],
                       ["x", "f"] + (["v_c"] if current else []) + plant_tau.name_in()[first:], ["x_next"])
