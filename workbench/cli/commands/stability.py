"""``uuvwb stability``: spectral radius of the linearised closed loop over h x d, with the delay
boundaries d*(h), h*(d) next to the h_max of the design conditions (55)-(57)."""

from __future__ import annotations

import argparse
from pathlib import Path

from workbench.base.progress import Progress
from workbench.base.records import plain
from workbench.cli.commands._common import (add_out_options, delay_lists, float_arg, int_arg, parse_list,
                                            parse_m_lower, print_json)
from workbench.control.variants import CONTROLLER_VARIANTS
from workbench.spec.scenario import load_scenario
from workbench.studies.stability import MEASURE_SAMPLES, StabilityPlan, run_stability

JSON_FIELDS = """\
JSON, per cell (--json, DIR/stability.json; docs/stability.md):
  spectral_radius, margin, stable    rho of the linearisation at `operating_point`, 1 - rho, rho < 1
  operating_point                    "fixed point" (U constant) or "leakage fixed point" (adaptive, leakage)
  certified, certificate             a proof of local exponential stability at that point (true), not
                                     proved (false: rho >= 1, LMI infeasible), no method applies (null);
                                     certificate.method: "indirect" (smooth law) or "sector LMI" (root law)
  spectral_radius_U_frozen           the same point with U held (adaptive laws)
  measured_rho                       with --compare-sweep: the largest Lyapunov exponent along the
                                     cell's simulated run, beside the predicted spectral_radius
  adaptive laws:
  operating_points                   one entry per point: "leakage fixed point", "end of run, U frozen",
                                     "end of run, adaptation on" (U at the end of a run of the cell's
                                     scenario), each with U_norm, spectral_radius and, where U is a
                                     state, spectral_radius_loop and leakage_floor_modes
  spectral_radius_loop               rho of the loop's own modes, the leakage floor (entries of U at
                                     exactly 1 - sigma) split off
  leakage                            time_constant_s = -h/ln(1 - sigma), time_to_fraction_s (the
                                     end-of-run excess |U - U_fp| to 10 %), time_to_fixed_point_s
                                     (|U - U_fp| to 10 % of |U_fp|)
  jsr                                jitter bounds; jsr.certified: the same proof for every admissible
                                     delay pattern
  ms_spectral_radius, mean_square    a random link (or --mean-square): the loop as a Markov jump linear
                                     system under the scenario's delay distribution (pmf, uniform or
                                     constant) and losses (Bernoulli or Gilbert-Elliott): the radius of its
                                     second-moment operator (mean-square stable iff < 1; rho^2 for a
                                     constant delay without losses); mean_square: modes, states,
                                     reduction, method, wall_time_s (null for a deterministic link without
                                     --mean-square, with --no-mean-square or with --delay-s)
  with --compare-sweep:              stable_share (share of the cell's seeds whose class is stable), seeds;
                                     the summary's mean_square_agreement: predicted_stable_cells,
                                     predicted_stable_min_share, all_fail_cells, all_fail_predicted_unstable,
                                     false_alarms, holds; per cell ms_time_constant_s (2 h / -ln of
                                     the error-visible radius: ms_spectral_radius_U_frozen for a law
                                     that adapts, else ms_spectral_radius; ms_settling_radius_of says
                                     which), ms_settling_time_s (its time to bring the error the
                                     manoeuvre leaves, e_start_over_tol, down to the acceptance
                                     tolerance), ms_settles (predicted to settle: mean-square stable
                                     and settled between the end of the reference motion and the
                                     acceptance window), and the summary's settling_agreement: the same
                                     rules for ms_settles, with its budget (e0_over_tol, available_s)
  ms_spectral_radius_U_frozen        adaptive laws: the mean-square radius with U held at the
                                     operating point (the loop that moves the position/attitude error)
  manoeuvre                          cells mean-square stable, a moving reference: log_growth (ln G,
                                     the frozen-time growth sum_k n_k ln rho(t_k) along the nominal
                                     run of the motion, U frozen for an adaptive law), max_rho,
                                     fraction_rho_above_1, t, spectral_radius, jacobians, wall_time_s
  region (--region)                  cells certified by the indirect method: radius_position_m, radius_attitude_rad (the
                                     largest displacement of the vehicle, in every copy the loop keeps,
                                     inside the level set), level, rigour ("estimate": sampled;
                                     "rigorous": an interval bound, --region-rigorous, d = 0 and U
                                     fixed only), estimate{...}, rigorous{...}
"""

