"""Dynamic checks of the generated model: Frýba's moving load, Jacobians by finite differences."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from conftest import interpreted_jacobian, load_spec

from fstdyn.runtime.core import statics
from fstdyn.runtime.core.model import Model


def fryba_midspan(P, v, EI, mu, l, t, n_terms=400):
    """Closed-form deflection at x = l/2 of a simply supported beam under a moving constant load.

    Frýba (1972), Eq. 1.26: w = w0 sum 1/(k^2 (k^2 - a^2)) [sin(k w t) - (a/k) sin(w_k t)]
    sin(k pi x/l), w0 = 2 P l^3 / (pi^4 EI), w = pi v / l, w_k = k^2 pi^2 sqrt(EI/mu) / l^2,
    a = w / w_1.
    """
    k = np.arange(1, n_terms + 1)[:, None]
    w0 = 2 * P * l**3 / (np.pi**4 * EI)
    om = np.pi * v / l
    om_k = k**2 * np.pi**2 * np.sqrt(EI / mu) / l**2
    a = om / om_k[0]
    terms = (np.sin(k * om * t) - a / k * np.sin(om_k * t)) / (k**2 * (k**2 - a**2))
    return w0 * np.sum(terms * np.sin(k * np.pi / 2), axis=0)


# 20 modes: enough for Frýba's series; the spec warns that the fasteners (off here) need 50
@pytest.mark.filterwarnings("ignore:rail.n_modes = .* resolves:UserWarning")
def test_moving_load_on_simply_supported_rail_matches_fryba():
    """Fasteners off: the rail is a simply supported beam crossed by a constant load."""
    spec = load_spec(n_modes=20)          # Frýba's series converges as 1/k^4 at mid-span
    m = Model.load(spec)
    P, v = 10e3, 40.0
    p = m.parameters(P_load=[P], x_load0=[0.0], v=v, K_f=0.0, C_f=0.0, x_front0=0.0)
    l = spec.rail_length
    t_end = l / v
    grid = np.linspace(0.0, t_end, 101)
    x, t = ca.MX.sym("x", m.n_x), ca.MX.sym("t")
    dae = {"x": x, "t": t, "ode": m["ode"](t, x, p)}
    F = ca.integrator("F", "cvodes", dae, 0.0, grid[1:], {"abstol": 1e-9, "reltol": 1e-6})
    X = np.hstack([np.zeros((m.n_x, 1)), np.array(F(x0=np.zeros(m.n_x))["xf"])])
    out = m["outputs"].map(len(grid))(grid.reshape(1, -1), X, p)
    k_mid = list(spec.output.slab_points).index(3.0)        # middle slab's mid-point = l/2
    w_model = np.array(out[m["outputs"].name_out().index("Z_r")])[k_mid]
    w_ref = fryba_midspan(P, v, 2.06e11 * 3.217e-5, 60.64, l, grid)
    err = np.max(np.abs(w_model - w_ref)) / np.max(np.abs(w_ref))
    assert err < 1e-3, err          # the series truncated at 20 modes: about 1e-5
    print(f"Fryba: max error {err:.2e} of the peak {np.max(w_ref) * 1e3:.3f} mm")
    assert np.max(w_ref) > 0


def _fd_jacobian(f, x, h):
    cols = []
    for i in range(len(x)):
        e = np.zeros_like(x)
        e[i] = h[i]
        cols.append((f(x + e) - f(x - e)) / (2 * h[i]))
    return np.column_stack(cols)


def _rel_err(J, J_fd):
    """Largest column-wise error relative to the column's largest entry."""
    scale = np.maximum(np.max(np.abs(J), axis=0), 1e-300)
    return float(np.max(np.max(np.abs(J - J_fd), axis=0) / scale))


def _states_to_check(m: Model, rng):
    p = m.parameters(x_front0=30.0, v=22.2, alpha=0.8, Kv=15e6, l_hat=0.6)
    x0 = statics.solve(m, p, t0=0.01).x
    scale = np.concatenate([np.full(m.n_dof, 1e-5), np.full(m.n_dof, 1e-3)])
    near = x0 + scale * rng.standard_normal(m.n_x)
    lifted = near.copy()
    iw = statics.wheel_dofs(m)[0]
    lifted[iw] -= 1e-3                             # wheel 1 lifted 1 mm: out of contact
    return p, near, lifted, scale


