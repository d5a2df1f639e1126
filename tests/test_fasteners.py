"""The slab-by-slab rail–fastener products (generator/fasteners.py) equal the dense ones.

The factored path is checked against the dense matrices it replaces (A = Phi^T S_f, Phi^T Phi)
on random vectors, and the whole model (ode, dae, outputs) built both ways against each other
on random states, at three mode counts (below, at and above the fastener count), on 6 slabs (below
fasteners.HALVE_FROM: the dense slab transform; the halving is checked on its own) and for both
shipped fastener layouts: every output within 1e-10 of its largest value.
"""
from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from fstdyn.generated.spec import (FASTENER_LAYOUTS, ModelSpec, RailSpec, SlabSpec, SpecError,
                                   TrainSpec, from_dict, validate)
from fstdyn.generated.store import bind_constants
from fstdyn.generator import assemble, beams, fasteners

REL = 1e-10
N_SLABS = 6                    # 60 fasteners; 6 = 2 · 3: one halving of the slab transform
MODE_COUNTS = (40, 60, 96)
LAYOUTS = ("uniform", "table3")


def _spec(n_modes: int, layout: str, products: str = "factored", cars: int = 1) -> ModelSpec:
    slab = SlabSpec(n_slabs=N_SLABS, fastener_positions=FASTENER_LAYOUTS[layout])
    train = TrainSpec(n_cars=cars, n_moving_loads=0 if cars else 1)
    return ModelSpec(rail=RailSpec(n_modes=n_modes), slab=slab, train=train,
                     rail_products=products)


def _dense_phi(spec: ModelSpec) -> np.ndarray:
    x = beams.track_fastener_positions(spec.slab.n_slabs, spec.slab.length, spec.fastener_local)
    return beams.rail_sines(spec.rail.n_modes, spec.rail_length, x)


@pytest.mark.filterwarnings("ignore:rail.n_modes = .* resolves:UserWarning",
                            "ignore:rail.n_modes = .* exceeds:UserWarning")
@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("n_modes", MODE_COUNTS)
def test_factored_products_equal_the_dense_matrices(n_modes, layout):
    spec = _spec(n_modes, layout)
    S, L_s, x = spec.slab.n_slabs, spec.slab.length, spec.fastener_local
    Phi = _dense_phi(spec)
    B = beams.slab_shapes(spec.slab.n_bending, L_s, x)
    kpi = beams.rail_wavenumbers(n_modes, spec.rail_length)
    rng = np.random.default_rng(n_modes)
    for local, dense in ((B, Phi.T @ np.kron(np.eye(S), B)), (np.eye(len(x)), Phi.T)):
        f = fasteners.slab_periodic(kpi, S, L_s, x, local)
        c = local.shape[1]
        v, w = ca.MX.sym("v", S * c), ca.MX.sym("w", n_modes)
        g = f.groups()
        F = ca.Function("F", [v, w], [fasteners.apply(ca.DM(f.F2), ca.DM(g.W), g, v),
                                      fasteners.apply_transpose(ca.DM(f.F2T), ca.DM(g.W), g, w)])
        for _ in range(3):
            vv, ww = rng.standard_normal(S * c), rng.standard_normal(n_modes)
            got = [np.array(o).ravel() for o in F(vv, ww)]
            for g, ref in zip(got, (dense @ vv, dense.T @ ww)):
                assert np.max(np.abs(g - ref)) <= REL * np.max(np.abs(ref))


def _functions(spec: ModelSpec) -> dict[str, ca.Function]:
    g = assemble.ModelGraph(spec)
    return {n: bind_constants(f, g.mats.constants()) for n, f in g.functions().items()
            if n in ("ode", "dae", "outputs")}


@pytest.mark.filterwarnings("ignore:rail.n_modes = .* resolves:UserWarning",
                            "ignore:rail.n_modes = .* exceeds:UserWarning")