MARGIN_FLAGS = {"--margin-max-delay-s": 4.0, "--margin-points": 6, "--margin-tol-s": 0.005, "--margin-spread-tol": 0.02,
                "--margin-loss-tol": 0.005, "--margin-ms-states": 2000, "--no-link-margins": False}
MAX_SDP_TIME_S = 86_400.0   # a day per cell: a finite budget is what makes the bisection stop
MAX_CELLS = 20_000          # controllers x h x d of one study (each cell is a Newton solve and a Jacobian)
GRID = "uuvwb stability --scenario paper-hold --h 0.02,0.05,0.1,0.2,0.3 --delay-steps 0,1,2,3,5,8"


def register(sub) -> None:
    p = sub.add_parser("stability", help="linearised closed loop: spectral radius and delay boundaries over h x d",
                       description="For each controller and h, one Jacobian Function of the one-sample closed-loop "
                                   "map (the Function the simulation runs; d is data); for each d the fixed point "
                                   "under a hold reference with constant delay (Newton), the spectral radius rho "
                                   "of the linearisation with the tau_2 root of eq. (40) left out, its margin "
                                   "1 - rho, the dominant mode, and the boundaries d*(h), h*(d) next to h_max of "
                                   f"(55)-(57).  Example: {GRID}",
                       epilog=JSON_FIELDS, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="paper-hold")
    p.add_argument("--h", default="0.02,0.05,0.1,0.2,0.3", help="sampling periods [s]")
    p.add_argument("--delay-steps", default=None, help="constant sensor delays d [samples] (default 0,1,2,3,5,8)")
    ms = p.add_mutually_exclusive_group()
    ms.add_argument("--mean-square", dest="mean_square", action="store_const", const=True, default=None,
                    help="every cell gets ms_spectral_radius: the loop as a Markov jump linear system under the "
                         "scenario's delay distribution and losses (docs/delays.md; on by default when the link is "
                         "random: a uniform or pmf delay, or losses; ~1-5 s a cell)")
    ms.add_argument("--no-mean-square", dest="mean_square", action="store_const", const=False,
                    help="no ms_spectral_radius, also with a random link")
    mv = p.add_mutually_exclusive_group()
    mv.add_argument("--manoeuvre", dest="manoeuvre", action="store_const", const=True, default=None,
                    help="every cell mean-square stable gets manoeuvre: the frozen-time growth of a perturbation "
                         "along the nominal run (no noise, no jitter) of the reference motion, which the settling "
                         "prediction starts from (docs/stability.md; on by default when the reference moves and the "
                         "cells get a mean-square radius; ~5-60 s a cell)")
    mv.add_argument("--no-manoeuvre", dest="manoeuvre", action="store_const", const=False,
                    help="no manoeuvre growth: the settling prediction starts from the initial error alone")
    p.add_argument("--margins", action="store_true",
                   help="margins instead of the map: per controller and h the delay margin T_d* [s] (the largest "
                        "constant sensor delay with rho < 1, bisected over the continuous delay), and per cell of "
                        "--delay-steps (default: the scenario's sensor delay) the jitter and loss margins (the "
                        "largest spread and loss for which the cell stays mean-square stable; seconds a cell); "
                        "DIR/margins.json and margins.png with --out (docs/delays.md)")
    p.add_argument("--margin-max-delay-s", type=float_arg(0.0, 60.0, min_open=True),
                   default=MARGIN_FLAGS["--margin-max-delay-s"], metavar="S",
                   help="with --margins: the largest delay the delay margin's bracket grows to [s] (default 4)")
    p.add_argument("--margin-points", type=int_arg(2, 100),
                   default=MARGIN_FLAGS["--margin-points"], metavar="N",
                   help="with --margins: coarse intervals scanned before the bisection (default 6; the delay "
                        "margin scans N + 2)")
    p.add_argument("--margin-tol-s", type=float_arg(1e-6, 1.0),
                   default=MARGIN_FLAGS["--margin-tol-s"], metavar="S",
                   help="with --margins: resolution of the delay margin [s] (default 0.005)")
    p.add_argument("--margin-spread-tol", type=float_arg(1e-6, 0.5),
                   default=MARGIN_FLAGS["--margin-spread-tol"], metavar="X",
                   help="with --margins: resolution of the jitter margin (periods of amplitude, or the pmf's factor; "
                        "default 0.02)")
    p.add_argument("--margin-loss-tol", type=float_arg(1e-6, 0.5),
                   default=MARGIN_FLAGS["--margin-loss-tol"], metavar="X",
                   help="with --margins: resolution of the loss margin (probability, or the factor on a "
                        "Gilbert-Elliott link's losses; default 0.005)")
    p.add_argument("--margin-ms-states", type=int_arg(1, 5000),
                   default=MARGIN_FLAGS["--margin-ms-states"], metavar="N",
                   help="with --margins: jitter and loss margins only for cells whose reduced loop has at most N "
                        "states (default 2000: the case study's adaptive law has 906, 8-34 s a cell on the exact block "
                        "reduction)")
    p.add_argument("--no-link-margins", action="store_true",
                   help="with --margins: the delay margin only (seconds a controller and h)")
    p.add_argument("--delay-s", default=None, metavar="LIST",
                   help="constant sensor delays T_d in seconds, any real >= 0, instead of --delay-steps (a map over "
                        "physical (h, T_d); the fraction of a period is data of one Function per h)")
    p.add_argument("--controller", default="fixed-zero,fixed-ustar,default",
                   help=f"comma-separated, from {', '.join(CONTROLLER_VARIANTS)}")
    p.add_argument("--m-lower", default=None, metavar="M_LOWER",
                   help="the design's M_lower: M, M_RB or a scale of M in (0, 1] (default: the scenario's), as "
                        "uuvwb sweep --m-lower with one value")
    p.add_argument("--gain-scale", type=float_arg(0.0, 1e6, min_open=True), default=None,
                   help="adaptation gain x factor (alpha of paper-gain, gamma(d) of the default gain), as uuvwb sweep")
    p.add_argument("--jsr-length", type=int_arg(0, 8), default=None,
                   help="product length of the jitter bounds (default: 4 when the scenario's delay jitters)")
    p.add_argument("--jsr-sdp", choices=("auto", "always", "off"), default="auto",
                   help="the jitter's sufficient upper bound (graph-dependent quadratic Lyapunov functions by SDP on "
                        "the exact block reduction): auto = where the necessary lower bound is < 1 (default)")
    p.add_argument("--jsr-sdp-states", type=int_arg(1, 200), default=32, metavar="N",
                   help="largest reduced block the SDP is run on (default 32)")
    p.add_argument("--jsr-sdp-time", type=float_arg(0.0, MAX_SDP_TIME_S, min_open=True), default=60.0, metavar="S",
                   help="time budget of the SDP bisection per cell [s] (default 60; the bound so far is kept)")
    p.add_argument("--no-certificate", action="store_true",
                   help="skip the sector LMI certificate of the tau_2 root (root laws; a smooth law's certificate, "
                        "Lyapunov's indirect method, costs nothing and is always given)")
    p.add_argument("--region", action="store_true",
                   help="cells certified by the indirect method (smooth laws): a region of attraction, the largest "
                        "level of the quadratic Lyapunov "
                        "function V = e'Pe of the linearisation on which the full one-sample map decreases V "
                        "(sampled: an estimate), as radii in m and rad (4-15 s a cell)")
    p.add_argument("--region-rigorous", action="store_true",
                   help="with --region: also the rigorous bound (interval arithmetic on CasADi's Jacobian graph) "
                        "where the map is the plant and the law alone (d = 0, U fixed); ~2 min a cell")
    p.add_argument("--no-end-of-run", action="store_true",
                   help="adaptive laws: linearise only at the leakage fixed point, not also at the end of a run of "
                        "each cell's scenario (U frozen / adaptation on); saves one run and one fixed point a cell")
    p.add_argument("--compare-sweep", default=None, metavar="DIR",
                   help="a sweep folder (uuvwb sweep --out DIR) on the same grid: score the prediction against its "
                        "cells (recall of the simulated-unstable cells, false alarms, boundary d*(h)) and, with --out, "
                        "draw the predicted boundary over the simulated cells (DIR_OUT/stability_map.png)")
    p.add_argument("--explain-misses", action="store_true",
                   help="with --compare-sweep: for each cell predicted stable but simulated unstable, the frozen-time "
                        "rho along the simulated run (LTV linearisation; a manoeuvre can destabilise a cell the hold "
                        "linearisation calls stable)")
    p.add_argument("--no-measure", action="store_true",
                   help="with --compare-sweep: skip the measured rho (the largest Lyapunov exponent along each "
                        "cell's simulated run, measured_rho beside spectral_radius)")
    p.add_argument("--measure-samples", type=int, default=MEASURE_SAMPLES, metavar="N",
                   help=f"with --compare-sweep: samples of the run the measured rho is taken over (the last N, "
                        f"the second half scored; default {MEASURE_SAMPLES})")
    add_out_options(p, default_help=" for stability.json (and stability_map.png, stability_rho.png with "
                                    "--compare-sweep)")
    p.add_argument("--jobs", type=int_arg(1, 1024), default=1, metavar="N",
                   help="worker processes for the cells (each (controller, h) group on one) and for the measured "
                        "rho of --compare-sweep (each closed-loop Function on one); the same numbers as with 1")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--vehicle", default=None,
                   help="override the scenario's vehicle: a preset name or a vehicle file (*.toml)")
    p.add_argument("--vehicle-samples", type=int_arg(1, 1000), default=None, metavar="N",
                   help="linearise every cell on N plants drawn from the vehicle's [uncertainty] table (Latin "
                        "hypercube), the controller designed for the nominal vehicle; prints per cell how many "
                        "are stable (rho < 1); not with --out, --compare-sweep or --region")
    p.add_argument("--vehicle-seed", type=int_arg(0, 2**31 - 1), default=0, metavar="S",
                   help="seed of the vehicle draws (default 0, as uuvwb sweep's: the same vehicles)")
    p.set_defaults(func=run)


