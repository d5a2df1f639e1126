"""The design trade-off figure (`fstdyn design`, docs/model.md "Design for the force into the
invert"): for each deflection limit, the best steel spring and the best QZS isolator; (a) the
force into the invert (5-80 Hz energy, dB), (b) the natural frequency under load, (c) the
insertion loss per 1/3-octave band at each limit.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt

STYLE = {"steel spring": ("tab:blue", "o"), "QZS": ("tab:red", "s")}


def tradeoff_figure(rows: list[dict], path: Path) -> list[Path]:
    """rows: DesignResult.to_dict() of each (kind, limit); writes path.png and .pdf."""
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(13, 4), constrained_layout=True)
    limits = sorted({r["limit_mm"] for r in rows})
    for kind, (col, mk) in STYLE.items():
        rs = sorted((r for r in rows if r["kind"] == kind), key=lambda r: r["static_limit_mm"])
        x = [r["static_limit_mm"] for r in rs]
        a.plot(x, [r["screening"]["best"]["objective_dB"] for r in rs], "-" + mk, color=col,
               label=kind)
        # a coupled fundamental far from Eq. 5 is not one clear slab bounce mode: not drawn
        f = [p["f_natural_hz"] if p["f_natural_hz"] < 2 * p["f_eq5_hz"] else float("nan")
             for p in (r["properties"] for r in rs)]
        b.plot(x, f, "-" + mk, color=col, label=f"{kind}, coupled")
        b.plot(x, [r["properties"]["f_eq5_hz"] for r in rs], ":" + mk, color=col, mfc="none",
               label=f"{kind}, Eq. 5")
        for k, r in enumerate(rs):
            p = r["properties"]
            c.semilogx(p["bands_hz"], p["insertion_loss_dB"], "-" + mk, color=col, ms=3,
                       alpha=0.35 + 0.65 * k / max(len(rs) - 1, 1),
                       label=f"{kind}, {r['static_limit_mm']:g} mm")
    a.set(xlabel="static deflection limit [mm]", ylabel="force into the invert, 5-80 Hz "
          "[dB re 1 (N/N)$^2$ Hz]", title="(a) transmitted force")
    b.set(xlabel="static deflection limit [mm]", ylabel="natural frequency under load [Hz]",
          title="(b) fundamental slab mode")
    c.set(xlabel="1/3-octave band [Hz]", ylabel="insertion loss [dB]",
          title="(c) insertion loss (darker: larger limit)")
    c.axhline(0, color="k", lw=0.6)
    for ax in (a, b):
        ax.set_xticks(limits)
        ax.grid(alpha=0.3)
        ax.legend()
    c.set_xticks([5, 10, 20, 40, 80], ["5", "10", "20", "40", "80"])
    c.xaxis.set_minor_formatter(plt.NullFormatter())
    c.grid(alpha=0.3, which="both")
    c.legend(fontsize=6, ncol=2)
    out = []
    for ext in ("png", "pdf"):
        p = Path(path).with_suffix(f".{ext}")
        fig.savefig(p, dpi=130)
        out.append(p)
    plt.close(fig)
    return out
