"""The IDAS oracle and its sparse Newton-matrix Jacobian (generator/newton.py).

The oracle must be the model (same residual as dae), and the Jacobian must be the exact one
minus precisely the rail–slab fastener coupling; IDAS must factorise that matrix, not one CasADi
derives by colouring (which would be garbage on the reduced pattern)."""
from __future__ import annotations

import ctypes

import casadi as ca
import numpy as np
import pytest
from conftest import interpreted_jacobian, one_car_spec

from fstdyn.runtime import bench
from fstdyn.runtime.case import config as case_config
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.core import integrate, statics

T_C, TAU = 0.3, 0.0125        # chunk start and time inside the chunk (s)


@pytest.fixture(scope="module")
def setup(one_car_model):
    m = one_car_model
    p = case_run.parameters(m, case_config.CaseConfig(case="case4", spec=one_car_spec()))[0]
    x = statics.solve(m, p).x
    rng = np.random.default_rng(3)
    x = x + 1e-5 * rng.standard_normal(x.size) * np.abs(x).max()
    z = integrate.Outputs(m, p)(np.array([T_C + TAU]), x.reshape(-1, 1))["P_w"].ravel()
    z = z * (1 + 0.05 * rng.standard_normal(z.size))      # not consistent: alg != 0
    oracle = m.idas_oracle()
    assert oracle is not None, "the artefact has no compiled IDAS oracle"
    return m, p, x, z, oracle


def _exact_jacobian(m, p, x, z):
    return tuple(interpreted_jacobian(m["dae"], k, ("x", "z"))(T_C + TAU, x, z, p) for k in (0, 1))


def _approx_blocks(oracle, p, x, z):
    pe = np.concatenate([p, [T_C]])
    J = oracle.jacobian()
    vals = J(TAU, x, z, pe, [], *oracle(TAU, x, z, pe, []))
    d = {n: np.array(ca.densify(v)) for n, v in zip(J.name_out(), vals)}
    return d


def test_oracle_residual_is_the_model(setup):
    m, p, x, z, oracle = setup
    ode, alg = m["dae"](T_C + TAU, x, z, p)           # the interpreted model
    o = oracle(TAU, x, z, np.concatenate([p, [T_C]]), [])
    assert np.allclose(np.array(o[0]), np.array(ode), rtol=1e-10, atol=1e-9)
    assert np.allclose(np.array(o[1]), np.array(alg), rtol=1e-10, atol=1e-6)


def test_cached_wheel_sines_follow_time(setup):
    """The library caches the wheels' sines per position (generator/newton.py, WHEEL_SINCOS_CACHE):
    residuals at alternating times, and at a repeated time, are each the model's."""
    m, p, x, z, oracle = setup
    assert ("wheel_sincos_cache", True) in [(r.name, r.applied) for r in m.manifest.deferred.patches]
    pe = np.concatenate([p, [T_C]])
    for tau in (TAU, 2 * TAU, TAU, TAU, 0.0):
        ode, _ = m["dae"](T_C + tau, x, z, p)
        assert np.allclose(np.array(oracle(tau, x, z, pe, [])[0]), np.array(ode), rtol=1e-10, atol=1e-9)


def test_newton_jacobian_is_exact_but_for_the_fastener_coupling(setup):
    m, p, x, z, oracle = setup
    Jo, Ja = _exact_jacobian(m, p, x, z)
    d = _approx_blocks(oracle, p, x, z)
    nx, nd = m.n_x, m.n_dof
    q, T = m.dof_slices["q"], m.dof_slices["T"]
    coupling = np.zeros_like(Jo[:, :nx], dtype=bool)
    for rows, cols in ((q, T), (T, q)):                         # accelerations (v rows) only
        for off in (0, nd):                                     # wrt displacements and velocities
            coupling[nd + rows.start:nd + rows.stop, off + cols.start:off + cols.stop] = True
    scale = np.abs(Jo[:, :nx]).max()
    assert np.abs(d["jac_ode_x"] - np.where(coupling, 0.0, Jo[:, :nx])).max() < 1e-10 * scale
    assert np.abs(Jo[:, :nx][coupling]).max() > 1e-3 * scale    # what is dropped is not nothing
    assert np.allclose(d["jac_ode_z"], Jo[:, nx:], rtol=1e-10, atol=0)
    assert np.allclose(d["jac_alg_x"], Ja[:, :nx], rtol=1e-10, atol=1e-12 * np.abs(Ja).max())
    assert np.allclose(d["jac_alg_z"], Ja[:, nx:])
    assert not d["jac_ode_p"].any() and not d["jac_ode_t"].any()


