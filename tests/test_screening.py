"""Frequency-domain design screening (runtime/optimize/screening.py): multi-start Ipopt on the
force transmitted to the invert, under the static deflection, snap-through and NSE-stroke
constraints, on a tiny model (one car over 6 slabs)."""
from __future__ import annotations

import numpy as np
import pytest

import fstdyn
from conftest import one_car_spec
from fstdyn.runtime.case.run import parameter_values
from fstdyn.runtime.core.groups import KN_PER_MM, MM
from fstdyn.runtime.core.model import Model
from fstdyn.runtime.optimize.design import default_design
from fstdyn.runtime.optimize.frequency import TransmittedForce
from fstdyn.runtime.optimize.screening import screen


@pytest.fixture(scope="module")
def objective():
    case = fstdyn.Case.table4("case4")
    model = Model.load(one_car_spec())
    obj = TransmittedForce(model, parameter_values(case.config))
    # a coarse fixed grid keeps the test fast; the design run uses the resolved grid
    obj.f_hz = np.geomspace(4.4, 90.0, 400)
    return obj


def test_steel_spring_screening_ends_at_the_deflection_limit(objective):
    """The softer the steel spring the less force reaches the invert: the best one is the
    spring whose static deflection is the limit, from every start."""
    dsn = default_design("case1", ("Kv",))
    s = screen(objective, dsn, limit=3 * MM, n_starts=1, max_iter=30)
    assert s.best is not None and len(s.minima) == 1
    assert s.best.deflection_mm == pytest.approx(3.0, abs=1e-3)
    z, _ = objective.deflection([s.best.values[n] for n in ("Kv", "alpha", "l_hat")])
    assert z == pytest.approx(3 * MM, rel=1e-4)


def test_deflection_gradient_matches_central_differences(objective):
    th = np.array([15e6, 0.8, 0.6])
    _, g = objective.deflection(th)
    for j, h in enumerate((1e2, 1e-5, 1e-5)):
        up, dn = th.copy(), th.copy()
        up[j] += h
        dn[j] -= h
        fd = (objective.deflection(up)[0] - objective.deflection(dn)[0]) / (2 * h)
        assert abs(g[j] - fd) <= 1e-4 * max(abs(fd), 1e-12 / [1e7, 1, 1][j])


