"""Tables of the loaded track's natural frequencies (`fstdyn modes`): terminal, CSV, Markdown.

The paper's printed natural frequencies (Section 4, runtime/data/paper_section4.toml) are shown
beside the coupled ones and the single-mass (Eq. 5) estimate at the same operating stiffness.
"""
from __future__ import annotations

import csv
from pathlib import Path

from fstdyn.runtime.case.modal import ModalReport
from fstdyn.runtime.report.case import paper


def paper_frequency(case: str) -> str:
    """The paper's natural frequency (range) for a Table 4 case, as printed ('' for others)."""
    return str(paper()["cases"].get(case, {}).get("natural_frequency_text", ""))


def _modes_lines(r: ModalReport) -> list[str]:
    out = [f"{'f [Hz]':>8} {'zeta [%]':>8}  {'role':22s} {'shape':8s} {'obs. slab':>9} "
           f"{'bounce':>7} {'pitch':>6} {'slabs':>6} {'rail':>6} {'car':>6}  car part"]
    for m in r.rows:
        out.append(f"{m['f [Hz]']:8.3f} {m['zeta [%]']:8.2f}  {m['role']:22s} {m['shape']:8s} "
                   f"{m['observed slab share [-]']:9.2f} {m['observed bounce share [-]']:7.2f} "
                   f"{m['observed pitch share [-]']:6.2f} {m['slabs share [-]']:6.2f} "
                   f"{m['rail share [-]']:6.2f} {m['car share [-]']:6.2f}  {m['car part']}")
    return out


def modes_text(r: ModalReport) -> str:
    """The modes of one operating point as a terminal table with its heading lines."""
    where = ("empty track (no train on it)" if r.load_factor == 0 else
             f"train standing, first wheel at {r.x_front_m:.2f} m, load factor {r.load_factor:g} "
             f"(wheel load {r.wheel_load_kN:.1f} kN)")
    f = r.fundamental
    paper_f = paper_frequency(r.case)
    lines = [f"{r.case}: {where}",
             f"  observed slab: static mid-point displacement {r.slab_displacement_mm:.3f} mm, "
             f"isolator stiffness there {r.isolator_stiffness_kN_mm:.2f} kN/mm (mean of its isolators)",
             f"  fundamental slab mode (largest bounce share of the observed slab): "
             f"{f['f [Hz]']:.2f} Hz, damping {f['zeta [%]']:.2f} %",
             f"  single mass (Eq. 5, slab alone on its isolators at that stiffness): {r.eq5_hz:.2f} Hz"
             + (f"; the paper prints {paper_f} Hz" if paper_f else ""),
             f"  band of slab modes (most of the energy in the slabs, below 40 Hz): "
             f"{r.band_hz[0]:.2f}-{r.band_hz[1]:.2f} Hz, {r.band_count} modes",
             "  shares: each mode's kinetic energy in the observed slab (its bounce, its pitch), "
             "in all slabs, the rail and the car"]
    return "\n".join(lines + ["  " + s for s in _modes_lines(r)])


def sweep_text(reports: list[ModalReport]) -> str:
    """The load sweep of one or more cases as a terminal table."""
    head = (f"{'case':10s} {'load':>5} {'P [kN]':>7} {'z_s [mm]':>8} {'K [kN/mm]':>9} "
            f"{'coupled [Hz]':>12} {'zeta [%]':>8} {'Eq. 5 [Hz]':>10} {'band [Hz]':>13} {'paper [Hz]':>10}")
    lines = [head]
    for r in reports:
        s = r.summary_row()
        lines.append(f"{r.case:10s} {r.load_factor:5.2f} {r.wheel_load_kN:7.1f} "
                     f"{r.slab_displacement_mm:8.3f} {r.isolator_stiffness_kN_mm:9.2f} "
                     f"{s['coupled slab mode [Hz]']:12.2f} {s['its damping [%]']:8.2f} "
                     f"{r.eq5_hz:10.2f} {r.band_hz[0]:6.2f}-{r.band_hz[1]:<6.2f} "
                     f"{paper_frequency(r.case):>10}")
    return "\n".join(lines)


def sweep_markdown(reports: list[ModalReport]) -> str:
    """The load sweep as a Markdown table (the docs' table)."""
    lines = ["| case | load factor | wheel load (kN) | slab static displacement (mm) | isolator K "
             "(kN/mm) | coupled slab mode (Hz) | damping (%) | Eq. 5 single mass (Hz) | slab band "
             "(Hz) | paper (Hz) |", "|:---|" + "---:|" * 9]
    for r in reports:
        f = r.fundamental
        lines.append(f"| {r.case} | {r.load_factor:g} | {r.wheel_load_kN:.1f} | "
                     f"{r.slab_displacement_mm:.3f} | {r.isolator_stiffness_kN_mm:.2f} | "
                     f"{f['f [Hz]']:.2f} | {f['zeta [%]']:.2f} | {r.eq5_hz:.2f} | "
                     f"{r.band_hz[0]:.2f}–{r.band_hz[1]:.2f} | {paper_frequency(r.case)} |")
    return "\n".join(lines) + "\n"


def write_csv(rows: list[dict], path: Path) -> Path:
    """Rows (dicts with the same keys, user units in the keys) as CSV."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()}
                    for r in rows)
    return path