def test_idas_factorises_the_compiled_jacobian(setup):
    """CasADi must call jac_dae_idas, not derive a Jacobian by AD on its sparsity pattern."""
    m, p, x, z, oracle = setup
    F = ca.integrator("F", "idas", oracle, 0.0, [5e-4], integrate.IDAS_DEFAULTS)
    r = F.get_function("jacF")(t=TAU, x=x, z=z, p=np.concatenate([p, [T_C]]), u=[])
    d = _approx_blocks(oracle, p, x, z)
    for name in ("jac_ode_x", "jac_ode_z", "jac_alg_x", "jac_alg_z"):
        assert np.array_equal(np.array(ca.densify(r[name])), d[name]), name


def test_idas_takes_its_functions_from_the_library(setup):
    """daeF and jacF are the compiled ones (no MX wrappers): the same residual as the oracle,
    and the library carries daeF's Jacobian sparsity."""
    m, p, x, z, oracle = setup
    F = ca.integrator("F", "idas", oracle, 0.0, [5e-4], integrate.IDAS_DEFAULTS)
    pe = np.concatenate([p, [T_C]])
    for name in ("daeF", "jacF"):
        assert F.get_function(name).class_name() == "External", name
    ode, alg = F.get_function("daeF")(TAU, x, z, pe, [])
    o = oracle(TAU, x, z, pe, [])
    assert np.array_equal(np.array(ode), np.array(o[0])) and np.array_equal(np.array(alg), np.array(o[1]))
    lib = ctypes.CDLL(str(m.library_of("daeF")))
    assert hasattr(lib, "jac_daeF_sparsity_out")     # else CasADi probes it: 1 s at 860 modes


def test_newton_matrix_is_sparse(setup):
    m, p, x, z, oracle = setup
    nnz = oracle.jacobian().sparsity_out(1).nnz()              # jac_ode_x
    exact = m.manifest.model.jacobian_nnz.dae_jac_ode
    assert nnz < 0.2 * exact, (nnz, exact)


def test_abstol_is_physical(setup):
    """A rail mode's tolerance is atol metres of deflection: atol / c_r in modal units."""
    m, p, *_ = setup
    opt = integrate.Options(method="idas", atol=2e-7, atol_v=3e-6)
    a = np.array(integrate.idas_abstol(m, p, opt))
    c_r = np.sqrt(2 / (p[m.parameter_blocks["m_r"]][0] * m.layout.rail_length))
    q, T = m.dof_slices["q"], m.dof_slices["T"]
    assert a[q] == pytest.approx(2e-7 / c_r)
    assert a[T] == pytest.approx(2e-7)
    assert a[m.n_dof + q.start] == pytest.approx(3e-6 / c_r)
    assert a.size == m.n_x + m.n_z


def test_newton_matrix_ages_only_through_the_moving_contact(setup):
    """The Newton matrix of an earlier time slows the iteration more the older it is, and only
    through the contact rows and columns: with those fresh, the old matrix is as good as new."""
    m, p, *_ = setup
    r = bench.newton_matrix_age(m, p, statics.solve(m, p).x, h=1.5e-4, ages_ms=(0.0, 2.0, 5.0))
    radius = [a["radius"] for a in r["by_age"]]
    fresh = [a["radius_contact_rows_and_columns_fresh"] for a in r["by_age"]]
    assert radius[0] < 1e-10
    assert 1e-3 < radius[1] < radius[2] < 0.9, radius
    assert max(fresh) < 1e-3 * radius[2], fresh


def test_bdf_order_is_checked():
    with pytest.raises(ValueError, match="max_order"):
        integrate.Options(method="idas", max_order=6).check()


@pytest.fixture(scope="module")
def aliased_model():
    """One car, 80 fasteners, 100 rail modes: modes 81–100 are first-order in the IDAS oracle."""
    from fstdyn.runtime.core.model import Model
    return Model.load(one_car_spec(n_modes=100))


