"""Figures of the loaded track's frequency response (PNG and PDF), one per input: (a) the
force into the invert per unit input, floating slab track beside the reference track (slabs held
to the invert); (b) the rail's and the slab's displacement per unit input; (c) the insertion
loss per 1/3-octave band and on the grid.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from fstdyn.runtime.case.modal import FrequencyResponse
from fstdyn.runtime.core import frf
from fstdyn.runtime.report.figures import DOUBLE_COLUMN_IN, new_figure, save_figure, styled
from fstdyn.runtime.report.frf import ratio_unit


#: Each panel's legend to its right, outside the data (constrained layout makes room).
BESIDE = {"loc": "center left", "bbox_to_anchor": (1.01, 0.5), "fontsize": 6}


@styled
def frf_figure(r: FrequencyResponse, inp: str, path: Path, meta: Mapping | None = None) -> list[Path]:
    """The figure of one input, in the print layout of report/figures.py (caption and metadata
    from `meta`); writes path.png and path.pdf, returns both."""
    i = r.inputs.index(inp)
    o = {name: r.outputs.index(name) for name in r.outputs}
    fig, axes = new_figure(3, 1, DOUBLE_COLUMN_IN, 8.0, sharex=True)
    a, b, c = axes[:, 0]
    f = r.f_hz
    for name, ls in (("invert_all", "-"), ("invert_observed", "--")):
        line, = a.loglog(f, np.abs(r.H[:, o[name], i]), ls, lw=1.2,
                         label=f"floating slab, {'all isolators' if name == 'invert_all' else 'observed slab'}")
        a.loglog(f, np.abs(r.H_ref[:, o[name], i]), ls, lw=1.0, color="0.5",
                 label=f"reference, {'all fasteners' if name == 'invert_all' else 'observed slab'}")
    a.set_ylabel(f"force into invert ({ratio_unit('invert_all', inp)})")
    a.legend(**BESIDE)
    b.loglog(f, np.abs(r.H[:, o["rail"], i]), lw=1.2, label="rail (floating slab)")
    b.loglog(f, np.abs(r.H_ref[:, o["rail"], i]), lw=1.0, color="0.5", label="rail (reference)")
    b.loglog(f, np.abs(r.H[:, o["slab"], i]), lw=1.2, label="observed slab, mid-point")
    b.set_ylabel(f"displacement ({ratio_unit('rail', inp)})")
    b.legend(**BESIDE)
    c.semilogx(f, r.insertion_loss_spectrum("invert_all", inp), lw=0.8, color="0.6",
               label="all isolators, spectrum")
    c.step(r.bands.centre, r.insertion_loss("invert_all", inp), where="mid", lw=1.6,
           label="all isolators, 1/3-octave bands")
    c.step(r.bands.centre, r.insertion_loss("invert_observed", inp), where="mid", lw=1.2,
           ls="--", label="observed slab, 1/3-octave bands")
    c.axhline(0.0, color="k", lw=0.6)
    c.set_ylabel("insertion loss (dB)")
    c.set_xlabel("frequency (Hz)")
    c.legend(**BESIDE)
    for ax in (a, b, c):
        ax.grid(alpha=0.3, which="both")
    title = f"{r.case}: {frf.INPUTS[inp][1]} (load factor {r.load_factor:g})"
    fig.suptitle(title)
    return save_figure(fig, Path(path), {"title": title, **(meta or {})})
