"""The link section of the report: the link's distribution, the mean-square map beside the
Monte-Carlo stable share, and the margin curves, drawn from saved records only (the scenario,
the sweep summary, the stability study and the margins study of
:mod:`workbench.studies.stability.margins`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from workbench.report.canvas import subplots
from workbench.report.document import Figure, Para, Section, Table, fmt
from workbench.studies.stability.margins import FAULT_RATE

MIN_SEEDS = 20      # seeds a cell needs before its stable share is read as a probability
MARGINS_COMMAND = ("uuvwb stability --scenario paper-case-study --margins --h 0.05,0.1,0.2,0.3 "
                   "--controller fixed-zero --out DIR")


def mean_square_commands(scenario: str) -> str:
    """The commands that put the mean-square radius beside a stable share of MIN_SEEDS seeds."""
    grid = f"--scenario {scenario} --h 0.1,0.2,0.3 --delay-steps 1,2,3 --controller fixed-zero"
    return (f"`uuvwb sweep {grid} --seeds {MIN_SEEDS} --out S`, then `uuvwb stability {grid} --mean-square "
            "--compare-sweep S --out P` and `uuvwb report --from S P`.")


def link_distribution(scd: dict[str, Any]) -> dict[str, Any]:
    """The link of a scenario (as saved, a plain dict): the sensor delay's distribution at its
    nominal d0 (periods -> probability) and the losses, as the mean-square analysis reads them."""
    from workbench.spec.specs import Scenario
    from workbench.studies.stability.margins import link_summary
    sc = Scenario.from_dict(scd)
    d0 = int(sc.delay.sensor_steps)
    return link_summary(sc.delay, sc.noise, d0) | {"h": float(sc.controller.h)}


def link_figure(link: dict[str, Any]):
    """Bar plot of the delay distribution (periods and seconds) beside the losses."""
    fig, (ax, bx) = subplots(1, 2, figsize=(8.0, 2.8), gridspec_kw={"width_ratios": [2, 1]})
    ds = sorted(int(k) for k in link["delays"])
    ps = [link["delays"][str(d)] for d in ds]
    ax.bar(ds, ps, color="#1f4fd0", width=0.6)
    for d, p in zip(ds, ps):
        ax.text(d, p, f"{p:.3g}", ha="center", va="bottom", fontsize=7)
    ax.set_xticks(ds, [f"{d}\n{d * link['h']:g} s" for d in ds])
    ax.set_xlabel(f"sensor delay [periods, h = {link['h']:g} s]")
    ax.set_ylabel("probability")
    ax.set_ylim(0, max(ps) * 1.25)
    ax.set_title(f"delay: pattern {link['pattern']}, nominal d0 = {link['d0']}", fontsize=8)
    if link["loss_model"] == "gilbert-elliott":
        names, vals = ["loss in G", "loss in B", "G→B", "B→G", "stationary"], [
            link["loss_good"], link["loss_bad"], link["p_good_bad"], link["p_bad_good"], link["loss_rate"]]
    else:
        names, vals = ["loss (Bernoulli)"], [link["drop_probability"]]
    bx.bar(range(len(vals)), vals, color="#c83232", width=0.6)
    bx.set_xticks(range(len(vals)), names, fontsize=7, rotation=20)
    bx.set_ylim(0, max(max(vals) * 1.25, 0.05))
    bx.set_title(f"losses: {link['loss_model']}" + ("" if link["loss_rate"] > 0 else " (none)"), fontsize=8)
    for i, v in enumerate(vals):
        bx.text(i, v, f"{v:.3g}", ha="center", va="bottom", fontsize=7)
    fig.tight_layout()
    return fig


def margin_curves_figure(margins):
    """T_d*(h) per controller (left) and the jitter and loss margins against h per controller and
    nominal d (right); a hollow marker is a lower bound (no crossing up to the scan's top)."""
    delay = list(getattr(margins, "delay", margins.get("delay") if isinstance(margins, dict) else ()))
    cells = list(getattr(margins, "cells", margins.get("cells", ()) if isinstance(margins, dict) else ()))
    with_link = any(c.get("jitter") for c in cells)
    fig, axes = subplots(1, 3 if with_link else 1, figsize=(12.0 if with_link else 4.6, 3.6), squeeze=False)
    ax = axes[0, 0]
    for ctrl in dict.fromkeys(r["controller"] for r in delay):
        rows = sorted((r for r in delay if r["controller"] == ctrl), key=lambda r: r["h"])
        hs = [r["h"] for r in rows if r["T_d_star"] is not None]
        ts = [r["T_d_star"] for r in rows if r["T_d_star"] is not None]
        line, = ax.plot(hs, ts, "-o", label=ctrl, ms=4)
        low = [(r["h"], r["T_d_star"]) for r in rows if r["T_d_star"] is not None and not r["crossed"]]
        if low:
            ax.plot(*zip(*low), "o", mfc="white", mec=line.get_color(), ms=7)
    d0 = (getattr(margins, "link", None) or {}).get("d0")
    hs_all = sorted({r["h"] for r in delay})
    if d0 is not None and hs_all:
        ax.plot(hs_all, [d0 * h for h in hs_all], ":", color="0.4", lw=1.2, label=f"the scenario's {d0} periods")
    ax.set_xlim(0, max(hs_all, default=0.3) * 1.1)
    ax.set_xlabel("h [s]")
    ax.set_ylabel("delay margin T_d* [s]")
    ax.set_title("largest constant sensor delay with rho < 1", fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_ylim(bottom=0)
    if delay:
        ax.legend(fontsize=7)
    if with_link:
        for ax, key, lab in ((axes[0, 1], "jitter", "jitter margin"), (axes[0, 2], "loss", "loss margin")):
            kinds = set()
            for ctrl, d in dict.fromkeys((c["controller"], c["d"]) for c in cells if c.get(key)):
                rows = sorted((c for c in cells if c["controller"] == ctrl and c["d"] == d and c.get(key)),
                              key=lambda c: c["h"])
                pts = [(c["h"], c[key]["margin"]) for c in rows if c[key]["margin"] is not None]
                if not pts:
                    continue
                kinds |= {c[key]["kind"] for c in rows}
                line, = ax.plot(*zip(*pts), "-o", ms=4, label=f"{ctrl}, d = {d}")
                low = [(c["h"], c[key]["margin"]) for c in rows
                       if c[key]["margin"] is not None and not c[key]["crossed"]]
                if low:
                    ax.plot(*zip(*low), "o", mfc="white", mec=line.get_color(), ms=7)
                nom = rows[0][key]["nominal"]
                ax.axhline(nom, color="0.5", ls=":", lw=1)
            ax.set_xlim(0, max((c["h"] for c in cells), default=0.3) * 1.1)
            unit = {"amplitude": " [periods]", "pmf factor": " (factor on the pmf)", "probability": " (probability)",
                    "loss factor": " (factor on the losses)"}
            ax.set_ylabel(lab + "".join(unit.get(k, "") for k in sorted(kinds)))
            ax.set_xlabel("h [s]")
            ax.set_title(f"largest {'spread' if key == 'jitter' else 'loss'} with ms radius < 1 "
                         "(dotted: the scenario's)", fontsize=8)
            ax.grid(alpha=0.3)
            ax.set_ylim(bottom=0)
            ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def mean_square_rows(study, sweep, margins=None) -> list[dict[str, Any]]:
    """Per cell of the stability study with an ms_spectral_radius (else of the margins study, whose
    cells have the radius at the scenario's own link): that radius beside the Monte-Carlo stable
    share of the same (controller, h, d) in the sweep (the worst condition)."""
    sim: dict[tuple, dict] = {}
    for c in (sweep.cells if sweep is not None else ()):
        k = (c["controller"], round(float(c["h"]), 12), int(c["d"]))
        share = c["n_stable"] / c["seeds"] if c["seeds"] else None
        if k not in sim or (share is not None and share < sim[k]["stable_share"]):
            sim[k] = {"stable_share": share, "seeds": int(c["seeds"])}
    rows = []
    cells = [c for c in (study.cells if study is not None else ()) if c.get("ms_spectral_radius") is not None]
    if not cells and margins is not None:
        cells = list(margins.cells)
    for c in cells:
        if c.get("ms_spectral_radius") is None or isinstance(c["d"], float):
            continue
        s = sim.get((c["controller"], round(float(c["h"]), 12), int(c["d"])), {})
        rows.append({"controller": c["controller"], "h": float(c["h"]), "d": int(c["d"]),
                     "ms_spectral_radius": float(c["ms_spectral_radius"]), "stable_share": s.get("stable_share"),
                     "seeds": s.get("seeds")})
    return rows


def mean_square_figure(rows: list[dict[str, Any]]):
    """Per controller two maps over (h, d): the ms radius (text, colour below / above 1) and the
    sweep's stable share."""
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    fig, axes = subplots(len(ctrls), 2, figsize=(8.4, 3.4 * len(ctrls)), squeeze=False)
    for (ax, bx), ctrl in zip(axes, ctrls):
        mine = [r for r in rows if r["controller"] == ctrl]
        hs, ds = sorted({r["h"] for r in mine}), sorted({r["d"] for r in mine})
        ms, share = np.full((len(ds), len(hs)), np.nan), np.full((len(ds), len(hs)), np.nan)
        for r in mine:
            i, j = ds.index(r["d"]), hs.index(r["h"])
            ms[i, j] = r["ms_spectral_radius"]
            share[i, j] = np.nan if r["stable_share"] is None else r["stable_share"]
        ax.imshow(np.ma.masked_invalid(np.where(ms < 1, 0.0, 1.0)), origin="lower", aspect="auto", cmap="RdYlGn_r",
                  vmin=-0.5, vmax=1.5)
        bx.imshow(np.ma.masked_invalid(share), origin="lower", aspect="auto", cmap="RdYlGn", vmin=0, vmax=1)
        for r in mine:
            i, j = ds.index(r["d"]), hs.index(r["h"])
            ax.text(j, i, f"{r['ms_spectral_radius']:.4f}", ha="center", va="center", fontsize=7)
            txt = "-" if r["stable_share"] is None else f"{r['stable_share']:.2f}\n({r['seeds']} seeds)"
            bx.text(j, i, txt, ha="center", va="center", fontsize=7)
        for a, t in ((ax, "ms_spectral_radius (green < 1: mean-square stable)"), (bx, "simulated stable share")):
            a.set_xticks(range(len(hs)), [f"{h:g}" for h in hs])
            a.set_yticks(range(len(ds)), [str(d) for d in ds])
            a.set_xlabel("h [s]")
            a.set_ylabel("d [periods]")
            a.set_title(f"{ctrl}: {t}", fontsize=8)
    fig.tight_layout()
    return fig


def _margin_table(m) -> Table:
    rows = [[r["controller"], fmt(r["h"]), "unstable at 0" if r["T_d_star"] is None else fmt(r["T_d_star"]),
             "-" if r["T_d_star"] is None else fmt(r["T_d_star"] / r["h"]),
             "yes" if r["crossed"] else "no (lower bound)", fmt(r["resolution_s"]),
             ", ".join(f"{x:g}" for x in r["stable_again_at"]) or "-"] for r in m.delay]
    return Table(["controller", "h [s]", "T_d* [s]", "T_d* / h [periods]", "crossed", "resolution [s]",
                  "rho < 1 again at [s]"], rows, "Delay margin per h: the largest constant sensor delay with "
                                                  "rho < 1 (scan, then bisection of the first crossing).")


def _link_table(m) -> Table | None:
    cells = [c for c in m.cells]
    if not cells:
        return None
    rows = []
    for c in cells:
        def v(key):
            x = c.get(key)
            if x is None:
                return c.get("reason") or "-"
            if x["margin"] is None:
                return "unstable at 0"
            why = {"delay fault rate": ", limited by the delay faults", "top of the family": ", no crossing"}.get(
                x.get("limited_by"), "")
            return (fmt(x["margin"]) + ("" if x["crossed"] else "+") +
                    f" ({x['kind']}, scenario's {fmt(x['nominal'])}{why})")
        ms = c.get("ms_spectral_radius")
        wc = (c.get("jitter") or {}).get("worst_case")
        if not wc:
            worst = "-"
        elif wc["destabilising_amplitude"] is None:
            worst = f"none up to ±{wc['jsr_lower'][-1][0]} (JSR ≥ {fmt(wc['jsr_lower'][-1][1])})"
        else:
            a = wc["destabilising_amplitude"]
            worst = f"±{a} (JSR ≥ {fmt(wc['jsr_lower'][a - 1][1])})"
        rows.append([c["controller"], fmt(c["h"]), c["d"], fmt(c["spectral_radius"]), "-" if ms is None else fmt(ms),
                     v("jitter"), worst, v("loss")])
    return Table(["controller", "h [s]", "d", "rho (constant d)", "ms radius (the scenario's link)", "jitter margin",
                  "worst case: a pattern of ±a destabilises", "loss margin"], rows,
                 "Jitter and loss margins per cell: the largest spread and loss with ms_spectral_radius < 1 "
                 "(+: no crossing, a lower bound: up to the family's top, or to where the loop's horizon D_max cuts "
                 f"more than {FAULT_RATE:.1%} of the runs a step with a delay fault, beyond which the radius of the runs that do "
                 "not fault no longer speaks for the loop); beside the jitter margin the worst case, the "
                 "smallest whole amplitude whose necessary JSR bound is ≥ 1 (some delay pattern of it destabilises "
                 "the loop, however improbable).")


def seed_agreement_table(study) -> Table | None:
    """The two predictions scored on the seeds, one row each (from the study's
    ``mean_square_agreement`` and ``settling_agreement``, written by ``uuvwb stability
    --compare-sweep``): mean-square stable (ms_spectral_radius < 1) and predicted to settle
    (ms_settles).  None when the study was not compared with a sweep."""
    rows = []
    for name, a in (("mean-square stable", getattr(study, "mean_square_agreement", None)),
                    ("predicted to settle", getattr(study, "settling_agreement", None))):
        if not a:
            continue
        low = a["predicted_stable_min_share"]
        rows.append([name, a["cells"], a["predicted_stable_cells"], "-" if low is None else fmt(low),
                     f"{a['all_fail_predicted_unstable']} of {a['all_fail_cells']}", a["false_alarms"],
                     "yes" if a["holds"] else "no"])
    if not rows:
        return None
    return Table(["prediction", "cells", "predicted", "lowest share of stable seeds among them",
                  "cells whose seeds all fail: predicted not", "false alarms (>= 95 % stable, predicted not)",
                  "both rules hold"], rows)


def combined_margins(recs: list[Any]):
    """One margins record from several (e.g. one ``uuvwb stability --margins`` run per h): the
    rows of all, a later record's row replacing an earlier one of the same (controller, h[, d]);
    the plan and link of the last."""
    import dataclasses
    delay = {(r["controller"], r["h"]): r for m in recs for r in m.delay}
    cells = {(c["controller"], c["h"], c["d"]): c for m in recs for c in m.cells}
    return dataclasses.replace(recs[-1], delay=tuple(delay.values()), cells=tuple(cells.values()))


def render_link(records, ctx) -> list[Section]:
    """The section: the link's distribution, the mean-square map beside the stable share, the
    margin curves; each part says what it needs when its record is absent."""
    scd = records["scenario"][-1].scenario
    link = link_distribution(scd)
    blocks: list[Any] = []
    if link["loss_model"] == "gilbert-elliott":
        loss = f"Gilbert-Elliott losses (stationary rate {fmt(link['loss_rate'])})"
    elif link["drop_probability"] > 0:
        loss = f"Bernoulli losses with probability {fmt(link['drop_probability'])}"
    else:
        loss = "no losses"
    blocks.append(Para(f"The scenario's link: the sensor delay is `{link['pattern']}` around d0 = {link['d0']} periods "
                       f"(h = {fmt(link['h'])} s) and the link has {loss}. The delay distribution is what the "
                       "mean-square analysis takes at each cell (the jitter bounds take its worst pattern instead; "
                       "docs/delays.md)."))
    blocks.append(Figure(ctx.figure(link_figure(link), "link_distribution.png"),
                         "The link's delay distribution at the nominal delay (left) and its losses (right)."))
    blocks.append(Table(["sensor delay [periods]", "[s]", "probability"],
                        [[k, fmt(int(k) * link["h"]), fmt(p)] for k, p in link["delays"].items()]))
    study = records["stability"][-1] if records.get("stability") else None
    sweep = records["sweep-summary"][-1] if records.get("sweep-summary") else None
    margins = combined_margins(records["stability-margins"]) if records.get("stability-margins") else None
    rows = mean_square_rows(study, sweep, margins)
    if rows:
        seeds = sorted({r["seeds"] for r in rows if r["seeds"]})
        blocks.append(Figure(ctx.figure(mean_square_figure(rows), "mean_square_map.png"),
                             "Left: the mean-square radius of the linearised loop per cell under the link's "
                             "distribution; right: the share of simulated seeds classed stable in the same cell (- : the "
                             "sweep has no cell at that h and d)."))
        t = seed_agreement_table(study)
        if t is not None:
            settle = ("; predicted to settle also asks that the error the manoeuvre leaves (the initial error "
                      "times the frozen-time growth along the nominal run of the motion) shrink to the tolerance, "
                      "at the error-visible mean-square rate (U frozen for the adaptive law), before the acceptance "
                      "window" if len(t.rows) > 1 else "")
            blocks.append(Para("The two rules scored on the seeds: every cell predicted stable has at least 95 % of "
                               "its seeds stable, and every cell whose seeds all fail is predicted not. Mean-square "
                               f"stable is the radius alone{settle} (docs/stability.md)."))
            blocks.append(t)
        if seeds and min(seeds) < MIN_SEEDS:
            blocks.append(Para(f"The map has {', '.join(map(str, seeds))} seed(s) a cell: a share of so few runs is "
                               f"not a probability. For at least {MIN_SEEDS} seeds a cell: "
                               + mean_square_commands(scd["name"])))
    else:
        blocks.append(Para("No mean-square map: the stability study here has no ms_spectral_radius (it is computed "
                           "with `uuvwb stability`, on by default for a random link, and absent where a study ran without it "
                           "out). The simulated stable share of each cell is in the stability map section. To put "
                           f"the two side by side, with {MIN_SEEDS} seeds a cell: " + mean_square_commands(scd["name"])))
    if records.get("stability-margins"):
        m = combined_margins(records["stability-margins"])
        blocks.append(Figure(ctx.figure(margin_curves_figure(m), "margins.png"),
                             "Margins against h: the delay margin T_d* (rho < 1) and, where computed, the jitter "
                             "and loss margins (mean-square radius < 1); hollow: a lower bound (no crossing up to "
                             "the scan's top); dotted: the scenario's own spread and loss."))
        blocks.append(_margin_table(m))
        t = _link_table(m)
        if t is not None:
            blocks.append(t)
        p = m.plan
        blocks.append(Para(f"Each margin is the first crossing of 1 along a coarse scan ({p['points']} intervals; the "
                           f"delay margin {p['points'] + 2}, its top doubled up to {fmt(p['max_delay_s'])} s until a "
                           f"crossing is found) bisected to {fmt(p['resolution_s'])} s (the delay), "
                           f"{fmt(p['spread_resolution'])} (the spread) and {fmt(p['loss_resolution'])} (the loss). "
                           "Nothing makes the radius monotone in the parameter: a stable interval above the first "
                           "crossing is listed where the scan saw one, and an unstable one narrower than the scan's "
                           "spacing below it would go unseen."))
        if "default" not in p.get("controllers", ["default"]):
            blocks.append(Para("The default report computes the delay margins of fixed U = 0 only (the default law's "
                               "take about a minute an h): `uuvwb stability --scenario "
                               f"{scd['name']} --margins --no-link-margins --controller default --h 0.1,0.2,0.3`."))
        if not p.get("link"):
            blocks.append(Para(f"The jitter and loss margins were not computed here: `"
                               f"{MARGINS_COMMAND}` adds them, then `uuvwb report --from` this report's data/ and "
                               "DIR."))
    else:
        blocks.append(Para(f"No margins: `{MARGINS_COMMAND}`, then `uuvwb report --from` with that folder."))
    return [Section("The link: distribution, mean-square map and margins", "link", blocks)]