def test_design_spec_errors_are_one_line(tmp_path, capsys):
    from fstdyn.runtime.cli import main
    spec = tmp_path / "d.toml"
    spec.write_text('isolator = "rubber"\n')
    assert main(["design", str(spec)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "isolator" in err[0] and "qzs" in err[0]
    spec.write_text('case = "case4"\nlimit_mm = 3.0\nlimits_mm = [2, 3]\n')   # which one?
    assert main(["design", str(spec)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "limit_mm = 3" in err[0] and "limits_mm" in err[0]
    with pytest.raises(fstdyn.InputError, match="n_starts = 0: allowed an integer from 1 to 7"):
        fstdyn.design("case4", n_starts=0, verify=False)


@pytest.mark.slow
def test_qzs_multistart_lists_minima_and_beats_the_steel_spring(objective):
    """Five starts in (Kv, alpha, l_hat): every converged start feasible, the distinct minima
    listed in order, and the best no worse than the best steel spring (alpha = 0 is in the
    space)."""
    from fstdyn.runtime.optimize.frequency import DESIGN
    steel = screen(objective, default_design("case1", ("Kv",)), limit=3 * MM, n_starts=1)
    s = screen(objective, default_design("case4", DESIGN), limit=3 * MM, n_starts=5)
    assert len(s.starts) == 5 and s.minima
    assert [m.objective_dB for m in s.minima] == sorted(m.objective_dB for m in s.minima)
    for r in s.starts:
        if r.converged:
            assert r.deflection_mm <= 3.0 + 1e-6
            assert r.values["L"] * np.sqrt(1 - r.values["l_hat"] ** 2) >= 3 * MM - 1e-9
    assert s.best.objective_dB <= steel.best.objective_dB + 1e-6


def test_design_is_public_with_an_example():
    assert ">>>" in (fstdyn.design.__doc__ or "") and "limit_mm" in fstdyn.design.__doc__


# ------------------------------------------------------------------------------ fstdyn design
def _one_car_case():
    """Case 4 on the one-car model of the fixture above (the same generated model)."""
    return fstdyn.Case.table4("case4").with_model(n_modes=80, n_slabs=8, n_cars=1)


@pytest.fixture(scope="module")
def steel_design():
    """One real design run: the best steel spring at 3 mm, screened on the one-car model."""
    case = _one_car_case()
    return case, fstdyn.design(case, qzs=False, n_starts=1, screen_on="case", verify=False)


def test_design_writes_one_tagged_folder_with_its_record_table_figure_and_provenance(
        steel_design, tmp_path):
    import json
    from dataclasses import replace

    from fstdyn.runtime.report.design import design_text
    case, r = steel_design
    assert r.best.deflection_mm == pytest.approx(3.0, abs=1e-3)
    folder = fstdyn.write_design(r, case, tmp_path, "d1")
    assert (tmp_path / "d1" / "latest").resolve() == folder.resolve()
    names = sorted(p.name for p in folder.iterdir())
    assert names == ["design.json", "design.pdf", "design.png", "provenance.json", "summary.txt"]
    saved = json.loads((folder / "design.json").read_text())
    assert (folder / "summary.txt").read_text() == design_text(saved) + "\n"
    assert saved["asked"]["qzs"] is False and saved["screening"]["best"]["end"]
    prov = json.loads((folder / "provenance.json").read_text())
    assert prov["key"] == folder.name and prov["design"] == saved["asked"]
    # the same question asked again is the same folder, written once more whole; another one
    # is a folder of its own
    assert fstdyn.write_design(r, case, tmp_path, "d1", figures=False) == folder
    assert not (folder / "design.png").exists()
    other = replace(r, asked={**r.asked, "limit_mm": 4.0})
    assert fstdyn.write_design(other, case, tmp_path, "d1", figures=False) != folder


def _api_design():
    import sys
    return sys.modules[fstdyn.design.__module__]     # the module, not the function


def test_tradeoff_asks_the_steel_spring_and_the_qzs_isolator_at_each_limit_and_tabulates(
        steel_design, tmp_path, monkeypatch):
    from dataclasses import replace

    from fstdyn.runtime.report.design import tradeoff_markdown
    case, r = steel_design
    asked = []

    def design(case, **kw):
        asked.append((kw["qzs"], kw["static_limit_mm"], kw["limit_mm"], kw["n_starts"]))
        return replace(r, kind="QZS" if kw["qzs"] else "steel spring",
                       static_limit_mm=kw["static_limit_mm"])
    monkeypatch.setattr(_api_design(), "design", design)
    rows = fstdyn.tradeoff(case, (2.5, 4.0), n_starts=3, verify=False)
    # the slab limit of the check is the paper's 3 mm, or the static limit if larger
    assert asked == [(False, 2.5, 3.0, 1), (True, 2.5, 3.0, 3), (False, 4.0, 4.0, 1),
                     (True, 4.0, 4.0, 3)]
    table = tradeoff_markdown([x.to_dict() for x in rows]).splitlines()
    assert len(table) == 2 + 4 and "IL 10 Hz [dB]" in table[0] and "| — |" in table[2]
    assert table[2].startswith("| 2.50 | steel spring | steel spring Kv ")
    assert table[0].endswith("| time domain |") and table[2].endswith("| — |")   # not simulated
    from fstdyn.runtime.report.design import tradeoff_rows
    checked = rows[0].to_dict()
    for safe, verdict in ((True, "safe"), (False, "NOT SAFE")):
        checked["verification"] = {"safe": safe, "max_slab_mm": 3.84, "max_rail_mm": 3.99,
                                   "wheel_load_reduction": 0.28}
        assert tradeoff_rows([checked])[0]["time domain"] == verdict
    folder = fstdyn.write_tradeoff(rows, case, tmp_path, figures=False)
    csv_rows = (folder / "tradeoff.csv").read_text().splitlines()
    assert len(csv_rows) == 1 + 4 and csv_rows[0].startswith("static limit [mm],isolator,")


def test_fit_static_limit_lowers_the_static_limit_until_the_simulation_is_safe(monkeypatch):
    """The time-domain check stood in for by a track whose dynamic maxima are 1.28 x the
    static limit (slab) and 1.4 x (rail), as the steel spring's on the default run."""
    api_design = _api_design()
    best_static = []
    screen = api_design.screen

    def screened(obj, dsn, limit, **kw):
        best_static.append(limit / MM)
        return screen(obj, dsn, limit=limit, **kw)

    def simulated(case, best, limit_mm, log):
        slab, rail = 1.28 * best_static[-1], 1.4 * best_static[-1]
        return {"design": "x", "max_slab_mm": slab, "max_rail_mm": rail,
                "wheel_load_reduction": 0.3, "safe": slab <= limit_mm and rail <= 4.0}
    monkeypatch.setattr(api_design, "_verify", simulated)
    monkeypatch.setattr(api_design, "screen", screened)
    for costly in ("_sensitivity", "properties"):          # not what is tested here
        monkeypatch.setattr(api_design, costly, lambda *a: {})
    r = fstdyn.design(_one_car_case(), qzs=False, n_starts=1, screen_on="case",
                      fit_static_limit=True)
    assert r.verification["safe"] and len(r.fit) == 2
    assert r.fit[0]["static_limit_mm"] == 3.0
    assert r.fit[1]["static_limit_mm"] == pytest.approx(3.0 * 3.0 / 3.84 * api_design.FIT_MARGIN)
    assert r.best.deflection_mm == pytest.approx(r.fit[1]["static_limit_mm"], abs=1e-3)
