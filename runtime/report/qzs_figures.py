"""Stiffness– and force–displacement curves of the paper's Figs. 2, 3, 4 and 6 (PNG and PDF).

Each figure has (a) K(x) in kN/mm and (b) F(x) in kN against x in mm, the displacement limit
drawn at ±limit, and the stable rests of bistable groups marked. A paper figure is drawn when
all its groups were evaluated (named ``figNN_…`` by its number); groups outside every drawn
paper figure go into one more figure, ``qzs_selected_groups``. Print layout as in
:mod:`fstdyn.runtime.report.figures`: double column, one legend below the panels.
"""
from __future__ import annotations

from pathlib import Path

from fstdyn.runtime.core.groups import (
    KN_PER_MM,
    MM,
)
from fstdyn.runtime.report.figures import (
    DOUBLE_COLUMN_IN,
    figure_legend,
    new_figure,
    save_figure,
    styled,
)

FIGURES = [
    ("fig02_table1_cases1-3", "Fig. 2 — Table 1 cases 1–3: NSE original length L",
     ["T1-1", "T1-2", "T1-3"]),
    ("fig03_table1_cases3-5", "Fig. 3 — Table 1 cases 3–5: NSE length ratio $\\hat{l}$",
     ["T1-3", "T1-4", "T1-5"]),
    ("fig04_table1_cases5-10", "Fig. 4 — Table 1 cases 5–10: PSE stiffness and stiffness ratio "
     "(cases 5–6 with Table 1's $\\hat{l}$ = 0.7)", [f"T1-{i}" for i in range(5, 11)]),
    ("fig06_table4_cases1-5", "Fig. 6 — Table 4 cases 1–5", [f"case{i}" for i in range(1, 6)]),
]


def _label(e) -> str:
    g = e.group
    if g.is_linear:
        s = f"{g.name}: linear spring, Kv = {g.Kv_kN_per_mm:g} kN/mm"
    else:
        s = (f"{g.name}: Kv = {g.Kv_kN_per_mm:g} kN/mm, α = {g.alpha:g}, L = {g.L_mm:g} mm, "
             f"$\\hat{{l}}$ = {g.l_hat:g}")
    return s if e.usable else s + " — UNUSABLE (K ≤ 0)"


def _figure(title: str, evs, data, limit: float):
    n_rows = len(evs) + sum(1 for e in evs if not e.usable)
    fig, axes = new_figure(1, 2, DOUBLE_COLUMN_IN, 3.2 + 0.13 * n_rows)
    axK, axF = axes[0]
    for i, e in enumerate(evs):
        x, K, F = data[e.group.name]
        ls = "-" if e.usable else "--"
        colour = f"C{i % 10}"
        axK.plot(x / MM, K / KN_PER_MM, ls, lw=1.2, color=colour, label=_label(e))
        axF.plot(x / MM, F / 1e3, ls, lw=1.2, color=colour, label=_label(e))
        if not e.usable:
            rests = e.stable_rests
            axF.plot([r / MM for r in rests], [0.0] * len(rests), "o", color=colour,
                     ms=4, mfc="white", label=f"{e.group.name}: stable rests (F = 0)")
    for ax, ylabel in ((axK, "stiffness K (kN/mm)"), (axF, "supporting force F (kN)")):
        for s in (-1, 1):
            ax.axvline(s * limit / MM, color="0.35", lw=0.9, ls=":",
                       label=f"±{limit / MM:g} mm limit" if s > 0 else None)
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.axvline(0.0, color="0.8", lw=0.5)
        ax.set_xlabel("displacement x (mm), positive downward")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    axK.set_title("(a) stiffness–displacement")
    axF.set_title("(b) force–displacement")
    figure_legend(fig, axes, ncols=2)
    fig.suptitle(title)
    return fig


@styled
def write_figures(evs, data: dict, out_dir: Path) -> list[Path]:
    """Draw the paper figures covered by `evs` (and the rest as 'selected groups')."""
    out_dir = Path(out_dir)
    by_name = {e.group.name: e for e in evs}
    limit = evs[0].limit
    plans, covered = [], set()
    for stem, title, names in FIGURES:
        if all(n in by_name for n in names):
            plans.append((stem, title, [by_name[n] for n in names]))
            covered.update(names)
    rest = [e for e in evs if e.group.name not in covered]
    if rest:
        plans.append(("qzs_selected_groups", "Selected QZS isolator groups", rest))
    written = []
    for stem, title, group_evs in plans:
        fig = _figure(title, group_evs, data, limit)
        setup = (f"static isolator law; groups {', '.join(e.group.name for e in group_evs)}; "
                 f"limit ±{limit / MM:g} mm, supported mass {group_evs[0].mass:g} kg")
        written += save_figure(fig, out_dir / stem, {"title": title, "setup": setup})
    return written