def run_vehicle_samples(args, base, plan) -> int:
    """--vehicle-samples N: the study once per drawn plant (plant.vehicle_draw, the controller's
    design nominal); per cell the drawn vehicles predicted stable (rho < 1) and their rho."""
    from types import SimpleNamespace

    from workbench.base.errors import SpecError
    from workbench.studies.sweep import vehicle_draws
    for flag, given in (("--out", args.out), ("--compare-sweep", args.compare_sweep),
                        ("--region", args.region or args.region_rigorous)):
        if given:
            raise SpecError(flag, "cannot be combined with --vehicle-samples (the drawn vehicles' study is printed only)")
    veh = base.vehicle_params
    if not veh.uncertainty:
        raise SpecError("--vehicle-samples", f"vehicle {veh.name} declares no [uncertainty] table (half-widths per "
                                             "parameter group, docs/vehicles.md): nothing to draw")
    draws = vehicle_draws(base, SimpleNamespace(vehicle_samples=args.vehicle_samples, vehicle_seed=args.vehicle_seed))
    per = len(plan.h) * plan.n_delays * len(plan.controllers)
    cells: dict[tuple, dict] = {}
    with Progress(per * len(draws), "stability (drawn vehicles)") as bar:
        for j, draw in draws:
            study = run_stability(base.replace(plant=base.plant.replace(vehicle_draw=draw)), plan,
                                  progress=lambda k, n, j=j: bar.update(j * per + k), jobs=args.jobs)
            for c in plain(study)["cells"]:
                row = cells.setdefault((c["controller"], c["h"], c["d"]), {
                    "controller": c["controller"], "h": c["h"], "d": c["d"], "T_d": c.get("T_d"),
                    "spectral_radius": [], "stable": []})
                row["spectral_radius"].append(c["spectral_radius"])
                row["stable"].append(bool(c["stable"]))
    rows = [{**r, "vehicle_samples": len(r["stable"]), "stable_vehicles": sum(r["stable"])} for r in cells.values()]
    res = {"scenario": base.name, "vehicle": veh.name, "vehicle_samples": len(draws), "vehicle_seed": args.vehicle_seed,
           "draws": [d for _, d in draws], "cells": rows}
    if args.json:
        print_json(res)
        return 0
    print(f"{base.name} on {len(draws)} vehicles drawn from {veh.name}'s [uncertainty] (seed {args.vehicle_seed}), "
          "the controller designed for the nominal one: drawn vehicles predicted stable (rho < 1) per cell")
    for r in rows:
        dtxt = f"d={r['d']:<2d}" if isinstance(r["d"], int) else f"T_d={r['T_d']:<5g}s"
        print(f"  {r['controller']:<12} h={r['h']:<5g} {dtxt} {r['stable_vehicles']}/{r['vehicle_samples']} stable, "
              f"rho {min(r['spectral_radius']):.4f} .. {max(r['spectral_radius']):.4f}")
    return 0


