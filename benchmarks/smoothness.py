"""Smooth commands: the chatter of the default controller before (the chapter's root (40) with the
unweighted gain, then the vertex law with the unweighted gain) and after (the vertex law with the
weighted gain, the default), measured side by side in one run.

For each design the case study is run with the adaptive controller, fixed U = U* and fixed U = 0
(the same tau_2 law) under the same noise and delay draws.  Printed per design: the total
variation sum_n |tau_n - tau_{n-1}| of the commanded X, Y, Z force and its sum, the chatter ratio
adaptive / fixed-ustar (same law, same run), the ratio against the root law's fixed-ustar (the
reference figure of the chapter's law), rms position error over the last 20 s, maximum position
error in the manoeuvre, and the manoeuvre-error gain over fixed U = 0.  The limits are checked on
the last row (the scenario's own controller).

``--causes`` adds the measurements behind docs/controller.md, "Smooth commands": each suspect
switched off or replaced on its own (root term, fallback (60), the predictor's model, delay
changes, noise, each part of the gain's weighting), where the variation arises (samples with and
without a new measurement), and ``--seeds`` repeats the before/after rows on other noise and
delay draws.

    python benchmarks/smoothness.py [--scenario NAME] [--causes] [--seeds 1,2,3] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from workbench.sim.results import total_variation
from workbench.sim.simulate import simulate
from workbench.spec.scenario import load_scenario
from workbench.spec.specs import Scenario

LIMITS = {"chatter_ratio": 1.5, "rms_pos_err_last20_m": 0.0017, "max_pos_err_maneuver_m": 0.034,
          "gain_over_fixed_zero": 5.0}


# the earlier gain: the normalised gain without the weighting (variant "unweighted-gain")
UNWEIGHTED = {"gain_weights": 1.0, "velocity_scale": 1.0, "gamma_c": 1.6}
# the rows before -> after: (label, controller changes from the scenario's)
DESIGNS = (("before: root (40) + (60), unweighted gain", dict(UNWEIGHTED, tau2_law="root")),
           ("then: vertex law, unweighted gain", dict(UNWEIGHTED, tau2_law="vertex")),
           ("after: vertex law, weighted gain (default)", {}))


def with_controller(sc: Scenario, **changes) -> Scenario:
    return sc.replace(controller=sc.controller.replace(**changes))


def run_set(sc: Scenario) -> dict:
    """default, fixed-ustar and fixed-zero on ``sc``: their metrics and the derived ratios."""
    runs = {v: simulate(sc, v) for v in ("default", "fixed-ustar", "fixed-zero")}
    m = {v: r.metrics() for v, r in runs.items()}
    d, u, z = m["default"], m["fixed-ustar"], m["fixed-zero"]
    return {
        "tv_xyz": [round(v, 1) for v in d["tau_total_variation"][:3]],
        "tv_translational": d["tau_total_variation_translational"],
        "tv_translational_fixed_ustar": u["tau_total_variation_translational"],
        "chatter_ratio": d["tau_total_variation_translational"] / u["tau_total_variation_translational"],
        "rms_pos_err_last20_m": d["rms_pos_err_last20_m"],
        "max_pos_err_maneuver_m": d["max_pos_err_maneuver_m"],
        "gain_over_fixed_zero": z["max_pos_err_maneuver_m"] / d["max_pos_err_maneuver_m"],
        "fallback_fraction": d["fallback_fraction"],
        "_runs": runs,
    }


def where_it_arises(res) -> dict:
    """Translational variation split by the kind of sample: a new measurement arrived (the
    predictor restarts from it) or not (the predictor extends its chain by one link)."""
    d = np.abs(np.diff(res.tau[:, :3], axis=0)).sum(axis=1)
    new = res.new_sample[1:] > 0.5
    back = np.r_[False, new[:-1]] & ~new       # the sample after an arrival, without one
    return {"new_sample": float(d[new].sum()), "no_new_sample": float(d[~new].sum()),
            "no_new_right_after_new": float(d[back].sum()), "steps_new": int(new.sum()), "steps": int(d.size)}


def causes(sc: Scenario, rows: dict) -> dict:
    before, then, after = (rows[label] for label, _ in DESIGNS)
    out = {}
    # 1. the root term of (40): left out (root_sign = "none" = the vertex law with kappa = 1)
    out["root law (40) + (60), unweighted gain"] = before
    out["unweighted, root term left out: (60) at every sample"] = run_set(with_controller(
        sc, **UNWEIGHTED, tau2_law="vertex", tau2_step=1.0))
    # 2. the fallback (60): how often the root law switched to it and what those samples cost
    res = before["_runs"]["default"]
    fb = res.fallback > 0.5
    sw = np.nonzero(np.diff(fb.astype(int)) != 0)[0]
    d = np.abs(np.diff(res.tau[:, :3], axis=0)).sum(axis=1)
    idx = np.unique(np.clip(np.r_[sw, sw + 1], 0, d.size - 1))
    out["fallback (60) under the root law"] = {"samples": int(fb.sum()), "switches": int(sw.size),
                                               "tv_at_switches": float(d[idx].sum()) if idx.size else 0.0}
    # 3. the predictor's model: the chain with U* (analysis only) instead of the adaptive U (fixed U = 0 gets
    #    it too, so the gain column of these rows does not compare with the others)
    out["unweighted, root law, predictor with U* (analysis)"] = run_set(with_controller(
        sc, **UNWEIGHTED, tau2_law="root", predictor_U="ustar"))
    out["unweighted, kappa = 1, predictor with U* (analysis)"] = run_set(with_controller(
        sc, **UNWEIGHTED, tau2_step=1.0, predictor_U="ustar"))
    out["unweighted, vertex, predictor with U* (analysis)"] = run_set(with_controller(sc, **UNWEIGHTED,
                                                                                      predictor_U="ustar"))
    out["weighted (default), predictor with U* (analysis)"] = run_set(with_controller(sc, predictor_U="ustar"))
    # 4. delay changes: the same noise with a constant sensor delay d_s0 (no change of N)
    const = sc.replace(delay=sc.delay.replace(pattern="none", amplitude=0))
    out["unweighted, root law, constant delay"] = run_set(with_controller(const, **UNWEIGHTED, tau2_law="root"))
    out["unweighted, vertex, constant delay"] = run_set(with_controller(const, **UNWEIGHTED))
    out["weighted (default), constant delay"] = run_set(const)
    # 5. noise: none at all (every remaining variation is the model's)
    quiet = sc.replace(noise=sc.noise.replace(std=0.0))
    out["unweighted, root law, no noise"] = run_set(with_controller(quiet, **UNWEIGHTED, tau2_law="root"))
    out["unweighted, vertex, no noise"] = run_set(with_controller(quiet, **UNWEIGHTED))
    out["weighted (default), no noise"] = run_set(quiet)
    # 6. the gain: each part of the change from the unweighted gain on its own
    out["unweighted, gamma_c = 1.0"] = run_set(with_controller(sc, **dict(UNWEIGHTED, gamma_c=1.0)))
    out["unweighted, gamma_c = 0.8"] = run_set(with_controller(sc, **dict(UNWEIGHTED, gamma_c=0.8)))
    out["unweighted, gamma_c = 3.2"] = run_set(with_controller(sc, **dict(UNWEIGHTED, gamma_c=3.2)))
    out["weighted, gamma_c = 0.7"] = run_set(with_controller(sc, gamma_c=0.7))
    out["weighted, gamma_c = 1.6"] = run_set(with_controller(sc, gamma_c=1.6))
    out["velocity scales only (block weights 1)"] = run_set(with_controller(sc, gain_weights=1.0))
    out["restoring weight 0.1 only (velocity scales 1)"] = run_set(with_controller(
        sc, velocity_scale=1.0, gain_weights=[1.0] * 13 + [0.1, 0.1]))
    out["weighted, translational velocity scales 0.07"] = run_set(with_controller(
        sc, velocity_scale=[0.07] * 3 + [1.0] * 3))
    out["weighted, all six velocity scales 0.1"] = run_set(with_controller(sc, velocity_scale=0.1))
    out["weighted gain, root law (40) + (60)"] = run_set(with_controller(sc, tau2_law="root"))
    # where the variation arises, before and after
    out["split root law"] = where_it_arises(before["_runs"]["default"])
    out["split root law fixed-ustar"] = where_it_arises(before["_runs"]["fixed-ustar"])
    out["split vertex, unweighted"] = where_it_arises(then["_runs"]["default"])
    out["split vertex, weighted (default)"] = where_it_arises(after["_runs"]["default"])
    out["split vertex fixed-ustar"] = where_it_arises(after["_runs"]["fixed-ustar"])
    return out


def seeds_table(sc: Scenario, seeds: list[int]) -> dict:
    """The before/after rows on other noise and delay draws (the same seed for both designs)."""
    out = {}
    for seed in seeds:
        s = sc.replace(noise=sc.noise.replace(seed=seed))
        for label, ch in DESIGNS[1:]:
            out[f"seed {seed}, {label}"] = run_set(with_controller(s, **ch))
    return out


def _row(name: str, r: dict, ref_ustar: float) -> str:
    return (f"{name:56s} {r['tv_xyz'][0]:7.1f} {r['tv_xyz'][1]:7.1f} {r['tv_xyz'][2]:7.1f} {r['tv_translational']:8.1f}"
            f" {r['tv_translational_fixed_ustar']:8.1f} {r['chatter_ratio']:6.2f} {r['tv_translational'] / ref_ustar:6.2f}"
            f" {1e3 * r['rms_pos_err_last20_m']:7.3f} {1e3 * r['max_pos_err_maneuver_m']:7.2f}"
            f" {r['gain_over_fixed_zero']:6.1f}")


HEADER = (f"{'':56s} {'TV X':>7s} {'TV Y':>7s} {'TV Z':>7s} {'TV xyz':>8s} {'U* xyz':>8s} {'ratio':>6s}"
          f" {'/rootU*':>6s} {'rms mm':>7s} {'man mm':>7s} {'gain':>6s}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-case-study")
    ap.add_argument("--causes", action="store_true", help="also measure each suspect on its own")
    ap.add_argument("--seeds", default="", help="comma-separated noise seeds: the last two rows on each")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = ap.parse_args()
    t0 = time.perf_counter()
    sc = load_scenario(args.scenario)
    if sc.controller.tau2_law != "vertex":
        print(f"note: scenario {sc.name} sets tau2_law = {sc.controller.tau2_law!r}; the rows force their law",
              file=sys.stderr)
    rows = {label: run_set(with_controller(sc, **ch)) for label, ch in DESIGNS}
    before, after = rows[DESIGNS[0][0]], rows[DESIGNS[-1][0]]
    ref = before["tv_translational_fixed_ustar"]
    verdict = {k: (after[k] <= lim if k != "gain_over_fixed_zero" else after[k] >= lim) for k, lim in LIMITS.items()}
    extra = causes(sc, rows) if args.causes else {}
    if args.seeds:
        extra.update(seeds_table(sc, [int(x) for x in args.seeds.split(",")]))

    def plain_row(v):
        return {kk: vv for kk, vv in v.items() if kk != "_runs"} if isinstance(v, dict) else v

    plain = {"rows": {k: plain_row(v) for k, v in rows.items()},
             "tv_reduction": before["tv_translational"] / after["tv_translational"],
             "after_over_root_law_fixed_ustar": after["tv_translational"] / ref,
             "limits": LIMITS, "meets": verdict,
             "causes": {k: plain_row(v) for k, v in extra.items()},
             "wall_s": time.perf_counter() - t0}
    if args.json:
        print(json.dumps(plain))
        return 0
    print(f"scenario {sc.name}: translational total variation of the commanded tau [N], accuracy [mm]")
    print("ratio = adaptive / fixed-ustar of the same law and run;  /rootU* = adaptive / the root law's fixed-ustar")
    print(HEADER)
    for label, r in rows.items():
        print(_row(label, r, ref))
    print(f"chatter reduced {plain['tv_reduction']:.2f}x; after / root-law fixed-ustar = "
          f"{plain['after_over_root_law_fixed_ustar']:.2f}")
    for k, ok in verdict.items():
        sign = ">=" if k == "gain_over_fixed_zero" else "<="
        print(f"  {k:26s} {after[k]:.4g} {sign} {LIMITS[k]}: {'yes' if ok else 'NO'}")
    if extra:
        print("\ncauses, each switched off or replaced on its own (and other seeds):")
        print(HEADER)
        for k, v in extra.items():
            if "tv_xyz" in v:
                print(_row(k, v, ref))
        for k, v in extra.items():
            if "tv_xyz" not in v:
                print(f"{k}: {json.dumps(v)}")
    print(f"(wall {plain['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
