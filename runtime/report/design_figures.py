"""Figures of `fstdyn design`, in the print layout of report/figures.py (PNG and PDF, caption and
metadata at the foot). Input: ``DesignResult.to_dict()`` records.

- :func:`design_figure`: one design; (a) the force into the invert per 1/3-octave band, the
  design beside the reference track (slabs held to the invert), frequency domain; (b) the
  isolator force per band in the time-domain check (RMS, kN), where it was simulated.
- :func:`tradeoff_figure`: for each deflection limit the best steel spring and the best QZS
  isolator; (a) the force into the invert (5-80 Hz energy, dB), (b) the natural frequency under
  load, (c) the insertion loss per 1/3-octave band at each limit.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from fstdyn.runtime.optimize.design import fmt_design
from fstdyn.runtime.report.design import fundamental_hz
from fstdyn.runtime.report import figures as report_figures
from fstdyn.runtime.report.figures import new_figure, save_figure, styled

STYLE = {"steel spring": ("C0", "o"), "QZS": ("C3", "s")}
#: what the force into the invert is per unit of (dB re 1 (N/N)^2 Hz: per newton on the rail)
J_UNIT = "dB re 1 (N/N)$^2$ Hz"


@styled
def design_figure(r: dict, path: Path, meta: Mapping | None = None) -> list[Path]:
    """The best design of one `fstdyn design` run; writes path.png and path.pdf."""
    v = r["verification"]
    fig, axes = new_figure(1, 2 if v else 1, report_figures.DOUBLE_COLUMN_IN, 3.2)
    p = r["properties"]
    bands = np.array(p["bands_hz"])
    a = axes[0, 0]
    J = np.array(p["invert_force_dB"])
    a.plot(bands, J, "-o", ms=3, color=STYLE[r["kind"]][0], label=f"best {r['kind']}")
    a.plot(bands, J + np.array(p["insertion_loss_dB"]), "--", color="0.5",
           label="reference track (slabs held)")
    report_figures.band_axis(a, bands)
    a.set_ylabel(f"force into the invert ({J_UNIT})")
    a.set_title("(a) frequency domain, train standing", fontsize=8)
    a.grid(alpha=0.3)
    if v:
        b = axes[0, 1]
        vb = np.array(v["bands_hz"])
        b.plot(vb, np.array(v["isolator_force_band_N"]) / 1e3, "-s", ms=3,
               color=STYLE[r["kind"]][0], label="isolator force, simulated")
        report_figures.band_axis(b, vb)
        b.set_yscale("log")
        b.set_ylabel("isolator force, RMS per band (kN)")
        verdict = "safe" if v["safe"] else "NOT SAFE"
        b.set_title(f"(b) time domain: slab {v['max_slab_mm']:.2f} mm, rail "
                    f"{v['max_rail_mm']:.2f} mm, {verdict}", fontsize=8)
        b.grid(alpha=0.3, which="both")
    report_figures.figure_legend(fig, axes.ravel().tolist())
    title = (f"Design for the force into the invert, static deflection <= "
             f"{r['static_limit_mm']:.3g} mm\n{_design(r)}")          # two lines: it fits
    fig.suptitle(title)
    return save_figure(fig, Path(path), {"title": title.replace("\n", ": "), **(meta or {})})


def _design(r: dict) -> str:
    best = r["screening"]["best"]
    return fmt_design(best["values"]) if best else "none"


@styled
def tradeoff_figure(rows: list[dict], path: Path, meta: Mapping | None = None) -> list[Path]:
    """rows: DesignResult.to_dict() of each (kind, limit); writes path.png and path.pdf."""
    fig, axes = new_figure(1, 3, report_figures.DOUBLE_COLUMN_IN, 3.4)
    a, b, c = axes[0]
    limits = sorted({r["static_limit_mm"] for r in rows})
    for kind, (col, mk) in STYLE.items():
        rs = sorted((r for r in rows if r["kind"] == kind and r["screening"]["best"]),
                    key=lambda r: r["static_limit_mm"])
        x = [r["static_limit_mm"] for r in rs]
        a.plot(x, [r["screening"]["best"]["objective_dB"] for r in rs], "-" + mk, color=col,
               ms=3, label=kind)
        f = [fundamental_hz(r["properties"]) for r in rs]     # NaN: not one clear mode
        b.plot(x, f, "-" + mk, color=col, ms=3, label=f"{kind}, coupled")
        b.plot(x, [r["properties"]["f_eq5_hz"] for r in rs], ":" + mk, color=col, mfc="none",
               ms=3, label=f"{kind}, Eq. 5")
        for k, r in enumerate(rs):
            p = r["properties"]
            c.plot(p["bands_hz"], p["insertion_loss_dB"], "-" + mk, color=col, ms=2, lw=1.0,
                   alpha=0.35 + 0.65 * k / max(len(rs) - 1, 1))
    a.set(xlabel="static deflection limit (mm)", ylabel=f"J, 5-80 Hz ({J_UNIT})")
    a.set_title("(a) force into the invert", fontsize=8)
    b.set(xlabel="static deflection limit (mm)", ylabel="natural frequency under load (Hz)")
    b.set_title("(b) fundamental slab mode", fontsize=8)
    report_figures.band_axis(c, np.array(rows[0]["properties"]["bands_hz"]))
    c.set_xlabel("1/3-octave band (Hz)")
    c.set_ylabel("insertion loss (dB)")
    c.set_title("(c) insertion loss", fontsize=8)
    c.text(0.97, 0.04, "darker: larger limit", transform=c.transAxes, ha="right", fontsize=6)
    c.axhline(0, color="k", lw=0.6)
    for ax in (a, b):
        ax.set_xticks(limits)
    for ax in (a, b, c):
        ax.grid(alpha=0.3)
    report_figures.figure_legend(fig, [b])
    title = "Best steel spring and best QZS isolator against the static deflection limit"
    fig.suptitle(title)
    return save_figure(fig, Path(path), {"title": title, **(meta or {})})
