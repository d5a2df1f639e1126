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


def _synthetic_run(n, shift_db=0.0, force=100.0):
    from fstdyn.runtime.study import convergence
    bands = [1.0, 10.0, 100.0]
    r = {"rail_modes": n, "dt_s": 1e-4, "bands_hz": bands, "max_wheel_force_kN": force,
         "max_rail_mid_mm": 3.9, "max_slab_mid_mm": 3.4, "wheel_load_reduction": 0.28,
         "VLz_dB": 115.8}
    for k in convergence.BANDS:
        r[k] = [90.0, 100.0 + shift_db, 80.0]
    return r


def test_convergence_tables_judge_each_count_against_the_finest():
    """The mode-convergence report (runtime/study/convergence.py): per-band differences against
    the finest count, the bounds applied to bands and maxima, the coarsest converged count."""
    from fstdyn.runtime.study import convergence
    runs = [_synthetic_run(100, shift_db=2.0), _synthetic_run(200, shift_db=0.3),
            _synthetic_run(300, force=103.0), _synthetic_run(400)]
    d = convergence.differences(runs)
    by_n = {c["rail_modes"]: c for c in d["counts"]}
    assert d["reference_modes"] == 400
    assert by_n[100]["VAL_dB"] == pytest.approx([0.0, 2.0, 0.0])
    assert [by_n[n]["converged"] for n in (100, 200, 300, 400)] == [False, True, False, True]
    assert by_n[300]["max_wheel_force_kN"] == pytest.approx(0.03)       # 3 % > 2 %: not converged
    report = {"case": "case4", "layout": "uniform", "runs": runs, "differences": d,
              "provenance": {"created": "2026-12-17T12:00:00"}, "load_average": [1.0, 1.0, 1.0]}
    assert convergence.coarsest_converged(report) is None               # 300 breaks the chain
    runs[2] = _synthetic_run(300)
    report["differences"] = convergence.differences(runs)
    assert convergence.coarsest_converged(report) == 200
    page = convergence.convergence_page(report)
    assert "every finer one is within the bounds: 200" in page
    assert "| 10 | +2.00 | +0.30 | +0.00 | 100.0 |" in page