def jitter_text(j) -> str:
    """The jitter bounds of one cell: the necessary lower bound and the SDP's sufficient upper one."""
    if not j:
        return ""
    up = "-" if j.get("upper") is None else f"{j['upper']:.4f}"
    verdict = {True: "certified", False: "not certified", None: "undecided"}[j.get("certified")]
    sdp = j.get("sdp") or {}
    how = "" if j.get("upper") is not None else f" ({sdp.get('status', 'no SDP')})"
    return (f"; jitter +-{j.get('amplitude', '?')}: JSR in [{j['lower']:.4f} (necessary), {up} (sufficient)] "
            f"{verdict}{how}")


def certificate_text(c) -> str:
    """'certified (indirect)', 'not certified (sector LMI)' or '-' (no method applies)."""
    verdict = {True: "certified", False: "not certified", None: "-"}[c.get("certified")]
    method = (c.get("certificate") or {}).get("method")
    return verdict if verdict == "-" or not method else f"{verdict} ({method})"


def operating_point_lines(c) -> list[str]:
    """An adaptive cell's other operating points and the leakage's time scale, one line each."""
    out = []
    pts = c.get("operating_points") or []
    lf = next((p for p in pts if p["operating_point"] == "leakage fixed point"), None)
    if lf and lf.get("spectral_radius_loop") is not None:
        out.append(f"leakage fixed point (|U| {lf['U_norm']:.3g}): rho {lf['spectral_radius']:.6f} = max(loop "
                   f"{lf['spectral_radius_loop']:.8f}, leakage floor 1 - sigma = {lf['leakage_floor']:.6g} "
                   f"x {lf['leakage_floor_modes']} modes of U)")
    fz = next((p for p in pts if p["operating_point"] == "end of run, U frozen"), None)
    on = next((p for p in pts if p["operating_point"] == "end of run, adaptation on"), None)
    if fz and fz.get("spectral_radius") is None:
        out.append(f"end of run: {fz.get('reason')}")
    elif fz and on:
        loop = "" if on.get("spectral_radius_loop") is None else f", loop {on['spectral_radius_loop']:.8f}"
        out.append(f"end of run (|U| {fz['U_norm']:.3g} after {fz['run_s']:g} s): rho {fz['spectral_radius']:.4f} "
                   f"U frozen, {on['spectral_radius']:.6f} adaptation on{loop}")
    lk = c.get("leakage")
    if lk and lk.get("time_constant_s") is not None:
        reach = lk["time_to_fixed_point_s"]
        out.append(f"leakage: time constant {lk['time_constant_s']:.4g} s; |U - U_fp| to {lk['fraction']:.0%} of its "
                   f"end-of-run value in {lk['time_to_fraction_s']:.4g} s, to {lk['fraction']:.0%} of |U_fp| in "
                   f"{'-' if reach is None else f'{reach:.4g}'} s")
    return out


