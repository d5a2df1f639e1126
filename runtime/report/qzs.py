"""Tables of the isolator groups' static mechanics: terminal, CSV and Markdown.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from fstdyn.runtime.core.groups import KN_PER_MM, MM, Group
from fstdyn.runtime.core.isolator import Evaluation, force, stiffness

# ---------------------------------------------------------------------------------------------
# Output: terminal table, CSV, Markdown

def _f(v, fmt=".2f", none="—"):
    return none if v is None else format(v, fmt)


def _geom(g: Group):
    """(L mm, l_hat) as shown: a linear spring has no NSE geometry."""
    if g.is_linear and not g.geometry_given:
        return None, None
    return g.L_mm, g.l_hat


def row(ev: Evaluation) -> dict:
    """One CSV row, user units in the headers."""
    g = ev.group
    L_mm, lh = _geom(g)
    rests = " ".join(f"{x / MM:+.4f}" for x in ev.stable_rests) if not ev.usable else ""
    return {
        "group": g.name, "source": g.source,
        "Kv [kN/mm]": f"{g.Kv_kN_per_mm:.6g}", "alpha [-]": f"{g.alpha:.6g}",
        "L [mm]": "" if L_mm is None else f"{L_mm:.6g}", "l_hat [-]": "" if lh is None else f"{lh:.6g}",
        "limit [mm]": f"{ev.limit / MM:.6g}", "mass [kg]": f"{ev.mass:.6g}",
        "K(0) [kN/mm]": f"{ev.K0 / KN_PER_MM:.6f}",
        "K_min [kN/mm]": f"{ev.K_min / KN_PER_MM:.6f}", "x at K_min [mm]": f"{ev.x_K_min / MM:.6f}",
        "K_max [kN/mm]": f"{ev.K_max / KN_PER_MM:.6f}", "x at K_max [mm]": f"{ev.x_K_max / MM:.6f}",
        "F(+limit) [kN]": f"{ev.F_limit / 1e3:.6f}",
        "K>0 on range": "yes" if ev.positive else "no",
        "f_min [Hz]": _f(ev.f_min, ".6f", ""), "f_max [Hz]": _f(ev.f_max, ".6f", ""),
        "f_min/f_case1 [-]": _f(ev.ratio_min, ".6f", ""), "f_max/f_case1 [-]": _f(ev.ratio_max, ".6f", ""),
        "status": ev.status, "stable rests [mm]": rests,
        "reason": ev.reason, "notes": "; ".join(ev.notes),
    }


def write_csv(evs: list[Evaluation], path: Path) -> Path:
    rows = [row(e) for e in evs]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


_USABLE_COLS = [("group", "", "l"), ("Kv", "kN/mm", "r"), ("alpha", "-", "r"), ("L", "mm", "r"),
                ("l_hat", "-", "r"), ("K(0)", "kN/mm", "r"), ("K min–max", "kN/mm", "r"),
                ("F(+limit)", "kN", "r"), ("K>0", "", "l"), ("f min–max", "Hz", "r"),
                ("f/f(case1)", "-", "r"), ("source", "", "l")]
_UNUSABLE_COLS = [("group", "", "l"), ("Kv", "kN/mm", "r"), ("alpha", "-", "r"), ("L", "mm", "r"),
                  ("l_hat", "-", "r"), ("K(0)", "kN/mm", "r"), ("K min", "kN/mm", "r"),
                  ("F(+limit)", "kN", "r"), ("reason", "", "l")]


def _params(g: Group) -> list[str]:
    L_mm, lh = _geom(g)
    return [g.name, f"{g.Kv_kN_per_mm:g}", f"{g.alpha:g}", _f(L_mm, "g"), _f(lh, "g")]


def _usable_cells(e: Evaluation) -> list[str]:
    return [*_params(e.group), f"{e.K0 / KN_PER_MM:.2f}",
            f"{e.K_min / KN_PER_MM:.2f}–{e.K_max / KN_PER_MM:.2f}", f"{e.F_limit / 1e3:.2f}",
            "yes", f"{e.f_min:.2f}–{e.f_max:.2f}", f"{e.ratio_min:.3f}–{e.ratio_max:.3f}",
            e.group.source]


def _unusable_cells(e: Evaluation) -> list[str]:
    return [*_params(e.group), f"{e.K0 / KN_PER_MM:.2f}", f"{e.K_min / KN_PER_MM:.2f}",
            f"{e.F_limit / 1e3:.2f}", e.reason]


def _heading(evs: list[Evaluation]) -> str:
    e = evs[0]
    return (f"QZS isolator groups over |x| <= {e.limit / MM:g} mm; supported mass {e.mass:g} kg "
            f"per isolator; F(+limit) = bearing capacity; f = sqrt(K/m)/(2 pi); "
            f"f/f(case1) = sqrt(K / 10 kN/mm) (Table 4 case 1)")


def _text_table(cols, rows) -> list[str]:
    heads = [c[0] for c in cols]
    units = [f"[{c[1]}]" if c[1] else "" for c in cols]
    widths = [max(len(h), len(u), *(len(r[i]) for r in rows)) for i, (h, u) in
              enumerate(zip(heads, units))]

    def line(cells):
        out = [(c.ljust(w) if col[2] == "l" else c.rjust(w))
               for c, w, col in zip(cells, widths, cols)]
        return "  ".join(out).rstrip()

    return [line(heads), line(units), "  ".join("-" * w for w in widths), *map(line, rows)]


def format_table(evs: list[Evaluation]) -> str:
    """The terminal table: usable groups, then the unusable ones with their reasons."""
    ok = [e for e in evs if e.usable]
    bad = [e for e in evs if not e.usable]
    out = [_heading(evs), ""]
    if ok:
        out += _text_table(_USABLE_COLS, [_usable_cells(e) for e in ok])
    else:
        out.append("(no usable group)")
    if bad:
        out += ["", "UNUSABLE (stiffness not positive on the range; not tabulated above):"]
        for e in bad:
            out.append(f"  {e.group.name}: {e.reason}")
    notes = [(e.group.name, n) for e in evs for n in e.notes]
    if notes:
        out += ["", "Notes:"] + [f"  {name}: {n}" for name, n in notes]
    return "\n".join(out)


def _md_table(cols, rows) -> list[str]:
    head = "| " + " | ".join(f"{c[0]} [{c[1]}]" if c[1] else c[0] for c in cols) + " |"
    sep = "|" + "|".join(":---" if c[2] == "l" else "---:" for c in cols) + "|"
    return [head, sep] + ["| " + " | ".join(r) + " |" for r in rows]


def format_markdown(evs: list[Evaluation]) -> str:
    ok = [e for e in evs if e.usable]
    bad = [e for e in evs if not e.usable]
    out = ["# QZS isolator parameter groups", "", _heading(evs) + ".", ""]
    if ok:
        out += ["## Usable groups", ""] + _md_table(_USABLE_COLS, [_usable_cells(e) for e in ok])
    if bad:
        out += ["", "## UNUSABLE groups", "",
                "Stiffness not positive at equilibrium or on the range; no frequency is given.", ""]
        out += _md_table(_UNUSABLE_COLS, [_unusable_cells(e) for e in bad])
    notes = [(e.group.name, n) for e in evs for n in e.notes]
    if notes:
        out += ["", "## Notes", ""] + [f"- {name}: {n}" for name, n in notes]
    return "\n".join(out) + "\n"


def curves(evs: list[Evaluation], span: float = 4.0 / 3.0, n: int = 801) -> dict:
    """x (m), K (N/m), F (N) of each group over |x| <= span * limit, for the plots."""
    out = {}
    for e in evs:
        x = np.linspace(-span * e.limit, span * e.limit, n)
        out[e.group.name] = (x, stiffness(e.group, x), force(e.group, x))
    return out