@pytest.mark.parametrize("n_modes, layout, cars", [
    (60, "table3", 0),             # fast: a moving load, no car (no SymPy derivation of the car)
    *[pytest.param(n, lay, 1, marks=pytest.mark.slow) for n in MODE_COUNTS for lay in LAYOUTS]])
def test_factored_model_equals_the_dense_model(n_modes, layout, cars):
    """ode, dae and every output of the model built both ways, on random states."""
    spec = _spec(n_modes, layout, cars=cars)
    fast, dense = _functions(spec), _functions(replace(spec, rail_products="dense"))
    lay = assemble.layout(spec)
    from fstdyn.runtime.core.model import default_values
    vals = {**default_values(), "x_front0": 25.0, "x_load0": 12.0, "P_load": 1e5}
    p = np.concatenate([np.full(size, vals.get(name, 0.0)) for name, size, _, _
                        in assemble.parameter_layout(spec)])
    rng = np.random.default_rng(7)
    for _ in range(3):
        t = rng.uniform(0.0, 0.5)
        x = rng.standard_normal(2 * lay.n_dof) * 1e-4
        z = rng.uniform(0.0, 1e5, lay.n_wheels)
        for name, args in (("ode", (t, x, p)), ("dae", (t, x, z, p)), ("outputs", (t, x, p))):
            for a, b in zip(fast[name].call(list(args)), dense[name].call(list(args))):
                a, b = np.array(a).ravel(), np.array(b).ravel()
                assert a.shape == b.shape
                if b.size == 0:              # the wheel outputs of a model without cars
                    continue
                assert np.max(np.abs(a - b)) <= REL * max(np.max(np.abs(b)), 1e-300), name


def test_multiple_angle_sines_match_libm():
    theta = ca.MX.sym("theta")
    for n in (1, 7, 430):
        f = ca.Function("f", [theta], list(assemble.multiple_angle_sines(theta, n)))
        for th in (0.0, 0.37, 5.1):
            s, c = (np.array(v).ravel() for v in f(th))
            k = np.arange(1, n + 1)
            assert np.max(np.abs(s - np.sin(k * th))) < 1e-12
            assert np.max(np.abs(c - np.cos(k * th))) < 1e-12


@pytest.mark.parametrize("S, halve_from", [(1, 2), (3, 2), (8, 2), (12, 2), (43, 2), (2, 16),
                                           (6, 16), (8, 16), (86, 16)])
def test_slab_transform_and_its_adjoint(S, halve_from):
    """The halving transform over the folded dense one equals the dense [sin; cos](s r pi / S),
    and its adjoint the transposed matrix: odd S, a power of two and S = 4 · 3 halved down to
    1 or 3 (halve_from=2), even lengths left dense (folded with the single s = S / 2), and the
    default's 43 and 86 slabs."""
    S0 = fasteners.odd_part(S, halve_from=halve_from)
    F2 = fasteners.folded_transform_matrix(S0)
    n = F2.shape[1] // 2
    F2T = np.hstack([F2[:, :n].T, F2[:, n:].T])
    dense = fasteners.slab_transform_matrix(S)
    V, U = ca.MX.sym("V", S, 2), ca.MX.sym("U", 2 * S + 2, 2)
    f = ca.Function("f", [V, U], [fasteners.transform(ca.DM(F2), V, S, halve_from=halve_from),
                                  fasteners.transform_transpose(ca.DM(F2T), U, S, halve_from=halve_from)])
    rng = np.random.default_rng(S)
    vv, uu = rng.standard_normal((S, 2)), rng.standard_normal((2 * S + 2, 2))
    y, x = (np.array(o) for o in f(vv, uu))
    assert np.max(np.abs(y - dense @ vv)) < 1e-12 * S
    assert np.max(np.abs(x - dense.T @ uu)) < 1e-12 * S