# modes above the fasteners: what these two tests are about
@pytest.mark.filterwarnings("ignore:rail.n_modes = .* exceeds:UserWarning")
@pytest.mark.slow
def test_first_order_modes_layout_and_residual(aliased_model):
    m = aliased_model
    assert m.layout.idas_quasi_static_from == 80
    p = case_run.parameters(m, case_config.CaseConfig(case="case4", spec=one_car_spec(n_modes=100)))[0]
    rng = np.random.default_rng(5)
    x = statics.solve(m, p).x + 1e-6 * rng.standard_normal(m.n_x)
    z = 7e4 * (1 + 0.1 * rng.standard_normal(m.n_z))
    lay = integrate.IdasLayout(m)
    xr, vH = lay.split(x)
    assert np.array_equal(lay.join(xr[:, None], vH[:, None])[:, 0], x)
    full = np.zeros(m.n_x)
    lay.fill(full, xr, vH)                     # the outputs' column-at-a-time join
    assert np.array_equal(full, x)
    o = m.idas_oracle()(TAU, xr, np.concatenate([vH, z]), np.concatenate([p, [T_C]]), [])
    ode, alg = (np.array(a).ravel() for a in m["dae"](T_C + TAU, x, z, p))
    keep = np.delete(np.arange(m.n_x), lay.H)
    assert np.allclose(np.array(o[0]).ravel(), ode[keep], rtol=1e-9, atol=1e-6)
    # algebraic: the first-order modes' force balance (their acceleration), then the contact laws
    assert np.allclose(np.array(o[1]).ravel(), np.concatenate([ode[lay.H], alg]), rtol=1e-9, atol=1e-6)


@pytest.mark.filterwarnings("ignore:rail.n_modes = .* exceeds:UserWarning")
@pytest.mark.slow
def test_first_order_modes_agree_with_the_full_model(aliased_model):
    """Dropping the inertia of modes above 1.5 kHz moves the reported metrics by less than the
    agreement bounds (Zhai on the full model as the reference)."""
    m = aliased_model
    p = case_run.parameters(m, case_config.CaseConfig(case="case4", spec=one_car_spec(n_modes=100)))[0]
    x0 = statics.solve(m, p).x
    runs = {k: integrate.simulate(m, p, x0, 0.0, 0.3, integrate.Options(method=k, progress=False))
            for k in ("idas", "zhai")}
    assert runs["idas"].failure is None
    for name, rel in (("Z_s", 0.01), ("Z_r", 0.01), ("P_w", 0.02)):
        a, b = (float(np.max(np.abs(r.outputs[name]))) for r in runs.values())
        assert a == pytest.approx(b, rel=rel), name
    assert runs["idas"].stats["nsteps"] < 0.3 / 5e-5          # long steps: the point of it


@pytest.mark.filterwarnings("ignore:rail.n_modes = .*:UserWarning")
@pytest.mark.slow
@pytest.mark.parametrize("layout", ["uniform", "table3"])
def test_idas_beyond_twice_the_fasteners(layout):
    """170 rail modes on 80 fasteners: modes 161–170 alias with first-order modes 150–159 (and
    with inertial modes 1–10); IDAS runs through and agrees with Zhai, for both layouts."""
    from dataclasses import replace

    from fstdyn.generated.spec import FASTENER_LAYOUTS
    from fstdyn.runtime.core.model import Model
    spec = one_car_spec(n_modes=170)
    spec = replace(spec, slab=replace(spec.slab, fastener_positions=FASTENER_LAYOUTS[layout]))
    m = Model.load(spec)
    p = case_run.parameters(m, case_config.CaseConfig(case="case4", spec=spec))[0]
    x0 = statics.solve(m, p).x
    runs = {k: integrate.simulate(m, p, x0, 0.0, 0.3, integrate.Options(
        method=k, progress=False, **({"dt": 2.5e-5} if k == "zhai" else {}))) for k in ("idas", "zhai")}
    assert runs["idas"].failure is None
    for name, rel in (("Z_r", 0.01), ("P_w", 0.02)):
        a, b = (float(np.max(np.abs(r.outputs[name]))) for r in runs.values())
        assert a == pytest.approx(b, rel=rel), name
