"""The natural frequency of the loaded track against the static load (PNG and PDF).

Per case: the coupled model's fundamental slab mode (solid, markers), the single-mass Eq. 5
estimate at the same isolator stiffness (dashed), the lowest mode of the band of slab modes
(dotted) and the paper's printed frequency (range) at the nominal load (square).
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt

from fstdyn.runtime.case.modal import ModalReport, sweep_arrays
from fstdyn.runtime.report.modes import paper_frequency


def frequency_vs_load(sweeps: dict[str, list[ModalReport]], path: Path) -> list[Path]:
    """One figure of every case's sweep; writes path.png and path.pdf, returns both."""
    fig, ax = plt.subplots(figsize=(8, 5.2), constrained_layout=True)
    for name, reports in sweeps.items():
        a = sweep_arrays(reports)
        line, = ax.plot(a["load"], a["coupled"], "o-", lw=1.6, label=f"{name}: coupled model")
        c = line.get_color()
        ax.plot(a["load"], a["eq5"], "--", color=c, lw=1.2, label=f"{name}: Eq. 5, slab alone")
        ax.plot(a["load"], a["band_lo"], ":", color=c, lw=1.0,
                label=f"{name}: lowest slab mode (band {a['band_lo'].min():.1f}-"
                      f"{a['band_hi'].max():.0f} Hz)")
        printed = paper_frequency(name)
        if printed:
            lo, *hi = (float(v) for v in printed.replace("–", "-").split("-"))
            hi = hi[0] if hi else lo
            ax.errorbar([1.0], [(lo + hi) / 2], yerr=[[(hi - lo) / 2]], fmt="s", color=c, ms=5,
                        capsize=4, mfc="white", label=f"{name}: paper, {printed} Hz")
    ax.set_xlabel("static wheel load / nominal P0 (-)   (0 = empty track)")
    ax.set_ylabel("natural frequency (Hz)")
    ax.set_title("Fundamental slab mode of the loaded track (train standing, bogie over the slab)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    out = []
    for ext in ("png", "pdf"):
        p = path.with_suffix(f".{ext}")
        fig.savefig(p, dpi=130)
        out.append(p)
    plt.close(fig)
    return out
