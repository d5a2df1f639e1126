"""Convergence on the reduced model: doubling rail or slab modes, or tightening the tolerances,
moves the reported metrics by less than the integrator agreement bounds."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import reduced_run

from fstdyn.runtime.case import config as case_config
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.core import integrate, metrics, statics
from fstdyn.runtime.core.model import Model

DURATION = 0.4


def _metrics(spec, run, opt):
    m = Model.load(spec)
    p = case_run.parameters(m, case_config.CaseConfig(case="case4", spec=spec, run=run))[0]
    r = integrate.simulate(m, p, statics.solve(m, p).x, 0.0, DURATION, opt)
    assert r.failure is None
    fs = 1.0 / (r.t[1] - r.t[0])
    bands = metrics.third_octave_bands(10.0, 100.0)
    return {"rail": np.max(np.abs(r.outputs["Z_r"])), "slab": np.max(np.abs(r.outputs["Z_s"])),
            "force": np.max(r.outputs["P_w"]),
            "val": metrics.val_db(metrics.band_rms(r.outputs["A_s"][:, 6], fs, bands))}


# twice the rail modes: more than the fasteners, on purpose
@pytest.mark.filterwarnings("ignore:rail.n_modes = .* exceeds:UserWarning")
@pytest.mark.slow
def test_metrics_converge_in_modes_and_tolerance():
    spec, run = reduced_run()
    opt = integrate.Options(method="cvodes", progress=False, chunk=DURATION)
    base = _metrics(spec, run, opt)
    variants = {
        "rail modes ×2": (replace(spec, rail=replace(spec.rail, n_modes=2 * spec.rail.n_modes)), opt),
        "slab modes ×2": (replace(spec, slab=replace(spec.slab, n_bending=2 * spec.slab.n_bending)), opt),
        "tolerances /100": (spec, replace(opt, rtol=opt.rtol / 100, atol=opt.atol / 100)),
    }
    for name, (s, o) in variants.items():
        v = _metrics(s, run, o)
        assert v["rail"] == pytest.approx(base["rail"], rel=0.01), name
        assert v["slab"] == pytest.approx(base["slab"], rel=0.01), name
        assert v["force"] == pytest.approx(base["force"], rel=0.02), name
        assert np.max(np.abs(v["val"] - base["val"])) < 0.5, name