def region_lines(c) -> list[str]:
    """A cell's region of attraction, one line."""
    r = c.get("region")
    if not r or r.get("radius_position_m") is None:
        return []
    out = [f"region ({r['rigour']}, at the {r['operating_point']}): vehicle displaced up to "
           f"{r['radius_position_m']:.3g} m or {r['radius_attitude_rad']:.3g} rad (level {r['level']:.3g} of "
           f"V = e'Pe on {r['states']} states)"]
    est = r.get("estimate") or {}
    if r["rigour"] == "rigorous" and est.get("radius_position_m") is not None:
        out.append(f"region (estimate, sampled): {est['radius_position_m']:.3g} m or {est['radius_attitude_rad']:.3g} rad")
    return out


def margin_lines(res) -> list[str]:
    """The margins, one line per (controller, h) and per cell."""
    ln = res["link"]
    dist = ", ".join(f"{k}: {p:.3g}" for k, p in ln["delays"].items())
    out = [f"{res['scenario']}: sensor delay {ln['pattern']} around d0 = {ln['d0']} periods (P(d) {dist}), "
           f"{ln['loss_model']} losses at rate {ln['loss_rate']:g}"]
    for r in res["delay"]:
        t = r["T_d_star"]
        top = "" if r["crossed"] else f" (no crossing up to {t:g} s: a lower bound)"
        val = "unstable at T = 0" if t is None else f"T_d* = {t:.4f} s ({t / r['h']:.2f} periods){top}"
        again = f"; rho < 1 again at {r['stable_again_at']}" if r["stable_again_at"] else ""
        out.append(f"  {r['controller']:<12} h={r['h']:<5g} {val}, resolution {r['resolution_s']:g} s, "
                   f"{r['evaluations']} fixed points{again}")
    for c in res["cells"]:
        head = f"  {c['controller']:<12} h={c['h']:<5g} d={c['d']:<2d} rho {c['spectral_radius']:.4f}"
        if c.get("jitter") is None:
            out.append(f"{head}: {c.get('reason')}")
            continue
        parts = []
        for key in ("jitter", "loss"):
            m = c[key]
            why = {"delay fault rate": " (limited by the delay faults at the loop's horizon, "
                                       f"{m['fault_limit']['fault_rate_limit']:g} a step)",
                   "top of the family": "+ (no crossing up to the top)"}.get(m.get("limited_by"), "")
            v = "none (unstable at 0)" if m["margin"] is None else f"{m['margin']:.3f}{why}"
            parts.append(f"{key} margin ({m['kind']}) {v}, scenario's {m['nominal']:g}")
            wc = m.get("worst_case")
            if wc:
                a = wc["destabilising_amplitude"]
                parts[-1] += (f" (worst case: no pattern up to +-{wc['jsr_lower'][-1][0]} proved destabilising)"
                              if a is None else f" (worst case: a pattern of +-{a} destabilises, JSR >= "
                                                f"{wc['jsr_lower'][a - 1][1]:.4f})")
        out.append(f"{head}: " + "; ".join(parts))
    return out