def test_fold_maps_every_mode_to_a_residue_with_the_sine_sign():
    S = 7
    r, sigma = fasteners.fold(100, S)
    k, s = np.arange(1, 101)[:, None], np.arange(S)[None, :]
    assert np.allclose(np.sin(s * k * np.pi / S), sigma[:, None] * np.sin(s * r[:, None] * np.pi / S))
    assert np.allclose(np.cos(s * k * np.pi / S), np.cos(s * r[:, None] * np.pi / S))
    assert r.min() >= 0 and r.max() <= S


def test_layouts_by_name_and_the_modes_rule():
    uniform = ModelSpec()
    table3 = from_dict({"slab": {"fastener_positions": "table3"}})
    assert table3.fastener_local == FASTENER_LAYOUTS["table3"]
    assert np.allclose(uniform.fastener_local, FASTENER_LAYOUTS["uniform"])
    assert uniform.uniform_fasteners and not table3.uniform_fasteners
    assert table3.shortest_span == pytest.approx(0.375)       # across each joint
    assert uniform.modes_needed() == 430 and table3.modes_needed() == 688
    assert any("688 modes are needed" in n for n in validate(table3))
    with pytest.raises(SpecError, match="not a shipped layout"):
        from_dict({"slab": {"fastener_positions": "sparse"}})
    with pytest.raises(SpecError, match="fasteners_per_slab = 10: set it to 3"):
        validate(replace(uniform, slab=replace(uniform.slab, fastener_positions=(1.0, 3.0, 5.0))))
    with pytest.raises(SpecError, match="rail_products = 'fft'"):
        validate(replace(uniform, rail_products="fft"))


def test_uneven_layout_has_a_full_rail_block():
    """Phi^T Phi is sparse only for equally spaced fasteners: for an uneven layout the factored
    path computes it slab by slab too (QP_grid), and the Newton-matrix approximation keeps its strong entries (G0n)."""
    m_u = assemble.track_matrices(_spec(60, "uniform"))
    m_t = assemble.track_matrices(_spec(60, "table3"))
    assert m_u.G0_sparse and "QP_grid" not in m_u.constant_names()
    assert not m_t.G0_sparse and {"QP_grid", "G0n"} <= set(m_t.constant_names())


@pytest.mark.parametrize("layout", LAYOUTS)
def test_newton_rail_block_keeps_the_aliases_and_the_first_order_block(layout):
    """Above the fastener count n_f, modes k and 2 n_f ± k have equal columns of Phi at equally
    spaced fasteners (up to sign): Phi^T Phi couples them as strongly as each mode to itself, and
    the Newton-matrix approximation must keep that coupling (without it IDAS stalls at its first
    step with more than 2 n_f modes). Among the first-order modes the block is exact."""
    n_f = N_SLABS * 10
    m = assemble.track_matrices(_spec(2 * n_f + 30, layout))
    G, Gn, kc = m.G0, m.G0n, m.quasi_static_from
    assert kc == n_f and Gn.shape == G.shape
    kept = Gn != 0
    assert np.array_equal(Gn[kept], G[kept])                  # entries of G0, never altered
    assert np.array_equal(Gn[kc:, kc:], G[kc:, kc:])
    d = np.sqrt(np.abs(np.diag(G)))
    strong = (np.abs(G) >= assemble.G0N_COUPLING * np.outer(d, d)) & (G != 0)
    assert np.all(kept[strong])
    if layout == "uniform":
        assert np.array_equal(Gn, G)                          # sparse already: nothing dropped
        assert m.G0_sparse and "QP_grid" not in m.constant_names()  # and multiplied as it is
        k = 10                                                # mode 11 and its aliases 109, 131
        assert abs(G[k, 2 * n_f - k - 2]) == pytest.approx(G[k, k]) == pytest.approx(abs(G[k, 2 * n_f + k]))
        assert np.count_nonzero(G) <= 3 * G.shape[0]
    else:
        assert np.count_nonzero(Gn[:kc]) < 0.2 * Gn[:kc].size  # sparse outside the first-order block
