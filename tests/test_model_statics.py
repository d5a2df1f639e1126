"""Static checks of the generated track model against an independent direct-stiffness model."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import interpreted_jacobian, load_spec

from fstdyn.runtime.core import statics
from fstdyn.runtime.core.model import Model, default_values


def _beam_element(EI: float, h: float) -> np.ndarray:
    """Euler–Bernoulli Hermite element stiffness for (w1, th1, w2, th2)."""
    return EI / h**3 * np.array([[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                                 [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]])


def _add_beam(K: np.ndarray, nodes: np.ndarray, first_dof: int, EI: float) -> None:
    for e in range(len(nodes) - 1):
        idx = first_dof + np.array([2 * e, 2 * e + 1, 2 * e + 2, 2 * e + 3])
        K[np.ix_(idx, idx)] += _beam_element(EI, nodes[e + 1] - nodes[e])


def direct_stiffness(spec, vals: dict, P: float, x_P: float):
    """Rail on fasteners on free–free slabs on linear isolators, Hermite elements (exact statics).

    Returns functions giving rail and slab deflection (m, downward) at a global x that is a node.
    """
    sl = spec.slab
    d = spec.fastener_spacing
    xf_loc = (np.arange(sl.fasteners_per_slab) + 0.5) * d
    rail_nodes = np.unique(np.concatenate([[0.0, spec.rail_length, x_P],
                                           [s * sl.length + xf for s in range(sl.n_slabs) for xf in xf_loc],
                                           [s * sl.length + 3.0 for s in range(sl.n_slabs)]]))
    slab_loc = np.unique(np.concatenate([[0.0, sl.length, 3.0], xf_loc, sl.isolator_positions]))
    n_r = 2 * len(rail_nodes)
    n_s = 2 * len(slab_loc)
    K = np.zeros((n_r + sl.n_slabs * n_s,) * 2)
    I_s = vals["w_s"] * vals["t_s"] ** 3 / 12
    _add_beam(K, rail_nodes, 0, vals["E_r"] * vals["I_r"])
    for s in range(sl.n_slabs):
        off = n_r + s * n_s
        _add_beam(K, slab_loc, off, vals["E_s"] * I_s)
        for xf in xf_loc:                               # fastener springs rail–slab
            i = 2 * int(np.flatnonzero(np.isclose(rail_nodes, s * sl.length + xf))[0])
            j = off + 2 * int(np.flatnonzero(np.isclose(slab_loc, xf))[0])
            K[np.ix_([i, j], [i, j])] += vals["K_f"] * np.array([[1, -1], [-1, 1]])
        for xg in sl.isolator_positions:                # isolators to the rigid invert
            j = off + 2 * int(np.flatnonzero(np.isclose(slab_loc, xg))[0])
            K[j, j] += vals["Kv"]
    f = np.zeros(len(K))
    f[2 * int(np.flatnonzero(np.isclose(rail_nodes, x_P))[0])] = P
    keep = np.setdiff1d(np.arange(len(K)), [0, n_r - 2])     # simply supported rail ends: w = 0
    u = np.zeros(len(K))
    u[keep] = np.linalg.solve(K[np.ix_(keep, keep)], f[keep])

    def rail(x):
        return u[2 * int(np.flatnonzero(np.isclose(rail_nodes, x))[0])]

    def slab(s, xi):
        return u[n_r + s * n_s + 2 * int(np.flatnonzero(np.isclose(slab_loc, xi))[0])]
    return rail, slab


def _model_static(n_modes, n_bending, P, x_P):
    spec = load_spec(n_modes, n_bending=n_bending)
    m = Model.load(spec)
    p = m.parameters(P_load=[P], x_load0=[x_P], v=0.0, x_front0=0.0)
    st = statics.solve(m, p)
    out = m["outputs"](0.0, st.x, p)
    names = m["outputs"].name_out()
    Z_r = np.array(out[names.index("Z_r")]).ravel()
    Z_s = np.array(out[names.index("Z_s")]).ravel()
    return spec, Z_r, Z_s


# the convergence study goes from too few rail modes to more than the fasteners
@pytest.mark.filterwarnings("ignore:rail.n_modes = .* resolves:UserWarning")
@pytest.mark.filterwarnings("ignore:rail.n_modes = .* exceeds:UserWarning")
@pytest.mark.slow
def test_static_deflection_matches_direct_stiffness_and_converges():
    """Point load at mid-slab: Ritz model vs exact beam statics, as modes are added."""
    P, x_P = 100e3, 15.0                      # N, m: the middle of the observed (middle) slab
    vals = default_values()
    errors = []
    for n_modes, n_bending in [(25, 3), (50, 3), (100, 6), (200, 10)]:
        spec, Z_r, Z_s = _model_static(n_modes, n_bending, P, x_P)
        rail, slab = direct_stiffness(spec, vals, P, x_P)
        k_mid = list(spec.output.slab_points).index(3.0)
        e_r = abs(Z_r[k_mid] - rail(x_P)) / abs(rail(x_P))
        e_s = abs(Z_s[k_mid] - slab(spec.observed_slab, 3.0)) / abs(slab(spec.observed_slab, 3.0))
        errors.append((e_r, e_s))
    # converged: within 1 % once the rail modes reach the fastener spacing and slab modes are enough
    assert errors[-1][0] < 0.01 and errors[-1][1] < 0.01, errors
    # convergence: errors shrink as modes are added
    assert errors[-1][0] < errors[0][0] and errors[-1][1] < errors[0][1], errors
    assert rail(x_P) > 0                              # a downward load deflects downward


def test_static_wheel_loads_sum_to_the_car_weight(one_car_model):
    m = one_car_model
    p = m.parameters(x_front0=30.0)
    st = statics.solve(m, p)
    W = (lambda v: (v["M_c"] + 2 * v["M_t"] + 4 * v["M_w"]) * v["g"])(default_values())
    assert st.wheel_forces.sum() == pytest.approx(W, rel=1e-9)
    assert np.allclose(st.wheel_forces, W / 4, rtol=1e-9)      # statically determinate car
    assert 78.0e3 < st.wheel_forces[0] < 78.8e3
    assert st.min_eig > 0


def test_snap_through_isolator_is_refused(one_car_model):
    """Table 1 case 4 (l_hat = 0.3): negative stiffness at the operating point → refused."""
    m = one_car_model
    p = m.parameters(x_front0=30.0, Kv=10e6, alpha=0.5, L=0.010, l_hat=0.3)
    with pytest.raises(statics.StaticError, match="snap-through"):
        statics.solve(m, p)


def test_stiffness_from_compiled_directions_equals_the_interpreted_jacobians(one_car_model):
    """statics.stiffness builds da/dd from the compiled directional derivatives (and, for the
    DAE form that holds the contact forces, subtracts their share B dP/dd): it must equal
    CasADi's Jacobians of the interpreted ode and dae at a state away from equilibrium, in
    contact, to round-off; so must Model.ode_jacobian on any subset of columns."""
    m = one_car_model
    n = m.n_dof
    p = m.parameters()
    rng = np.random.default_rng(3)
    x = statics.solve(m, p).x.copy()
    x += rng.normal(size=m.n_x) * np.concatenate([np.full(n, 1e-6), np.full(n, 1e-3)])
    assert np.all(np.asarray(m["outputs"](0.0, x, p)[m["outputs"].name_out().index("dz")]) > 0)
    z = rng.uniform(5e4, 1e5, m.n_z)
    J_ode = interpreted_jacobian(m["ode"], 0, ("x",))(0.0, x, p)
    J_dae = interpreted_jacobian(m["dae"], 0, ("x",))(0.0, x, z, p)
    for J, ref in ((statics.stiffness(m, 0.0, x, p), J_ode[n:, :n]),
                   (statics.stiffness(m, 0.0, x, p, z), J_dae[n:, :n])):
        scale = np.abs(ref).max(axis=0)
        assert np.max(np.abs(J - ref).max(axis=0) / scale) < 1e-10
    # the contact share is not negligible: the two forms differ in the rail-mode columns
    q = m.dof_slices["q"]
    diff = statics.stiffness(m, 0.0, x, p) - statics.stiffness(m, 0.0, x, p, z)
    assert np.abs(diff[:, q]).max() > 1e-3 * np.abs(J_ode[n:, q]).max()
    cols = rng.choice(m.n_x, 40, replace=False)
    ref = J_ode[:, cols]
    assert np.max(np.abs(m.ode_jacobian(0.0, x, p, cols) - ref).max(axis=0)
                  / np.maximum(np.abs(ref).max(axis=0), 1e-300)) < 1e-10


def test_only_the_slab_columns_of_the_dae_stiffness_move_with_the_state(one_car_model):
    """statics' first Newton stage recomputes only the slab columns of the DAE form's stiffness
    (the isolators are its only nonlinearity). Between the unloaded track and a displaced,
    loaded one the other columns must stay to round-off, while the slab columns move (the QZS
    isolators stiffen away from their rest); and stiffness(columns=...) must be those columns."""
    m = one_car_model
    n = m.n_dof
    p = m.parameters(x_front0=30.0, Kv=10e6, alpha=0.5, L=0.020, l_hat=0.5)   # Table 1, case 1
    rng = np.random.default_rng(5)
    z = np.full(m.n_z, m.static_wheel_load())
    x1 = statics.solve(m, p).x.copy()
    x1[:n] += rng.normal(size=n) * 1e-4
    K0 = statics.stiffness(m, 0.0, np.zeros(m.n_x), p, z)
    K1 = statics.stiffness(m, 0.0, x1, p, z)
    T = np.zeros(n, bool)
    T[m.dof_slices["T"]] = True
    scale = np.abs(K1).max()
    assert np.abs(K1 - K0)[:, ~T].max() < 1e-12 * scale
    assert np.abs(K1 - K0)[:, T].max() > 1e-6 * scale          # far above round-off
    cols = np.flatnonzero(T)[::7]
    assert np.array_equal(statics.stiffness(m, 0.0, x1, p, z, columns=cols), K1[:, cols])
    q = np.arange(0, n, 9)                     # rail modes and cars: the contact share too
    assert np.allclose(statics.stiffness(m, 0.0, x1, p, z, columns=q), K1[:, q],
                       rtol=0, atol=1e-12 * scale)