def run_margins_command(args, base) -> int:
    """--margins: the delay margin per (controller, h), the jitter and loss margins per cell."""
    from workbench.base.errors import SpecError
    from workbench.studies.stability.margins import check_margin_options, run_margins
    for flag, given in (("--delay-s", args.delay_s is not None), ("--compare-sweep", args.compare_sweep),
                        ("--vehicle-samples", args.vehicle_samples is not None),
                        ("--region", args.region or args.region_rigorous), ("--mean-square", args.mean_square is True),
                        ("--no-mean-square", args.mean_square is False),
                        ("--explain-misses", args.explain_misses)):
        if given:
            raise SpecError(flag, "cannot be combined with --margins (the margins are in whole-period delays on "
                                  "the scenario's own link; run the map without --margins)")
    if base.delay.seconds:
        raise SpecError("delay.sensor_s", "--margins needs the scenario's sensor delay in whole periods "
                                          "(sensor_steps): the mean-square chain is over whole periods")
    h = tuple(parse_list("--h", args.h, min=1e-6, max=2.0))
    d = tuple(parse_list("--delay-steps", args.delay_steps, int, min=0, max=500)) if args.delay_steps else (
        int(base.delay.sensor_steps),)
    ctrls = tuple(parse_list("--controller", args.controller, str))
    opts = dict(h=h, controllers=ctrls, delay_steps=d, cap_s=args.margin_max_delay_s, points=args.margin_points,
                tol_s=args.margin_tol_s, ms_states=args.margin_ms_states, spread_tol=args.margin_spread_tol,
                loss_tol=args.margin_loss_tol)
    check_margin_options(**opts)
    if args.out:
        from workbench.base.outputs import check_out_dir
        check_out_dir(args.out, "stability", force=args.force)
    with Progress(1, "margins (fixed points and ms radii)") as bar:
        def show(k, n):
            bar.total = max(int(n), 1)
            bar.update(k)
        res = run_margins(base, link=not args.no_link_margins, progress=show, **opts)
    if args.out:
        from workbench.base.outputs import staged_dir
        from workbench.report.margins import margin_curves_figure
        from workbench.report.plotting import save_figure
        with staged_dir(args.out, "stability", force=args.force) as tmp:
            res.save(tmp, "margins")
            save_figure(margin_curves_figure(res), tmp / "margins.png")
    out = plain(res)
    if args.json:
        print_json(out)
        return 0
    print("\n".join(margin_lines(out)))
    if args.out:
        print(f"wrote {args.out}/margins.json and margins.png")
    return 0


