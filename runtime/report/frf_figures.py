"""Figures of the loaded track's frequency response (PNG and PDF), one per input: (a) the
force into the invert per unit input, floating slab track beside the reference track (slabs held
to the invert); (b) the rail's and the slab's displacement per unit input; (c) the insertion
loss per 1/3-octave band and on the grid.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from fstdyn.runtime.case.modal import FrequencyResponse
from fstdyn.runtime.core import frf
from fstdyn.runtime.report.frf import ratio_unit


def frf_figure(r: FrequencyResponse, inp: str, path: Path) -> list[Path]:
    """The figure of one input; writes path.png and path.pdf, returns both."""
    i = r.inputs.index(inp)
    o = {name: r.outputs.index(name) for name in r.outputs}
    fig, (a, b, c) = plt.subplots(3, 1, figsize=(8, 10), sharex=True, constrained_layout=True)
    f = r.f_hz
    for name, ls in (("invert_all", "-"), ("invert_observed", "--")):
        line, = a.loglog(f, np.abs(r.H[:, o[name], i]), ls, lw=1.2,
                         label=f"floating slab, {'all isolators' if name == 'invert_all' else 'observed slab'}")
        a.loglog(f, np.abs(r.H_ref[:, o[name], i]), ls, lw=1.0, color="0.5",
                 label=f"reference, {'all fasteners' if name == 'invert_all' else 'observed slab'}")
    a.set_ylabel(f"force into invert ({ratio_unit('invert_all', inp)})")
    a.legend(fontsize=8)
    b.loglog(f, np.abs(r.H[:, o["rail"], i]), lw=1.2, label="rail (floating slab)")
    b.loglog(f, np.abs(r.H_ref[:, o["rail"], i]), lw=1.0, color="0.5", label="rail (reference)")
    b.loglog(f, np.abs(r.H[:, o["slab"], i]), lw=1.2, label="observed slab, mid-point")
    b.set_ylabel(f"displacement ({ratio_unit('rail', inp)})")
    b.legend(fontsize=8)
    c.semilogx(f, r.insertion_loss_spectrum("invert_all", inp), lw=0.8, color="0.6",
               label="all isolators, spectrum")
    c.step(r.bands.centre, r.insertion_loss("invert_all", inp), where="mid", lw=1.6,
           label="all isolators, 1/3-octave bands")
    c.step(r.bands.centre, r.insertion_loss("invert_observed", inp), where="mid", lw=1.2,
           ls="--", label="observed slab, 1/3-octave bands")
    c.axhline(0.0, color="k", lw=0.6)
    c.set_ylabel("insertion loss (dB)")
    c.set_xlabel("frequency (Hz)")
    c.legend(fontsize=8)
    for ax in (a, b, c):
        ax.grid(alpha=0.3, which="both")
    fig.suptitle(f"{r.case}: {frf.INPUTS[inp][1]} (load factor {r.load_factor:g})", fontsize=10)
    out = []
    for ext in ("png", "pdf"):
        p = path.with_suffix(f".{ext}")
        fig.savefig(p, dpi=130)
        out.append(p)
    plt.close(fig)
    return out