def test_ode_jacobian_matches_central_differences(one_car_model):
    m = one_car_model
    rng = np.random.default_rng(1)
    p, near, lifted, scale = _states_to_check(m, rng)
    t = 0.01
    dz = np.array(m["outputs"](t, lifted, p)[m["outputs"].name_out().index("dz")]).ravel()
    assert dz[0] < 0 < dz[1:].min()
    f = lambda x: np.array(m["ode"](t, x, p)).ravel()
    ref = interpreted_jacobian(m["ode"], 0, ("x",))
    for x in (near, lifted):
        J = m.ode_jacobian(t, x, p)                  # from the compiled ode_jvp
        err = _rel_err(J, _fd_jacobian(f, x, 1e-3 * scale))
        assert err < 1e-6, err
        assert _rel_err(J, ref(t, x, p)) < 1e-12


def test_dae_derivatives_match_central_differences_and_ode(one_car_model):
    m = one_car_model
    rng = np.random.default_rng(2)
    p, near, lifted, scale = _states_to_check(m, rng)
    t = 0.01
    for x in (near, lifted):
        z = np.array(m["outputs"](t, x, p)[m["outputs"].name_out().index("P_w")]).ravel()
        ode, alg = (np.array(v).ravel() for v in m["dae"](t, x, z, p))
        assert np.allclose(ode, np.array(m["ode"](t, x, p)).ravel(), rtol=1e-12, atol=0)
        assert np.max(np.abs(alg)) <= 1e-9 * np.max(np.abs(z))
        zz = z + rng.uniform(-100, 100, z.size)
        n = m.n_dof
        # what the runtime takes of the DAE's derivatives: the accelerations by the
        # displacements with the contact forces held (statics.stiffness), by the forces
        # (statics.force_columns)
        acc = lambda d: np.array(m["dae"](t, np.concatenate([d, x[n:]]), zz, p)[0]).ravel()[n:]
        err = _rel_err(statics.stiffness(m, t, x, p, zz), _fd_jacobian(acc, x[:n], 1e-3 * scale[:n]))
        assert err < 1e-6, err
        acc_z = lambda w: np.array(m["dae"](t, x, w, p)[0]).ravel()[n:]
        err = _rel_err(statics.force_columns(m, t, p), _fd_jacobian(acc_z, zz, np.full(z.size, 1e-2)))
        assert err < 1e-6, err


@pytest.mark.filterwarnings("ignore:rail.n_modes = .* resolves:UserWarning")
@pytest.mark.parametrize("layout", ["uniform", pytest.param("table3", marks=pytest.mark.slow)])
def test_slab_acceleration_output_is_the_odes_slab_accelerations(one_car_model, layout):
    """The outputs' A_s (from the observed slab's own columns of A, generator/assemble.py
    slab_accelerations) is the slab mode shapes at the output points times the observed slab's
    rows of the ode's accelerations (the whole track's products), compiled and interpreted,
    on both shipped fastener layouts."""
    from dataclasses import replace
    from conftest import one_car_spec
    from fstdyn.generated.spec import FASTENER_LAYOUTS
    from fstdyn.generator import beams
    spec = one_car_spec()
    if layout != "uniform":
        spec = replace(spec, slab=replace(spec.slab, fastener_positions=FASTENER_LAYOUTS[layout]))
    m = one_car_model if layout == "uniform" else Model.load(spec)
    p, near, lifted, _ = _states_to_check(m, np.random.default_rng(4))
    lay = m.layout
    Phi_o = beams.slab_shapes(spec.slab.n_bending, spec.slab.length, np.asarray(lay.slab_points))
    T0 = m.dof_slices["T"].start + lay.observed_slab * lay.modes_per_slab
    rows = m.n_dof + T0 + np.arange(lay.modes_per_slab)
    names = m["outputs"].name_out()
    for x in (near, lifted):
        want = Phi_o @ np.array(m["ode"](0.01, x, p)).ravel()[rows]
        assert np.abs(want).max() > 0
        for f in (m["outputs"], m.fast("outputs")):
            got = np.array(f(0.01, x, p)[names.index("A_s")]).ravel()
            assert np.abs(got - want).max() <= 1e-10 * np.abs(want).max()