def run(args) -> int:
    base = load_scenario(args.scenario)
    if args.vehicle:
        base = base.replace(vehicle=args.vehicle)
    if args.m_lower is not None:
        from workbench.base.errors import SpecError
        values = parse_m_lower(args.m_lower)
        if len(values) != 1:
            raise SpecError("--m-lower", f"takes one value (M, M_RB or a scale in (0, 1]), got {len(values)}")
        from workbench.studies.sweep import m_lower_value
        base = base.replace(controller=base.controller.replace(m_lower=m_lower_value(values[0])))
    if args.out:
        from workbench.base.outputs import check_out_path
        check_out_path(Path(args.out))   # a folder (new or existing), not a file or below one
    if args.margins:
        return run_margins_command(args, base)
    for flag in MARGIN_FLAGS:
        if getattr(args, flag.lstrip("-").replace("-", "_")) != MARGIN_FLAGS[flag]:
            from workbench.base.errors import SpecError
            raise SpecError(flag, "applies only with --margins")
    delay_steps, delay_s = delay_lists(args)
    plan = StabilityPlan(h=tuple(parse_list("--h", args.h, min=1e-6, max=2.0)),
                         delay_steps=delay_steps, delay_s=delay_s, mean_square=args.mean_square,
                         manoeuvre=args.manoeuvre,
                         controllers=tuple(parse_list("--controller", args.controller, str)),
                         certify=not args.no_certificate, gain_scale=args.gain_scale,
                         end_of_run=not args.no_end_of_run, region=args.region or args.region_rigorous,
                         region_rigorous=args.region_rigorous,
                         jsr_length=args.jsr_length, jsr_sdp=args.jsr_sdp, jsr_sdp_max_states=args.jsr_sdp_states,
                         jsr_sdp_time_s=args.jsr_sdp_time)
    from workbench.base.checks import check_int
    check_int("--measure-samples", args.measure_samples, min=50, max=1_000_000)
    cells = len(plan.h) * plan.n_delays * len(plan.controllers)
    if cells > MAX_CELLS:
        from workbench.base.errors import SpecError
        raise SpecError("--h", f"the grid asks for {cells} cells (controllers x h x d); at most {MAX_CELLS} in one "
                               "study: split it")
    if args.vehicle_samples is not None:
        return run_vehicle_samples(args, base, plan)
    if args.out:
        from workbench.base.outputs import check_out_dir
        check_out_dir(args.out, "stability", force=args.force)     # before the work, not after
    sweep = None
    if args.compare_sweep:
        from workbench.studies.sweep import SweepSummary
        p = Path(args.compare_sweep) / "sweep.json"
        if not p.is_file():
            from workbench.base.errors import SpecError
            raise SpecError("--compare-sweep", f"no sweep result {p} (run uuvwb sweep --out {args.compare_sweep})")
        sweep = SweepSummary.load(p)
    total = len(plan.h) * plan.n_delays * len(plan.controllers)
    with Progress(total, "stability") as bar:
        study = run_stability(base, plan, progress=lambda k, n: bar.update(k), jobs=args.jobs)
    if sweep is not None and not args.no_measure:
        from workbench.studies.stability.measured import measure_records
        from workbench.studies.sweep import load_case_records
        records = list(load_case_records(Path(args.compare_sweep) / "cases").values())
        cells = [(c["controller"], c["h"], c["d"]) for c in study.cells]
        with Progress(len(cells), "measured rho") as bar:
            measured = measure_records(records, cells=cells, samples=args.measure_samples, jobs=args.jobs,
                                       progress=lambda k, n: bar.update(k))
        study = study.with_measured(measured)
    if sweep is not None:
        # the run the seeds were judged on: the sweep's duration and [acceptance] where it set them
        judged = base.replace(duration_s=sweep.plan.get("duration_s") or base.duration_s,
                              acceptance=base.acceptance.replace(**sweep.acceptance))
        study = study.with_agreement(sweep, str(args.compare_sweep), judged)
        if args.explain_misses:
            study = study.with_miss_explanations(base)
    if args.out:
        from workbench.base.outputs import staged_dir
        with staged_dir(args.out, "stability", force=args.force) as tmp:
            study.save(tmp)
            if sweep is not None:
                from workbench.report.plotting import save_figure
                from workbench.report.stability_maps import predicted_boundary_figure
                agr = {a["controller"]: a for a in study.agreement if a["key"] == "stable"}
                save_figure(predicted_boundary_figure(study, list(sweep.cells), agreements=agr),
                            tmp / "stability_map.png")
                if any(c.get("measured_rho") is not None for c in study.cells):
                    from workbench.report.stability_maps import rho_scatter_figure
                    save_figure(rho_scatter_figure(study, list(sweep.cells), agreements=agr),
                                tmp / "stability_rho.png")
    res = plain(study)
    if args.json:
        print_json(res)
        return 0
    hm = res["h_max_conditions"]
    print(f"{res['scenario']}: h_max of (55)-(57) = {'none' if hm is None else f'{hm:.3g}'} s; "
          f"{len(res['cells'])} cells in {res['timing']['total_s']:.1f} s "
          f"(median {res['timing']['per_cell_s_median']:.2f} s a cell)")
    for c in res["cells"]:
        dom = c["dominant"]
        frozen = "" if c["spectral_radius_U_states"] is None else f"  (U frozen {c['spectral_radius_U_frozen']:.4f})"
        meas = "" if c.get("measured_rho") is None else f" measured {c['measured_rho']:.4f}"
        if c.get("mean_square") and c["mean_square"]["modes"] > 1:    # a random link: its mean-square radius
            meas += f" ms {c['ms_spectral_radius']:.4f}"
        if c.get("stable_share") is not None:
            meas += f" (stable seeds {c['stable_share']:.0%} of {c['seeds']})"
        dtxt = f"d={c['d']:<2d}" if isinstance(c["d"], int) else f"T_d={c['T_d']:<5g}s"
        print(f"  {c['controller']:<12} h={c['h']:<5g} {dtxt} rho={c['spectral_radius']:.4f}{meas} "
              f"{'stable  ' if c['stable'] else 'UNSTABLE'} {certificate_text(c):<23} dominant {dom['dof']}/{dom['part']}"
              f"{frozen}{jitter_text(c.get('jsr'))}")
        for line in operating_point_lines(c) + region_lines(c):
            print("      " + line)
    for ctrl, b in res["boundaries"].items():
        print(f"  {ctrl}: d*(h) = {b['d_star']}; h*(d) = {b['h_star']}")
    for a in res["agreement"]:
        rec = "n/a" if a["recall"] is None else f"{a['recall']:.2f}"
        fa = "n/a" if a["false_alarm_rate"] is None else f"{a['false_alarm_rate']:.0%}"
        print(f"  agreement {a['controller']} ({a['key']}): recall {rec} of {a['simulated_unstable']} simulated-unstable cells, "
              f"false alarms {a['false_alarms']} ({fa}), boundary d*(h) within {a['boundary_max_steps']} grid step(s)")
        ma = a.get("measured")
        if ma:
            fro = ("" if ma["median_abs_difference_U_frozen"] is None else
                   f" ({ma['median_abs_difference_U_frozen']:.2g} with U frozen"
                   + ("" if ma.get("median_abs_difference_U_frozen_end_of_run") is None else
                      f", {ma['median_abs_difference_U_frozen_end_of_run']:.2g} at the run's end-of-run U")
                   + ")")
            print(f"    measured rho on {ma['cells']} runs: median |measured - predicted| "
                  f"{ma['median_abs_difference']:.2g}{fro}, largest {ma['max_abs_difference']:.2g}; "
                  f"{len(ma['other_side_of_1'])} on the other side of 1")
        for m in a["misses"]:
            ltv = m.get("ltv")
            jsr = "" if m.get("jsr_lower") is None else f", jitter JSR >= {m['jsr_lower']:.4f}"
            why = "" if not ltv else (f"; along the run rho reaches {ltv['max_rho_manoeuvre'] or 0:.3f} in the manoeuvre, "
                                      f"{ltv['max_rho_after'] or 0:.3f} after it")
            mr = "" if m.get("measured_rho") is None else f", measured {m['measured_rho']:.4f}"
            print(f"    miss h={m['h']:g} d={m['d']}: simulated {m['simulated']}, predicted {m['predicted']} "
                  f"(rho {m['spectral_radius']:.4f}{mr}{jsr}){why}")
    msa, sa = res.get("mean_square_agreement"), res.get("settling_agreement")
    for name, a in (("mean-square agreement", msa), ("settling agreement", sa)):
        if not a:
            continue
        low = a["predicted_stable_min_share"]
        what = "mean-square stable" if a is msa else "to settle"
        print(f"  {name} ({'holds' if a['holds'] else 'does not hold'}, {a['cells']} cells, "
              f">= {a['seeds_min']} seeds each): {a['predicted_stable_cells']} predicted {what}, "
              f"lowest share of stable seeds {'-' if low is None else f'{low:.0%}'} (needs {a['min_share']:.0%}); "
              f"{a['all_fail_predicted_unstable']} of {a['all_fail_cells']} cells whose seeds all fail "
              f"predicted not {what}; {a['false_alarms']} predicted not {what} with >= {a['min_share']:.0%} stable")
        if a is sa:
            b = a["budget"]
            print(f"    (initial error {b['e0_over_tol']:.3g} x the tolerance"
                  + (", times the frozen-time growth along the nominal manoeuvre" if a.get("manoeuvre") else "")
                  + f"; {b['available_s']:g} s from the end of the reference motion at {b['reference_end_s']:g} s "
                  f"to the acceptance window at {b['window_start_s']:g} s; settling from the error-visible "
                  f"mean-square radius, U frozen for an adaptive law)")
            for f in a.get("false_alarm_cells", ()):
                ts = f.get("ms_settling_time_s")
                print(f"    false alarm {f['controller']} h={f['h']:g} d={f['d']}: "
                      + ("not mean-square stable" if f["ms_spectral_radius"] >= 1.0 else
                         f"settles in {'-' if ts is None else f'{ts:.3g}'} s")
                      + f", stable seeds {f['stable_share']:.0%}")
        for b in a["breaks"]:
            ts = "" if a is msa or b.get("ms_settling_time_s") is None else f", settles in {b['ms_settling_time_s']:.3g} s"
            print(f"    breaks {b['controller']} h={b['h']:g} d={b['d']}: {b['rule']} (ms {b['ms_spectral_radius']:.4f}"
                  f"{ts}, stable seeds {b['stable_share']:.0%} of {b['seeds']})")
    if args.out:
        print(f"wrote {args.out}/stability.json")
    return 0
