"""Figures of the analysis, drawn from saved sweep / influence records only (never re-running)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

from .sweep import CLASSES, condition_label  # noqa: E402

CLASS_COLORS = {"stable": "#3a9d3a", "bounded-poor": "#f0a030", "unstable": "#c83232"}


def heat_map_figure(cells: list[dict], controller: str, analytic_h_max: dict[str, float] | None = None):
    """Heat map of one controller: one panel per condition (noise, M_lower, delta-d), h on the x
    axis, d_s0 on the y axis, colour = cell class, text = stable seeds / seeds.  The empirical
    boundary (largest stable d per h) is drawn as a step line and the analytic h_max of the
    design conditions (55)-(57) as a dashed vertical line."""
    mine = [c for c in cells if c["controller"] == controller]
    conds = sorted({condition_label(c) for c in mine})
    n = max(len(conds), 1)
    ncol = min(n, 3)
    nrow = int(np.ceil(n / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.3 * ncol, 3.6 * nrow), squeeze=False)
    cmap = ListedColormap([CLASS_COLORS[k] for k in CLASSES])
    for ax, cond in zip(axes.ravel(), conds):
        cc = [c for c in mine if condition_label(c) == cond]
        hs = sorted({c["h"] for c in cc})
        ds = sorted({c["d"] for c in cc})
        grid = np.full((len(ds), len(hs)), np.nan)
        for c in cc:
            i, j = ds.index(c["d"]), hs.index(c["h"])
            grid[i, j] = CLASSES.index(c["class"])
            ax.text(j, i, f"{c['n_stable']}/{c['seeds']}", ha="center", va="center", fontsize=7)
        ax.imshow(np.ma.masked_invalid(grid), origin="lower", cmap=cmap, vmin=-0.5, vmax=2.5, aspect="auto")
        ax.set_xticks(range(len(hs)), [f"{h:g}" for h in hs])
        ax.set_yticks(range(len(ds)), [str(d) for d in ds])
        ax.set_xlabel("h [s]")
        ax.set_ylabel("d_s0 [samples]  (T_d = d h)")
        # boundary: largest d with every d' <= d stable, per h
        bx, by = [], []
        for j, h in enumerate(hs):
            top = -0.5
            for i, d in enumerate(ds):
                if grid[i, j] != 0:
                    break
                top = i + 0.5
            bx += [j - 0.5, j + 0.5]
            by += [top, top]
        ax.plot(bx, by, "k-", lw=2, label="empirical boundary")
        if analytic_h_max and cond.split(",")[1].strip() in analytic_h_max:
            ha = analytic_h_max[cond.split(",")[1].strip()]
            if np.isfinite(ha):
                xpos = float(np.interp(ha, hs, range(len(hs)), left=-0.5, right=len(hs) - 0.5)) if len(hs) > 1 else 0
                ax.axvline(xpos, color="k", ls="--", lw=1.2, label=f"analytic h_max = {ha:.3g} s")
        ax.set_title(cond, fontsize=8)
        ax.legend(fontsize=6, loc="upper right")
    for ax in axes.ravel()[len(conds):]:
        ax.axis("off")
    fig.suptitle(f"stability map: {controller}  (green stable, orange bounded-poor, red unstable)")
    fig.tight_layout()
    return fig


def boundary_figure(h_max_rows: list[dict], analytic_h_max: float | None = None):
    """Stability boundary h_max(T_d): per controller and condition, the largest stable h of each
    delay plotted against T_d = d h_max, with the analytic h_max of (55)-(57) on the same axes."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    groups: dict[tuple, list] = {}
    for r in h_max_rows:
        if r["h_max"] is not None:
            groups.setdefault((r["controller"], r["condition"]), []).append(r)
    for (ctrl, cond), rows in sorted(groups.items()):
        rows = sorted(rows, key=lambda r: r["d"])
        ax.plot([r["h_max"] * r["d"] for r in rows], [r["h_max"] for r in rows], "o-", lw=1, ms=3,
                label=f"{ctrl} ({cond})")
    if analytic_h_max is not None and np.isfinite(analytic_h_max):
        ax.axhline(analytic_h_max, color="k", ls="--", label=f"analytic h_max (55)-(57) = {analytic_h_max:.3g} s")
    ax.set_xlabel("T_d = d h at the boundary [s]")
    ax.set_ylabel("largest stable h [s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, loc="best")
    ax.set_title("stability boundary h_max(T_d)")
    fig.tight_layout()
    return fig


def influence_figure(ranking: list[dict], responses: tuple[str, ...]):
    """Bar chart: main effect of each influence variable on each response."""
    fig, axes = plt.subplots(1, len(responses), figsize=(5 * len(responses), 3.8), squeeze=False)
    for ax, resp in zip(axes[0], responses):
        rows = sorted(ranking, key=lambda r: -abs(r["effects"][resp]["main_effect"]))
        names = [r["variable"] for r in rows]
        vals = [r["effects"][resp]["main_effect"] for r in rows]
        ax.barh(names[::-1], vals[::-1], color=["#c83232" if v > 0 else "#3a6dc8" for v in vals[::-1]])
        ax.axvline(0, color="k", lw=0.8)
        ax.set_title(resp, fontsize=9)
        ax.set_xlabel("main effect (high - low level)")
        ax.grid(alpha=0.3, axis="x")
    fig.suptitle("influence ranking (two-level designed experiment)")
    fig.tight_layout()
    return fig
