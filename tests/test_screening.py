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
