"""``uuvwb model``: the vehicle model card, and the evaluated terms of eqs. (1), (2), (8) at a state."""

from __future__ import annotations

import numpy as np

from ..params import PRESETS, vehicle_preset
from ..vehicle import check_attitude, vehicle_functions
from ._common import parse_vec6, print_json


def register(sub) -> None:
    p = sub.add_parser("model", help="vehicle model card and evaluated M, C, D, g, J at a state")
    p.add_argument("--vehicle", default="bluerov2_heavy", help=f"preset ({', '.join(PRESETS)})")
    p.add_argument("--eta", help="x,y,z,phi,theta,psi [m, rad] (default 0)")
    p.add_argument("--nu", help="u,v,w,p,q,r [m/s, rad/s] (default 0)")
    p.add_argument("--tau", help="X,Y,Z,K,M,N [N, Nm] (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def model_card(name: str, eta=None, nu=None, tau=None) -> dict:
    """Parameters, M and its eigenvalues, W - B, r_b - r_g, and the terms evaluated at (eta, nu, tau)."""
    P = vehicle_preset(name)
    eta = np.zeros(6) if eta is None else eta
    nu = np.zeros(6) if nu is None else nu
    tau = np.zeros(6) if tau is None else tau
    check_attitude(eta)
    f = vehicle_functions(P)
    A = lambda v: np.array(v)  # noqa: E731
    C, D, g = A(f.C(nu)), A(f.D(nu)), A(f.g(eta)).ravel()
    p8 = A(f.structured_p(eta, nu)).ravel()
    resid = float(np.max(np.abs(C @ nu + D @ nu + g + p8)))
    return {
        "vehicle": P.name, "source": P.source, "parameters": P.to_dict(),
        "M": P.M, "M_eigenvalues": np.linalg.eigvalsh(P.M), "W_minus_B": P.weight - P.buoyancy,
        "r_b_minus_r_g": P.r_b - P.r_g,
        "eta": eta, "nu": nu, "tau": tau,
        "C": C, "D": D, "g": g, "J": A(f.J(eta)),
        "nu_dot": A(f.nu_dot(eta, nu, tau)).ravel(), "eta_dot": A(f.eta_dot(eta, nu)).ravel(),
        "structured_residual": resid,
    }


def run(args) -> int:
    card = model_card(args.vehicle, parse_vec6("--eta", args.eta), parse_vec6("--nu", args.nu),
                      parse_vec6("--tau", args.tau))
    if args.json:
        print_json(card)
        return 0
    np.set_printoptions(precision=4, suppress=True, linewidth=120)
    print(f"vehicle {card['vehicle']}  ({card['source']})")
    for k in ("mass", "weight", "buoyancy", "r_g", "r_b", "quadratic_damping"):
        print(f"  {k:18s} {card['parameters'][k]}")
    print(f"  W - B              {card['W_minus_B']:.4f} N")
    print(f"  r_b - r_g          {card['r_b_minus_r_g']}")
    print(f"  eig(M)             {card['M_eigenvalues']}")
    print("M =\n", card["M"])
    print(f"at eta = {card['eta']}, nu = {card['nu']}, tau = {card['tau']}:")
    print("  g       =", card["g"])
    print("  nu_dot  =", card["nu_dot"])
    print("  eta_dot =", card["eta_dot"])
    print(f"  structured form (8) residual = {card['structured_residual']:.3g}")
    return 0
