"""The digital speed-gradient adaptive controller of Sections 5-8, as CasADi Functions.

Builders (pure: design in, Function out):

* ``control_law_function``  tau_n = tau_1 + tau_2, eqs. (28)-(29), (37)-(39); tau_2 a step towards
  the vertex (60) of the designed quadratic (default) or the root (40) with the fallback (60)
* ``gain_update_function``  U_{n+1} = U_n - Gamma G, eqs. (43), (50), with the gain of
  docs/controller.md, projection and leakage (Section 7.2)
* ``controller_step_function``  predictor (12)-(16) + adaptation + control law in one Function,
  with the input guards, the ``status`` output, the safe command, the stuck-sensor check and the
  command saturated at the attainable wrench (below; workbench.control.saturation)

Everything the controller computes uses M_lower and Kv_bar = M_lower^{-1} Kv; the true M and p
appear only in the ``ideal`` adaptation (analysis only).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.control.branches import call_if, keep_or_reset, sx_block
from workbench.control.functional import Q_expr, delta_Q_expr, euler_eta_next, tracking_errors
from workbench.spec.params import VehicleParams
from workbench.control.predictor import predictor_function
from workbench.control.saturation import WrenchLimit, saturation_function, saturation_parts
from workbench.spec.specs import ControllerDesign
from workbench.model.vehicle import (COS_THETA_MIN, u_star, J_expr, J_inv_expr, N_PHI, N_REG, p_expr, regressor_expr,
                                     r_expr)

# order of the diagnostics vector returned by the control law / controller step
DIAG_NAMES = ("discriminant", "fallback", "root_sign", "dQ_design", "predictor_steps",
              "delay_fault", "adapted")

# ---- guards of the controller step (shared by the simulation, the sweeps and the C export)
# status output: 0 = OK, else tau is the safe command (design.safe_command) and the reason is
STATUS_OK, BAD_INPUT, DELAY_FAULT, ATTITUDE_SINGULAR, SENSOR_STUCK = 0, 1, 2, 3, 4
STATUS_NAMES = {STATUS_OK: "OK", BAD_INPUT: "BAD_INPUT", DELAY_FAULT: "DELAY_FAULT",
                ATTITUDE_SINGULAR: "ATTITUDE_SINGULAR", SENSOR_STUCK: "SENSOR_STUCK"}
STATUS_DOC = {
    STATUS_OK: "tau is the control law's command",
    BAD_INPUT: "a reference, the guard state, rho or a computed output (x_hat, nd, tau, |U_i|) is non-finite "
               "or out of range, or the hold budget ran out after samples rejected for their values",
    DELAY_FAULT: "no usable sample: the newest valid one is beyond the predictor's reach "
                 "(age + d_a > D_max) or hold_steps consecutive steps had no valid sample, the last "
                 "arriving one rejected for its age (negative, non-integer, NaN, beyond D_max), its "
                 "stamp (late) or missing",
    ATTITUDE_SINGULAR: "the used sample's or the predicted pitch is within 0.057 deg (|cos theta| <= "
                       "ATT_COS_MIN) of +-90 deg, where J(eta) of the zyx Euler angles is singular",
    SENSOR_STUCK: "the sensor is stuck: the last stuck_samples valid samples in a row were suspect (event "
                  "STUCK_SAMPLE: frozen, or beyond the innovation bound); cleared by the next valid sample "
                  "that is not suspect",
}
# events output: bit mask of what the step saw in the arriving sample (counted in the guard state)
EV_BAD_SAMPLE, EV_LATE_SAMPLE, EV_DELAY_SPIKE, EV_NO_SAMPLE, EV_STUCK_SAMPLE, EV_SATURATED = 1, 2, 4, 8, 16, 32
EVENT_NAMES = ((EV_BAD_SAMPLE, "bad_samples"), (EV_LATE_SAMPLE, "late_samples"),
               (EV_DELAY_SPIKE, "delay_spikes"), (EV_NO_SAMPLE, "missing_samples"),
               (EV_STUCK_SAMPLE, "stuck_samples"), (EV_SATURATED, "saturated_steps"))
EVENT_DOC = {
    EV_BAD_SAMPLE: "a sample arrived with a non-finite or out-of-range entry (|y_i| > Y_LIMIT): rejected",
    EV_LATE_SAMPLE: "a sample arrived whose stamp t_s is not newer than the last valid one: rejected",
    EV_DELAY_SPIKE: "a sample arrived with a bad age (negative, non-integer, NaN, age + d_a > D_max, or "
                    "age != n - t_s): rejected",
    EV_NO_SAMPLE: "no sample arrived (new = 0)",
    EV_STUCK_SAMPLE: "a valid sample is suspect: identical in all 12 entries to the last valid one while the "
                     "last command is non-zero (frozen), or |y_i - x_hat_i(t_s)| > INNOVATION_BOUND_i for the "
                     "controller's own prediction x_hat(t_s); it is used, but the gain does not adapt from it",
    EV_SATURATED: "the law's command was beyond the attainable wrench (TAU_LIMIT_KIND): tau is the saturated "
                  "command, and the gain does not adapt from the samples that show its effect (anti-windup)",
}
# ranges every input must respect (a range test |v| <= LIMIT is false for NaN and +-inf)
Y_LIMIT = 1e6          # |y_i|: measurement [m, rad, m/s, rad/s]
REF_LIMIT = 1e6        # |ref_s|, |ref_a|, |ref_b| entries
STATE_LIMIT = 1e6      # |x_hat_i|, |nd_i|, |rho_i|, |y_last_i| (computed and stored states)
TAU_LIMIT = 1e9        # |tau_i| [N, Nm] (the computed command and tau_last)
U_LIMIT = 1e9          # Frobenius norm of every gain block U_i (6 x 6)
N_LIMIT = 2.0 ** 52    # 0 <= n, t_s, s_last <= N_LIMIT, integers
ATT_COS_MIN = COS_THETA_MIN  # |cos theta| must exceed this (1e-3: theta within 0.057 deg of +-90 deg faults)
NO_SAMPLE = -1.0e15    # s_last of a controller that has no valid sample yet (guard_initial)
# guard state: passed in as ``guard`` and returned as ``guard_next`` every step
# (n_bad_samples .. n_faults: counters; stuck_run: consecutive suspect valid samples; sat_last: the
# step index of the last saturated command, NO_SAMPLE before the first)
GUARD_FIELDS = (("s_last", 1), ("y_last", 12), ("tau_last", 6), ("hold", 1), ("n_bad_samples", 1),
                ("n_late_samples", 1), ("n_delay_spikes", 1), ("n_missing_samples", 1), ("n_faults", 1),
                ("n_stuck_samples", 1), ("n_saturated", 1), ("stuck_run", 1), ("sat_last", 1))
N_GUARD = sum(sz for _, sz in GUARD_FIELDS)


def guard_offsets() -> dict[str, slice]:
    out, o = {}, 0
    for name, sz in GUARD_FIELDS:
        out[name] = slice(o, o + sz)
        o += sz
    return out


def guard_initial(y0=None, s0: float = 0.0) -> np.ndarray:
    """The guard state to start from: holding the sample ``y0`` of stamp ``s0``, or (``y0`` None)
    no sample yet (s_last = NO_SAMPLE: DELAY_FAULT until the first valid sample arrives)."""
    g = np.zeros(N_GUARD)
    o = guard_offsets()
    g[o["sat_last"]] = NO_SAMPLE
    if y0 is None:
        g[o["s_last"]] = NO_SAMPLE
    else:
        g[o["s_last"]] = s0
        g[o["y_last"]] = np.asarray(y0, dtype=float).ravel()
    return g


def in_range(v, limit):
    """1 when every |v_i| <= limit (0 for NaN and +-inf: every comparison with NaN is false)."""
    v = ca.vec(v)
    return ca.sum1(ca.fabs(v) <= limit) >= v.shape[0]


def _or_zero(v, limit):
    """v with every entry outside [-limit, limit] (NaN, inf included) replaced by 0."""
    return ca.if_else(ca.fabs(v) <= limit, v, 0)


def gain_block_norms_function() -> ca.Function:
    """|U_i|_F for the N_REG blocks U_i (6 x 6) of U (6 x 90), as one SX Function (the MX form
    copied every block before its dot product)."""
    U = ca.SX.sym("U", 6, 6 * N_REG)
    norms = ca.vertcat(*[ca.sqrt(ca.sumsqr(U[:, 6 * i:6 * i + 6])) for i in range(N_REG)])
    return ca.Function("gain_block_norms", [U], [norms], ["U"], ["U_norm"])


@dataclass(frozen=True)
class ControllerConstants:
    """Numeric constants a controller is built from (resolved from the design and vehicle)."""

    h: float
    Kp: np.ndarray
    Kv: np.ndarray
    M_lower: np.ndarray
    U0: np.ndarray
    d_a: int
    D_max: int
    # a delay in seconds: the controller step takes the fraction of a period of the horizon as a
    # last input ``frac`` (sensor fraction + actuator fraction) and the predictor bridges it
    fractional: bool = False

    @property
    def L(self) -> int:
        """History length: the predictor needs D_max inputs, the adaptation one more step."""
        return self.D_max + 1


def initial_U(design: ControllerDesign, vehicle: VehicleParams) -> np.ndarray:
    """U(0) as the 6 x 6*15 block row [U_1 ... U_15]: zero, U* of eq. (13), or a multiple of U*."""
    if design.initial_U == "zero":
        return np.zeros((6, N_PHI))
    if design.initial_U == "ustar":
        return u_star(vehicle)
    return float(design.initial_U) * u_star(vehicle)


def controller_constants(design: ControllerDesign, vehicle: VehicleParams, d_a: int, D_max: int,
                         fractional: bool = False) -> ControllerConstants:
    return ControllerConstants(h=design.h, Kp=np.asarray(design.Kp), Kv=np.asarray(design.Kv),
                               M_lower=design.M_lower(vehicle), U0=initial_U(design, vehicle),
                               d_a=int(d_a), D_max=int(D_max), fractional=bool(fractional))


def control_law_function(design: ControllerDesign, k: ControllerConstants, *, gain_inputs: bool = False) -> ca.Function:
    """tau_n at the predicted state x_hat = [eta_n; nu_n] (at t_{n+d_a}).

    default reading (docs/controller.md, "computed torque"):
      eta~_n = eta_n - eta_r,  w_n = J_n^{-1}(-eta_r_dot + Kp eta~_n),  nu~_n = nu_n + w_n   (22)-(23)
      eta_{n+1} = eta_n + h J_n nu_n, w_{n+1} from eta~_{n+1}                                 (24)
      tau_1 = -r_n - Kv nu~_n - (M_lower/h)(w_{n+1} - w_n)                                   (29)
      a = h^2, b = 2h (I - h Kv_bar) nu~_n, c = |eta~_{n+1}|^2 - |(I - h Kp) eta~_n|^2      (37)-(39)
    literal reading (eqs. (29), (38), (39) as printed, plus -r_n):
      tau_1 = -r_n - Kv nu_n - (M_lower/h) w_{n+1},  b = 2h (I - h Kv_bar) nu_n,  c as (39)
    tau_2 = M_lower x, x the design variable of the quadratic P(x) = a|x|^2 + b^T x + c of (32):

    tau2_law = "vertex" (the default): x = -kappa b/(2a), kappa = tau2_step in (0, 1]: a step of kappa to the
      vertex of P, which is the fallback (60) (kappa = 1: (60) at every sample).  With (29),
      tau_n = -r_n - Kv nu~_n - (M_lower/h)(w_{n+1} - w_n) - (kappa/h) M_lower (I - h Kv_bar) nu~_n,
      so the designed nu~_{n+1} = (1 - kappa)(I - h Kv_bar) nu~_n and the designed polynomial is
      P = c - kappa (2 - kappa) b^T b/(4a)  (the value (61) at kappa = 1).  tau_2 is linear in
      nu~_n: no branch, no square root, so the command is Lipschitz in the predicted state; where
      the root of (40) exists, P at the vertex is below its value 0 there, so (60) never gives a
      smaller designed decrease of Delta Q than (40).  The default kappa = 0.5 halves the command's
      answer to every prediction innovation (see docs/controller.md, "Smooth commands").
    tau2_law = "root" (the chapter's law, the earlier default): the root eq. (40),
      x = -b/(2a) + sigma sqrt((b^T b - 4 a c)/6)/(2a) 1 when b^T b >= 4 a c, else the fallback
      eq. (60) x = -b/(2a); sigma from root_sign ("none": the root term left out, x = -b/(2a)).
      The root term is added equally to all six axes, is of the size of |nu~_n| and has no
      derivative at zero error, so noise and prediction jumps reach the command through it.
    Inputs: x_hat (12), ref_a (12) = [eta_r; eta_r_dot](t_{n+d_a}), ref_b (12) at t_{n+d_a+1},
    U (6 x 90), rho (6) last measured one-step residual (for root_sign = "oppose-residual").
    With ``gain_inputs`` Kp and Kv (6 x 6) are two more inputs, after rho, instead of the constants
    of ``k`` (the same expressions; for an export whose gains are parameters, e.g. the FMU).
    Outputs: tau, tau1, tau2, diag (discriminant b^T b - 4ac, fallback (1 where the root law used
    (60); always 0 for the vertex law, which has no switch), root_sign (sigma; 0 without a root
    term), dQ_design), nu_design (nu_{n+1} the controller expects), nut_design (nu~_{n+1} it expects).
    """
    h, Ml = k.h, ca.DM(k.M_lower)
    Ml_inv = ca.DM(np.linalg.inv(k.M_lower))
    if gain_inputs:
        Kp, Kv = ca.SX.sym("Kp", 6, 6), ca.SX.sym("Kv", 6, 6)
    else:
        Kp, Kv = ca.DM(k.Kp), ca.DM(k.Kv)
    Kv_bar = ca.mtimes(Ml_inv, Kv)
    I6 = ca.DM.eye(6)
    xh, ref_a, ref_b = ca.SX.sym("x_hat", 12), ca.SX.sym("ref_a", 12), ca.SX.sym("ref_b", 12)
    U, rho = ca.SX.sym("U", 6, N_PHI), ca.SX.sym("rho", 6)
    eta, nu = xh[:6], xh[6:]
    eta_t, w, nu_t = tracking_errors(eta, nu, ref_a[:6], ref_a[6:], Kp)
    eta1 = euler_eta_next(eta, nu, h)
    eta1_t, w1, _ = tracking_errors(eta1, nu, ref_b[:6], ref_b[6:], Kp)
    r = r_expr(U, eta, nu)
    a = h**2
    if design.reading == "default":
        tau1 = -r - ca.mtimes(Kv, nu_t) - ca.mtimes(Ml, w1 - w) / h
        b = 2 * h * ca.mtimes(I6 - h * Kv_bar, nu_t)
        c = ca.dot(eta1_t, eta1_t) - Q_expr(ca.mtimes(I6 - h * Kp, eta_t), ca.DM.zeros(6))
    else:
        tau1 = -r - ca.mtimes(Kv, nu) - ca.mtimes(Ml, w1) / h
        b = 2 * h * ca.mtimes(I6 - h * Kv_bar, nu)
        Jn, Jn_inv = J_expr(eta), J_inv_expr(eta)
        eta_r, eta_r_dot, eta_r1 = ref_a[:6], ref_a[6:], ref_b[:6]
        m = h * ca.mtimes(Jn, nu_t) + h * eta_r_dot + h * ca.mtimes(Kp, eta_r) - eta_r1
        c = ca.dot(m, m) + 2 * ca.dot(ca.mtimes(I6 - h * Kp, eta), m) \
            - 2 * ca.dot(nu, ca.mtimes(Jn_inv, -eta_r_dot + ca.mtimes(Kp, eta_t)))
    disc = ca.dot(b, b) - 4 * a * c
    if design.tau2_law == "vertex" or design.root_sign == "none":
        # no root term: a step of kappa towards the vertex -b/(2a) of P, the fallback (60)
        kappa = design.tau2_step if design.tau2_law == "vertex" else 1.0
        sigma, fallback = ca.SX(0.0), ca.SX(0.0)
        x = -kappa * b / (2 * a)
    else:
        if design.root_sign == "plus":
            sigma = ca.SX(1.0)
        elif design.root_sign == "minus":
            sigma = ca.SX(-1.0)
        else:
            sigma = ca.if_else(ca.sum1(rho) > 0, -1.0, 1.0)
        fallback = disc < 0
        root = ca.sqrt(ca.fmax(disc, 0) / 6) / (2 * a)
        x = -b / (2 * a) + ca.if_else(fallback, 0, sigma * root) * ca.DM.ones(6)
    tau2 = ca.mtimes(Ml, x)
    tau = tau1 + tau2
    nu_design = nu + h * ca.mtimes(Ml_inv, r + tau)
    nut_design = nu_design + w1
    dQ = Q_expr(eta1_t, nut_design) - Q_expr(eta_t, nu_t)
    diag = ca.vertcat(disc, fallback, sigma, dQ)
    gains, gain_names = ([Kp, Kv], ["Kp", "Kv"]) if gain_inputs else ([], [])
    return ca.Function("control_law", [xh, ref_a, ref_b, U, rho] + gains,
                       ca.cse([tau, tau1, tau2, diag, nu_design, nut_design]),
                       ["x_hat", "ref_a", "ref_b", "U", "rho"] + gain_names,
                       ["tau", "tau1", "tau2", "diag", "nu_design", "nut_design"])


def gamma_of_delay(design: ControllerDesign, d):
    """gamma(d) = min(gamma_max, gamma_c / (d + 1)^2): the delay-aware step (docs/controller.md)."""
    return ca.fmin(design.gamma_max, design.gamma_c / (d + 1) ** 2)


def regressor_weights(design: ControllerDesign) -> np.ndarray | None:
    """The diagonal of the weighting W (90) of the normalised gain, None for W = I.

    The regressor Phi of eq. (13) with the velocities measured in units of the scales s_j
    (``velocity_scale``), each block times its weight w_i (``gain_weights``): entry j of
    phi_7 = nu gets w_7 / s_j^2, entry j of phi_i = nu_i nu and of phi_{7+i} = |nu_i| nu gets
    w / (s_i s_j)^2, the restoring blocks phi_14, phi_15 get w_14, w_15 (docs/controller.md,
    "The gain")."""
    wb = np.asarray(design.gain_weights, dtype=float)
    s = np.asarray(design.velocity_scale, dtype=float)
    if np.all(wb == 1) and np.all(s == 1):
        return None
    quad = [1.0 / (s[i] * s) ** 2 for i in range(6)]
    per = quad + [1.0 / s ** 2] + quad + [np.ones(6), np.ones(6)]
    return np.concatenate([wb[i] * per[i] for i in range(N_REG)])


def _gain_update_expr(design: ControllerDesign, k: ControllerConstants, U, Phi, d, *, G=None, g=None):
    """U_{n+1} of eq. (50) for a full gradient G (6 x 90) or a rank-one one G = g Phi^T.

    The measured stand-in of (45) is rank one, G = -2h M_lower^{-T} e Phi^T; applying the gain to
    the factor g (6 numbers) instead of the 6 x 90 matrix saves ~3k of the loop's ~23k flops.
    The leakage U <- U - leakage (U - U_0) is folded in:
    (1 - leakage)(U + dU) + leakage U_0, the factor (1 - leakage) applied to the 6-vector (or the
    scalar) of dU, so an entry of U costs 3 operations (4 where U_0 is non-zero).
    """
    h = k.h
    MMt = ca.DM(k.M_lower @ k.M_lower.T)
    keep = 1.0 - design.leakage
    if design.gain == "normalized":
        w = regressor_weights(design)
        WPhi = Phi if w is None else Phi * ca.DM(w)
        scale = keep * gamma_of_delay(design, d) / (2 * h**2 * (1 + ca.dot(Phi, WPhi)))
        if G is None:
            dU = -ca.mtimes(scale * ca.mtimes(MMt, g), WPhi.T)
        else:
            dU = -scale * ca.mtimes(MMt, G if w is None else G * ca.repmat(ca.DM(w).T, 6, 1))
    else:
        alpha = keep * np.repeat(np.asarray(design.alpha), 6)  # alpha_i on the 6 columns of U_i
        dU = -(ca.mtimes(g, (Phi * ca.DM(alpha)).T) if G is None else G * ca.repmat(ca.DM(alpha).T, 6, 1))
    U0 = ca.DM(k.U0)
    Un = keep * U + dU                      # keep = 1 (no leakage) folds away in SX
    if design.leakage > 0:
        Un = Un + ca.sparsify(ca.DM(design.leakage * k.U0))
    if design.projection_radius > 0:
        R = design.projection_radius
        blocks = []
        for i in range(N_REG):
            Di = Un[:, 6 * i:6 * i + 6] - U0[:, 6 * i:6 * i + 6]
            nrm = ca.sqrt(ca.sumsqr(Di))
            blocks.append(U0[:, 6 * i:6 * i + 6] + Di * ca.fmin(1, R / ca.fmax(nrm, 1e-300)))
        Un = ca.horzcat(*blocks)
    return Un


def gain_update_function(design: ControllerDesign, k: ControllerConstants, *, rank_one: bool = False) -> ca.Function:
    """eq. (50): U_{n+1} = U_n - Gamma G (G the gradient matrix of eq. (45) or a stand-in).

    gain = "normalized": Gamma_n = gamma(d) M_lower M_lower^T W / (2 h^2 (1 + Phi^T W Phi)), the
      mass-scaled, weighted, normalised, delay-aware gain of docs/controller.md (W of
      ``regressor_weights``; W = I is the unweighted gain);
    gain = "paper": Gamma_i = alpha_i I (eq. (43)).
    Then leakage U <- U - leakage (U - U_0) and projection of each U_i onto the Frobenius ball of
    radius projection_radius around U_0,i (Section 7.2).
    Inputs: U, G (6 x 90) -- or, with ``rank_one``, g (6) with G = g Phi^T --, Phi (90),
    d (delay in steps).  Output: U_next.  A sample without adaptation does not call it
    (controller_step wraps the call in a short-circuit ``if_else``).
    """
    U, Phi, d = ca.SX.sym("U", 6, N_PHI), ca.SX.sym("Phi", N_PHI), ca.SX.sym("d")
    if rank_one:
        g = ca.SX.sym("g", 6)
        Un = _gain_update_expr(design, k, U, Phi, d, g=g)
        return ca.Function("gain_update_rank1", [U, g, Phi, d], [Un], ["U", "g", "Phi", "d"], ["U_next"])
    G = ca.SX.sym("G", 6, N_PHI)
    Un = _gain_update_expr(design, k, U, Phi, d, G=G)
    return ca.Function("gain_update", [U, G, Phi, d], [Un], ["U", "G", "Phi", "d"], ["U_next"])


def _measured_factor_expr(design: ControllerDesign, k: ControllerConstants, y, ref_s, xk, ndk, Kp=None):
    """(g, Phi, rho) with the stand-in gradient G = g Phi^T (see measured_gradient_function)."""
    h, Kp = k.h, ca.DM(k.Kp) if Kp is None else Kp
    MlinvT = ca.DM(np.linalg.inv(k.M_lower).T)
    Phi = regressor_expr(xk[:6], xk[6:])
    rho = y[6:] - ndk[:6]
    if design.adaptation == "residual":
        e = ndk[6:] + rho
    else:
        _, _, e = tracking_errors(y[:6], y[6:], ref_s[:6], ref_s[6:], Kp)
    return -2 * h * ca.mtimes(MlinvT, e), Phi, rho


def measured_gradient_function(design: ControllerDesign, k: ControllerConstants, *, factor: bool = False,
                               gain_inputs: bool = False) -> ca.Function:
    """Implementable stand-ins for eq. (45), which contains the unknown p (docs/controller.md).

    measured: G = -2h M_lower^{-T} nu~_delta(t_s) Phi(k)^T, the exact gradient of the step whose
              effect the newest sample shows (k = s - 1 - d_a), nu~ from the sample (23);
    residual: eq. (45) with h M_lower^{-1}(p - r) replaced by the measured one-step residual
              rho = nu_delta(t_s) - nu_design(k): G = -2h M_lower^{-T}(nu~_design(k) + rho) Phi(k)^T.
    Inputs: y (12) sample at t_s, ref_s (12) reference at t_s, x_hat_k (12), nd_k (12) =
    [nu_design; nut_design] stored at step k (with ``gain_inputs``, and Kp (6 x 6)).  Outputs: G
    (6 x 90) -- or, with ``factor``, its factor g (6), G = g Phi^T --, Phi (90), rho (6).
    """
    y, ref_s, xk, ndk = (ca.SX.sym(n, 12) for n in ("y", "ref_s", "x_hat_k", "nd_k"))
    Kp = ca.SX.sym("Kp", 6, 6) if gain_inputs else None
    g, Phi, rho = _measured_factor_expr(design, k, y, ref_s, xk, ndk, Kp)
    extra, extra_names = ([Kp], ["Kp"]) if gain_inputs else ([], [])
    if factor:
        return ca.Function("measured_gradient_factor", [y, ref_s, xk, ndk] + extra, [g, Phi, rho],
                           ["y", "ref_s", "x_hat_k", "nd_k"] + extra_names, ["g", "Phi", "rho"])
    return ca.Function("measured_gradient", [y, ref_s, xk, ndk], [ca.mtimes(g, Phi.T), Phi, rho],
                       ["y", "ref_s", "x_hat_k", "nd_k"], ["G", "Phi", "rho"])


def ideal_gradient_function(design: ControllerDesign, k: ControllerConstants, vehicle: VehicleParams) -> ca.Function:
    """eq. (44), ideal gradient: dDeltaQ/dU of the one-step functional (26) with the TRUE M and p,
    obtained by CasADi differentiation (tau_2 held fixed, as in (44)).  Analysis only.

    Inputs: x_hat (12), ref_a, ref_b (12), U, tau2 (6).  Outputs: G (6 x 90), Phi (90).
    """
    law = control_law_function(design, k)
    xh, ref_a, ref_b = ca.SX.sym("x_hat", 12), ca.SX.sym("ref_a", 12), ca.SX.sym("ref_b", 12)
    U, tau2 = ca.SX.sym("U", 6, N_PHI), ca.SX.sym("tau2", 6)
    eta, nu = xh[:6], xh[6:]
    tau1 = law(xh, ref_a, ref_b, U, ca.DM.zeros(6))[1]
    nu1 = nu + k.h * ca.mtimes(ca.DM(np.linalg.inv(vehicle.M)), p_expr(vehicle, eta, nu) + tau1 + tau2)
    dQ = delta_Q_expr(eta, nu, euler_eta_next(eta, nu, k.h), nu1, ref_a, ref_b, ca.DM(k.Kp))
    G = ca.reshape(ca.gradient(dQ, ca.vec(U)), 6, N_PHI)
    return ca.Function("ideal_gradient", [xh, ref_a, ref_b, U, tau2], [G, regressor_expr(eta, nu)],
                       ["x_hat", "ref_a", "ref_b", "U", "tau2"], ["G", "Phi"])


def gain_sq_expr(U):
    """(U_sq, U_ok) of a gain U (SX): U_sq the squared block norms |U_i|_F^2, U_ok = 1 when every
    |U_i|_F is within U_LIMIT (every U_sq_i within U_LIMIT^2, so the check needs no square root).
    The norms themselves (sqrt U_sq) are taken outside: a square root at a zero block has an
    infinite derivative, which a reverse sweep through a Function whose other outputs are
    differentiated would turn into 0 * inf = NaN."""
    U_sq = ca.vertcat(*[ca.sumsqr(U[:, 6 * i:6 * i + 6]) for i in range(N_REG)])
    return U_sq, in_range(U_sq, U_LIMIT ** 2)


def checked_gain_norms(U_sq, U_ok, U0: np.ndarray):
    """The block norms output of a checked gain (MX): sqrt U_sq where U_ok, else those of U0."""
    return ca.if_else(U_ok, ca.sqrt(U_sq), ca.DM(gain_block_norms_function()(U0)))


def adaptation_branches(design: ControllerDesign, k: ControllerConstants) -> tuple[ca.Function, ca.Function]:
    """The two branches of the measured/residual adaptation in the controller step, SX Functions
    ``(U, g, Phi, d) -> (U_next, U_sq, U_ok)``: ``gain_adaptation`` the gain update (50) from the
    stand-in gradient G = g Phi^T, ``gain_keep`` U unchanged; both with the squared block norms of
    the result in the same pass (:func:`gain_sq_expr`)."""
    U, g, Phi, d = ca.SX.sym("U", 6, N_PHI), ca.SX.sym("g", 6), ca.SX.sym("Phi", N_PHI), ca.SX.sym("d")
    names_in, names_out = ["U", "g", "Phi", "d"], ["U_next"]
    U_next = gain_update_function(design, k, rank_one=True)(U, g, Phi, d)
    return (ca.Function("gain_adaptation", [U, g, Phi, d], [U_next], names_in, names_out),
            ca.Function("gain_keep", [U, g, Phi, d], [U], names_in, names_out))


def gain_check_function() -> ca.Function:
    """``gain_check(U) -> (U_sq, U_ok)`` (SX) of :func:`gain_sq_expr`."""
    U = ca.SX.sym("U", 6, N_PHI)
    return ca.Function("gain_check", [U], list(gain_sq_expr(U)), ["U"], ["U_sq", "U_ok"])


def select_column(H, j, L):
    """H[:, j] of a dense (rows x L) MX for a symbolic integer j: one parametric gather of the
    column's nonzeros (rows adds and loads; the masked sum over L columns cost ~2 L rows ops).
    j is clamped to [0, L - 1], so the value stays finite for any j; every caller uses it only
    for j in range (the masks ``new`` / ``ok`` select it).  Shared with the closed loop's sensor link."""
    rows = H.shape[0]
    # comparisons and selects, not fmin/fmax (libm calls in C); NaN compares false and gives 0
    jc = ca.if_else(j >= 0, ca.if_else(j <= L - 1, j, L - 1), 0)
    return ca.densify(H)[ca.DM(list(range(rows))) + rows * jc]


def controller_step_function(design: ControllerDesign, vehicle: VehicleParams, k: ControllerConstants,
                             limit: WrenchLimit | None = None, *, gain_inputs: bool = False) -> ca.Function:
    """One controller sample: guards, adaptation from the newest valid sample, predictor
    (12)-(16), control law (28)-(40) with the fallback (60), safe command on a fault, the command
    saturated at the attainable wrench ``limit`` (``workbench.control.saturation``; None = no limit).

    Inputs (fixed order):
      n (step index), y (12) the sample arriving at this step, age = n - t_s its delay in steps,
      new (1 if a sample arrived at this step), t_s its time stamp (the step index of its
      measurement time), tau_hist (6 x L): column j = tau_{n-1-j};  xhat_hist (12 x L), nd_hist
      (12 x L): the predicted state and [nu_design; nut_design] stored at step n-1-j;  ref_s (12)
      reference at t_s;  ref_a, ref_b (12) references at t_{n+d_a}, t_{n+d_a+1};  U (6 x 90);
      rho (6);  guard (N_GUARD): the guard state (GUARD_FIELDS; ``guard_initial``);  with
      ``gain_inputs`` also Kp, Kv (6 x 6), the design matrices of eqs. (23), (29), as inputs
      instead of the constants of ``k`` (adaptation "ideal", which needs the true plant, excluded);
      with ``k.fractional`` (a delay in seconds) last frac, the horizon's fraction of a period
      beyond age + d_a (sensor fraction + actuator fraction, in [0, 2), else BAD_INPUT).
    Outputs: tau (6) the command (saturated: push it into tau_hist), then, with a thruster table
      as the limit, f (thrust per thruster, within its limits, tau = T f where saturated) and
      n_sat (thrusters at a limit); U_next (6 x 90), x_hat (12), nd (12) to store, rho_next (6),
      diag (len(DIAG_NAMES)), guard_next (N_GUARD), status (0 = OK, else STATUS_NAMES),
      events (bit mask, EVENT_NAMES), U_norm (N_REG) the block norms of U_next, tau_law (6) the
      law's command before saturation (or the safe command on a fault).

    Guards: an arriving sample is used only when every |y_i| <= Y_LIMIT, its age is a
    non-negative integer with age + d_a <= D_max and age = n - t_s, and its stamp is newer than
    the last valid one; otherwise it is rejected and counted (``events``), and the controller
    keeps predicting from the last valid sample (stored in the guard state) -- for at most
    ``design.hold_steps`` consecutive steps without a valid sample and while age + d_a <= D_max;
    then status DELAY_FAULT (or BAD_INPUT if the last arriving sample was rejected for its
    values).  References, rho, the guard state and every computed output are range-tested
    (BAD_INPUT); the predicted attitude near theta = +-90 deg is ATTITUDE_SINGULAR.  On any
    status != 0: tau = the last valid tau (safe_command "hold") or 0 ("zero"); U_next, x_hat, nd,
    rho_next and guard_next are finite (a gain with a block norm beyond U_LIMIT is reset to U(0)).
    Never NaN.  For a valid input the numbers equal those of the unguarded step bit for bit.

    Adaptation ``measured``/``residual`` happens when a valid sample arrives whose producing step
    k = s - 1 - d_a >= 0 is in the history, before the control law; ``ideal`` after it.

    Stuck sensor (``design.stuck_samples`` k > 0): a valid sample is suspect when it equals the
    last valid one in all 12 entries while the last command is non-zero (frozen), or when some
    |y_i - x_hat_i(t_s)| exceeds ``design.innovation_bound`` (x_hat(t_s) the prediction this
    controller made for the sample's time, xhat_hist column age + d_a - 1); event STUCK_SAMPLE, no
    adaptation from it; k suspect valid samples in a row: status SENSOR_STUCK (safe command), until
    a valid sample that is not suspect.  Anti-windup (``design.anti_windup = "freeze"``): no
    adaptation from a sample whose producing step k or a later one had a saturated command
    (guard sat_last >= k), and for ``ideal`` none at a saturated step.  On a fault the safe
    command is saturated too.  Where nothing saturates and no sample is suspect the outputs equal
    those of the step without these checks bit for bit.
    """
    L, d_a = k.L, k.d_a
    limit = limit or WrenchLimit("none")
    saturate = saturation_function(limit)
    if gain_inputs and design.adaptation == "ideal":
        raise ValueError("gain inputs: the ideal adaptation (analysis only) is built with constant gains")
    law = control_law_function(design, k, gain_inputs=gain_inputs)
    pred = predictor_function(k.M_lower, k.h, k.D_max, k.fractional)
    upd = gain_update_function(design, k)
    S = ca.MX.sym
    n, y, age, new, t_s = S("n"), S("y", 12), S("age"), S("new"), S("t_s")
    Th, Xh, NDh = S("tau_hist", 6, L), S("xhat_hist", 12, L), S("nd_hist", 12, L)
    ref_s, ref_a, ref_b = S("ref_s", 12), S("ref_a", 12), S("ref_b", 12)
    U, rho, G = S("U", 6, N_PHI), S("rho", 6), S("guard", N_GUARD)
    gains = [S("Kp", 6, 6), S("Kv", 6, 6)] if gain_inputs else []
    go = guard_offsets()
    s_last, y_last, tau_last, hold = G[go["s_last"]], G[go["y_last"]], G[go["tau_last"]], G[go["hold"]]
    stuck_run, sat_last = G[go["stuck_run"]], G[go["sat_last"]]
    hold_max = k.D_max if design.hold_steps == "auto" else int(design.hold_steps)
    # the guards are written in MX and generated as SX blocks (workbench.control.branches.sx_block)
    # between the calls: the gathers, the adaptation, the predictor, the control law, the saturation
    # a delay in seconds: the horizon (T_s + T_a) / h also holds the fractions of a period, the
    # sensor's and the actuator's (each in [0, 1)): frac in [0, 2)
    frac = S("frac") if k.fractional else None
    prim = [n, y, age, new, t_s, Xh, NDh, ref_s, ref_a, ref_b, rho, G] + ([frac] if k.fractional else [])
    # the prediction this controller made for t_s (innovation check): xhat_hist column age + d_a - 1
    jp = age + d_a - 1
    x_pred = select_column(Xh, jp, L) if design.stuck_samples > 0 and not isinstance(design.innovation_bound, str) \
        else ca.MX.zeros(12)
    # ---- input checks (range tests: false for NaN and inf)
    n_ok = (n >= 0) * (n <= N_LIMIT) * (ca.floor(n) == n)
    # y_last and tau_last are tested at their own (smaller) limits, the rest of the state at N_LIMIT
    g_rest = ca.vertcat(s_last, G[go["hold"].start:])
    guard_ok = in_range(g_rest, N_LIMIT) * (s_last <= n) * in_range(y_last, STATE_LIMIT) \
        * in_range(tau_last, TAU_LIMIT) * (hold >= 0) * (stuck_run >= 0)
    in_ok = n_ok * guard_ok * in_range(ca.vertcat(ref_s, ref_a, ref_b), REF_LIMIT) * in_range(rho, STATE_LIMIT)
    if frac is not None:
        in_ok = in_ok * (frac >= 0) * (frac < 2)
    # ---- the arriving sample
    arrived = new > 0.5
    y_ok = in_range(y, Y_LIMIT)
    age_ok = (age >= 0) * (ca.floor(age) == age) * (age + d_a <= k.D_max) * (n - age == t_s)
    order_ok = t_s > s_last
    valid = arrived * y_ok * age_ok * order_ok * in_ok
    ev_bad = arrived * (1 - y_ok)
    ev_spike = arrived * y_ok * (1 - age_ok)
    ev_late = arrived * y_ok * age_ok * (1 - order_ok)
    events = EV_BAD_SAMPLE * ev_bad + EV_LATE_SAMPLE * ev_late + EV_DELAY_SPIKE * ev_spike \
        + EV_NO_SAMPLE * (1 - arrived)
    # ---- stuck sensor: a valid sample frozen at the last one while commanding, or far from the
    # controller's own prediction for its time
    tau_prev = _or_zero(tau_last, TAU_LIMIT)
    suspect = ca.MX(0)
    if design.stuck_samples > 0:
        commanding = ca.sum1(ca.fabs(tau_prev) > 0) > 0
        frozen = (ca.sum1(y == y_last) >= 12) * commanding
        if isinstance(design.innovation_bound, str):
            suspect = valid * frozen
        else:
            has_pred = (jp >= 0) * (jp <= L - 1) * (n - 1 - jp >= 0)
            beyond = ca.sum1(ca.fabs(y - x_pred) > ca.DM(design.innovation_bound)) > 0
            suspect = valid * ((frozen + has_pred * beyond) > 0)
    stuck_run_next = ca.if_else(valid, ca.if_else(suspect, stuck_run + 1, 0), stuck_run)
    stuck = (stuck_run_next >= design.stuck_samples) if design.stuck_samples > 0 else ca.MX(0)
    y_u = ca.if_else(valid, y, y_last)            # the sample the step works from
    s_u = ca.if_else(valid, t_s, s_last)
    age_u = n - s_u
    hold_next = ca.if_else(valid, 0, hold + 1)
    N = age_u + d_a if frac is None else age_u + d_a + frac
    horizon_ok = (N <= k.D_max) * (hold_next <= hold_max)
    if not design.predictor:
        N = 0 * N
    # the adaptation learns from a sample that is not suspect and, with the anti-windup, whose
    # producing step k = n - 1 - (age + d_a) and the steps after it had no saturated command
    learn = 1 - suspect
    if design.anti_windup == "freeze":
        learn = learn * (sat_last < n - 1 - (age_u + d_a))
    j = age_u + d_a  # history index of step k = s - 1 - d_a
    ok = valid * (n - age_u - 1 - d_a >= 0) * (j <= L - 1)
    ok_learn = ok * learn
    pre = [in_ok, arrived, valid, ev_bad, ev_spike, ev_late, events, tau_prev, suspect, stuck_run_next, stuck,
           y_u, s_u, hold_next, N, horizon_ok, j, ok, ok_learn]
    pre = sx_block("controller_guards", pre, prim + [x_pred])
    (in_ok, arrived, valid, ev_bad, ev_spike, ev_late, events, tau_prev, suspect, stuck_run_next, stuck,
     y_u, s_u, hold_next, N, horizon_ok, j, ok, ok_learn) = pre
    U_cur, rho_next, adapted, checked = U, rho, ca.MX(0), None
    if design.adaptation in ("measured", "residual"):
        grad = measured_gradient_function(design, k, factor=True, gain_inputs=gain_inputs)
        g, Phi, rho_m = grad(y_u, ref_s, select_column(Xh, j, L), select_column(NDh, j, L), *gains[:1])
        # the gain update runs only where ok (skipped without a new sample)
        U_cur = call_if("adaptation", ok_learn, *adaptation_branches(design, k), [U, g, Phi, j])[0]
        rho_next = ca.if_else(ok_learn, rho_m, rho)
        adapted = ok_learn
    elif design.root_sign == "oppose-residual":
        grad = measured_gradient_function(design.replace(adaptation="measured"), k, factor=True,
                                          gain_inputs=gain_inputs)
        _, _, rho_m = grad(y_u, ref_s, select_column(Xh, j, L), select_column(NDh, j, L), *gains[:1])
        rho_next = ca.if_else(ok, rho_m, rho)
    # predictor_U = "ustar" (analysis only): the chain knows the plant's p through U*
    x_hat = pred(y_u, Th[:, :k.D_max], N, U_cur if design.predictor_U == "adaptive" else ca.DM(u_star(vehicle)))
    tau, _tau1, tau2, dg, nu_d, nut_d = law(x_hat, ref_a, ref_b, U_cur, rho_next, *gains)
    U_next = U_cur
    if design.adaptation == "ideal":
        sat_law = saturate(tau)[3]   # ideal (analysis only): no adaptation at a saturated step
        G_, Phi = ideal_gradient_function(design, k, vehicle)(x_hat, ref_a, ref_b, U_cur, tau2)
        adapted = (1 - sat_law) if design.anti_windup == "freeze" else ca.MX(1)
        Us, Gs, Ps, Ns = ca.MX.sym("U", 6, N_PHI), ca.MX.sym("G", 6, N_PHI), ca.MX.sym("Phi", N_PHI), ca.MX.sym("N")
        U_next = call_if("ideal_adaptation", adapted, ca.Function("ideal_update", [Us, Gs, Ps, Ns], [upd(Us, Gs, Ps, Ns)]),
                         ca.Function("ideal_keep", [Us, Gs, Ps, Ns], [Us]), [U_cur, G_, Phi, N])[0]
    nd = ca.vertcat(nu_d, nut_d)
    U_sq, U_ok = gain_check_function()(U_next)
    # the gain stored: U_next, or U(0) where a block norm is beyond U_LIMIT (a branch)
    U_out = call_if("gain_store", U_ok, *keep_or_reset("gain_store", (6, N_PHI), k.U0), [U_next])[0]
    U_norm_out = checked_gain_norms(U_sq, U_ok, k.U0)
    # ---- status and the safe command (one SX block), then the saturation
    law_out = [x_hat, tau, dg, nu_d, nut_d, rho_next, U_ok, adapted]
    x_ok = in_range(x_hat, STATE_LIMIT)
    # the used sample, and the prediction where it is finite (a NaN x_hat is BAD_INPUT, not attitude)
    att_bad = (ca.fabs(ca.cos(y_u[4])) <= ATT_COS_MIN) + x_ok * (ca.fabs(ca.cos(x_hat[4])) <= ATT_COS_MIN)
    out_ok = in_range(tau, TAU_LIMIT) * in_range(nd, STATE_LIMIT) * in_range(rho_next, STATE_LIMIT) * U_ok
    status = ca.if_else(in_ok < 0.5, BAD_INPUT,
             ca.if_else(horizon_ok < 0.5, ca.if_else(ev_bad > 0.5, BAD_INPUT, DELAY_FAULT),
             ca.if_else(stuck > 0.5, SENSOR_STUCK,
             ca.if_else(att_bad > 0.5, ATTITUDE_SINGULAR,
             ca.if_else(x_ok < 0.5, BAD_INPUT,
             ca.if_else(out_ok < 0.5, BAD_INPUT, STATUS_OK))))))
    fault = status > 0
    tau_safe = tau_prev if design.safe_command == "hold" else ca.DM.zeros(6)
    tau_cmd = ca.if_else(fault, tau_safe, tau)
    mid_in = prim + pre + law_out
    if limit.kind == "thrusters":
        # the saturation's test (the pseudo-inverse thrusts f0 and whether they are within the
        # limits) in the status block; the allocation runs only where they are not
        sat_test, sat_free, sat_alloc = saturation_parts(limit)
        f0, inside = sat_test(tau_cmd)
        status, fault, tau_cmd, f0, inside = sx_block("controller_status", [status, fault, tau_cmd, f0, inside],
                                                      mid_in)
        tau_out, f_out, n_sat, saturated = call_if("saturation", inside, sat_free, sat_alloc, [tau_cmd, f0])
    else:
        status, fault, tau_cmd = sx_block("controller_status", [status, fault, tau_cmd], mid_in)
    if limit.kind == "none":
        tau_out, f_out, n_sat, saturated = tau_cmd, None, None, ca.MX(0)
    elif limit.kind == "box":
        tau_out, f_out, n_sat, saturated = saturate(tau_cmd)
    # ---- the outputs (one SX block)
    # the designed nu_{n+1} of the command sent (nd is linear in tau; + 0 where nothing saturates)
    dnu = ca.mtimes(ca.DM(k.h * np.linalg.inv(k.M_lower)), tau_out - tau_cmd) if limit.kind != "none" else 0
    x_hat_out = ca.if_else(fault, _or_zero(y_u, STATE_LIMIT), x_hat)
    nd_out = ca.if_else(fault, ca.DM.zeros(12), nd + ca.vertcat(dnu, dnu) if limit.kind != "none" else nd)
    rho_out = ca.if_else(fault, _or_zero(rho, STATE_LIMIT), rho_next)
    counts = G[go["n_bad_samples"].start:go["n_saturated"].stop]
    counts_next = counts + ca.vertcat(ev_bad, ev_late, ev_spike, 1 - arrived, fault, suspect, saturated)
    s_next = ca.if_else(in_ok, s_u, NO_SAMPLE)
    y_store = _or_zero(y_u, STATE_LIMIT)   # y_u itself wherever in_ok (y and y_last range-tested)
    guard_next = ca.vertcat(s_next, y_store, ca.if_else(fault, tau_prev, tau_out),
                            ca.if_else(in_ok, hold_next, 0), _or_zero(counts_next, N_LIMIT),
                            ca.if_else(in_ok, stuck_run_next, 0),
                            ca.if_else(in_ok * saturated, n, ca.if_else(in_ok, sat_last, NO_SAMPLE)))
    events = events + EV_STUCK_SAMPLE * suspect + EV_SATURATED * saturated
    diag = ca.vertcat(ca.if_else(fault, _or_zero(dg, 1e300), dg), _or_zero(N, N_LIMIT), status == DELAY_FAULT,
                      adapted)
    sat_out = [tau_out, saturated] if limit.kind != "none" else []
    x_hat_out, nd_out, rho_out, guard_next, events, diag = sx_block(
        "controller_outputs", [x_hat_out, nd_out, rho_out, guard_next, events, diag],
        mid_in + [status, fault, tau_cmd] + sat_out, unless=fault,
        given=((fault, 0), (status, 0), (in_ok, 1)) + (((y_store, y_u),) if Y_LIMIT <= STATE_LIMIT else ()))
    thr_out, thr_names = ([f_out, n_sat], ["f", "n_sat"]) if limit.kind == "thrusters" else ([], [])
    return ca.Function(
        "controller_step",
        [n, y, age, new, t_s, Th, Xh, NDh, ref_s, ref_a, ref_b, U, rho, G] + gains + ([frac] if k.fractional else []),
        [tau_out] + thr_out + [U_out, x_hat_out, nd_out, rho_out, diag, guard_next, status, events, U_norm_out,
                               tau_cmd],
        ["n", "y", "age", "new", "t_s", "tau_hist", "xhat_hist", "nd_hist", "ref_s", "ref_a", "ref_b", "U", "rho",
         "guard"] + (["Kp", "Kv"] if gain_inputs else []) + (["frac"] if k.fractional else []),
        ["tau"] + thr_names + ["U_next", "x_hat", "nd", "rho_next", "diag", "guard_next", "status", "events",
                               "U_norm", "tau_law"])
