"""The sampled plant: one period h of eqs. (1)-(2) with zero-order-hold tau (DESIGN.md section 3).

Fixed-step RK4 written as SX (code-generation friendly, fast under mapaccum); the "euler"
integrator is the one-step model (6)-(7) the predictor assumes, for exactness tests.
"""

from __future__ import annotations

import casadi as ca

from .params import VehicleParams
from .specs import PlantSpec
from .vehicle import eta_dot_expr, nu_dot_expr


def state_derivative_function(params: VehicleParams) -> ca.Function:
    """f(x, tau) = [J(eta) nu; M^{-1}(p[eta, nu] + tau)], eqs. (1)-(2) with x = [eta; nu]."""
    x, tau = ca.SX.sym("x", 12), ca.SX.sym("tau", 6)
    eta, nu = x[:6], x[6:]
    xdot = ca.vertcat(eta_dot_expr(eta, nu), nu_dot_expr(params, eta, nu, tau))
    return ca.Function("xdot", [x, tau], [xdot], ["x", "tau"], ["xdot"])


def rk4_substep_function(params: VehicleParams, dt: float) -> ca.Function:
    """One classical RK4 step of length ``dt`` of eqs. (1)-(2), tau held constant (SX)."""
    f = state_derivative_function(params)
    x, tau = ca.SX.sym("x", 12), ca.SX.sym("tau", 6)
    k1 = f(x, tau)
    k2 = f(x + dt / 2 * k1, tau)
    k3 = f(x + dt / 2 * k2, tau)
    k4 = f(x + dt * k3, tau)
    xn = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    # CSE: every RK4 stage shares one sin/cos per angle between J(eta) and g(eta)
    return ca.Function("rk4_substep", [x, tau], [ca.cse(xn)], ["x", "tau"], ["x_next"])


def plant_step_function(params: VehicleParams, h: float, spec: PlantSpec) -> ca.Function:
    """x_{n+1} = Phi_h(x_n, tau) over one sampling period with tau held constant.

    rk4: ``spec.n_sub`` classical RK4 sub-steps of length h/n_sub, as an MX chain of calls of
    one SX sub-step Function (the generated C holds one sub-step body, ~5 kB of code that stays
    in the instruction cache, instead of n_sub unrolled copies); euler: x + h f(x, tau).
    """
    if spec.integrator == "euler":
        f = state_derivative_function(params)
        x, tau = ca.SX.sym("x", 12), ca.SX.sym("tau", 6)
        return ca.Function("plant_step", [x, tau], [x + h * f(x, tau)], ["x", "tau"], ["x_next"])
    sub = rk4_substep_function(params, h / spec.n_sub)
    x, tau = ca.MX.sym("x", 12), ca.MX.sym("tau", 6)
    xn = x
    for _ in range(spec.n_sub):
        xn = sub(xn, tau)
    return ca.Function("plant_step", [x, tau], [xn], ["x", "tau"], ["x_next"])
