"""Rail and slab Ritz modes (generator/beams.py) against independent references."""
from __future__ import annotations

from functools import lru_cache

import mpmath as mp
import numpy as np
import pytest
import sympy as sp

from fstdyn.generator import beams

# Free–free beam roots of cos z cosh z = 1, literature values (Blevins, Formulas for Natural
# Frequency and Mode Shape; Rao, Vibration of Continuous Systems).
LITERATURE_ROOTS = [4.730040744862704, 7.853204624095838, 10.99560783800167, 14.13716549125746]

# Half slab of the default track (docs/model.md, "Coordinates and signs").
E_S, WIDTH, THICK, RHO, L_S = 35e9, 1.6, 0.5, 2500.0, 6.0
I_S, RHOA = WIDTH * THICK**3 / 12, RHO * WIDTH * THICK
M_S = RHOA * L_S

# CHN60 rail.
E_R, I_R, M_R = 2.06e11, 3.217e-5, 60.64


# ----------------------------------------------------------------------- free–free roots

def test_roots_match_literature():
    roots = beams.free_free_roots(len(LITERATURE_ROOTS))
    np.testing.assert_allclose(roots, LITERATURE_ROOTS, rtol=1e-12, atol=0)


def test_roots_solve_characteristic_equation():
    # Relative residual: cosh(33) ~ 1e14, so scale by cosh z.
    with mp.workdps(30):
        for z in beams.free_free_roots_mp(10):
            assert abs(mp.cos(z) * mp.cosh(z) - 1) / mp.cosh(z) < mp.mpf(10) ** -25
    # Each root lies in its own bracket ((n + 1/2) pi +- 0.02), so none is skipped.
    n = np.arange(1, 11)
    assert np.all(np.abs(np.array(beams.free_free_roots(10)) - (n + 0.5) * np.pi) < 0.02)


def test_characteristic_derived_from_free_ends():
    d = beams.free_free_characteristic()
    z = beams.sym.z
    assert d["at_0"] == (0, 0)
    assert sp.simplify(d["characteristic"] - (sp.cos(z) * sp.cosh(z) - 1)) == 0
    C_text = (sp.cosh(z) - sp.cos(z)) / (sp.sinh(z) - sp.sin(z))
    assert sp.simplify(d["C"] - C_text) == 0


def test_C_satisfies_both_end_conditions():
    # X''(L) = 0 gives (cosh - cos)/(sinh - sin); X'''(L) = 0 gives (sinh + sin)/(cosh - cos).
    # They agree only at the roots, so this checks roots and C together.
    for z in beams.free_free_roots(6):
        C = beams.free_free_C(z)
        other = (np.sinh(z) + np.sin(z)) / (np.cosh(z) - np.cos(z))
        assert C == pytest.approx(other, rel=1e-12)
    assert beams.free_free_C(LITERATURE_ROOTS[0]) == pytest.approx(0.982502214576238, rel=1e-12)


# ------------------------------------------------------------------- slab frequencies

@lru_cache(maxsize=None)
def _legendre_ritz_eigenvalues(P: int = 30) -> list:
    """Eigenvalues of the unit free–free beam (EI = rhoA = L = 1) by Rayleigh–Ritz.

    Basis: shifted Legendre polynomials of degree <= P on [0, 1], no constraints (free ends are
    natural conditions). Exact rational matrices, mpmath eigenvalues. Independent of the roots
    and shapes under test; lambda_n = (beta_n L)^4, two zero eigenvalues for the rigid modes.
    """
    t = sp.Symbol("t")
    d2 = [sp.Poly(sp.legendre_poly(i, t), t).diff(t).diff(t) for i in range(P + 1)]

    def integral(p):
        q = p.integrate()
        return q.eval(1) - q.eval(-1)

    with mp.workdps(40):
        # Mass matrix diag(1/(2i+1)); symmetric scaling to a standard eigenproblem.
        A = mp.matrix(P + 1, P + 1)
        for i in range(2, P + 1):
            for j in range(i, P + 1):
                Kij = 8 * integral(d2[i] * d2[j])   # (d/dx)^2 = 4 (d/dt)^2, dx = dt/2
                A[i, j] = A[j, i] = mp.mpf(Kij) * mp.sqrt((2 * i + 1) * (2 * j + 1))
        return sorted(mp.eigsy(A, eigvals_only=True))


def test_slab_frequencies_vs_legendre_ritz():
    ev = _legendre_ritz_eigenvalues()
    n_b = 5
    scale = E_S * I_S / (RHOA * L_S**4)
    omega2_ritz = np.array([float(ev[2 + n]) for n in range(n_b)]) * scale
    omega2 = beams.slab_omega2(n_b, E_S, I_S, M_S, L_S)
    assert np.all(omega2[:2] == 0) and abs(float(ev[0])) < 1e-25 and abs(float(ev[1])) < 1e-25
    np.testing.assert_allclose(omega2[2:], omega2_ritz, rtol=1e-9, atol=0)
    # Analytic formula with the literature roots.
    analytic = np.array(LITERATURE_ROOTS) ** 2 * np.sqrt(scale)
    np.testing.assert_allclose(np.sqrt(omega2[2:6]), analytic, rtol=1e-9)


def test_half_slab_frequencies_hz():
    f = np.sqrt(beams.slab_omega2(3, E_S, I_S, M_S, L_S)[2:]) / (2 * np.pi)
    np.testing.assert_allclose(f, [53.0, 147.0, 289.0], atol=1.0)


def test_modal_stiffness_eq15():
    K = beams.slab_modal_stiffness(4, E_S, I_S, L_S)
    beta = np.array(LITERATURE_ROOTS) / L_S
    np.testing.assert_allclose(K[2:], E_S * I_S * beta**4 * L_S, rtol=1e-12)
    assert K.shape == (6,) and np.all(K[:2] == 0)


def test_modal_parameters_accept_casadi_symbols():
    ca = pytest.importorskip("casadi")
    E, M = ca.SX.sym("E"), ca.SX.sym("M")
    f = ca.Function("f", [E, M], [beams.slab_omega2(3, E, I_S, M, L_S)])
    np.testing.assert_allclose(f(E_S, M_S).full().ravel(), beams.slab_omega2(3, E_S, I_S, M_S, L_S))
    g = ca.Function("g", [E], [beams.rail_omega2(4, E, I_R, M_R, 100.0)])
    np.testing.assert_allclose(g(E_R).full().ravel(), beams.rail_omega2(4, E_R, I_R, M_R, 100.0))


# ------------------------------------------------------------------ slab shapes

@lru_cache(maxsize=None)
def _integrals(n_b: int):
    return beams.slab_modal_integrals(n_b, digits=30, L_s=6)


def test_slab_normalisation_and_orthogonality():
    n_b = 6
    M, K = _integrals(n_b)
    n = 2 + n_b
    M = np.array([[float(M[a, b]) for b in range(n)] for a in range(n)])
    K = np.array([[float(K[a, b]) for b in range(n)] for a in range(n)])
    # int X_m X_n = L_s delta_mn: the normalisation Eq. 15 relies on.
    np.testing.assert_allclose(M, L_S * np.eye(n), rtol=0, atol=1e-12 * L_S)
    # int X_m'' X_n'' = beta_n^4 L_s delta_mn (Rayleigh quotient = beta^4 = literature root^4).
    beta4 = np.concatenate([[0, 0], (np.array(beams.free_free_roots(n_b)) / L_S) ** 4])
    np.testing.assert_allclose(K, np.diag(beta4 * L_S), rtol=0, atol=1e-12 * beta4.max() * L_S)
    rq = np.diag(K)[2:6] / np.diag(M)[2:6]
    np.testing.assert_allclose(rq, (np.array(LITERATURE_ROOTS) / L_S) ** 4, rtol=1e-11)


@pytest.mark.parametrize("L", [1.0, 6.0, 25.0])
def test_slab_shapes_vs_mpmath(L):
    n_b = 10
    xi = np.concatenate([np.linspace(0.0, L, 41), L * np.array([1e-3, 0.5 - 1e-9, 1 - 1e-3])])
    X = beams.slab_shapes(n_b, L, xi)
    assert X.shape == (len(xi), 2 + n_b)
    with mp.workdps(beams.guarded_digits(n_b, 30)):
        for n, e in enumerate(beams.slab_shape_exprs(n_b)):
            f = sp.lambdify(beams.sym.xi, e.subs(beams.sym.L_s, sp.nsimplify(L)), "mpmath")
            ref = np.array([float(f(mp.mpf(q))) for q in xi])
            err = np.max(np.abs(X[:, n] - ref)) / np.max(np.abs(ref))
            assert err < 1e-10, (n, err)


def test_slab_shapes_end_values_and_symmetry():
    # Literature: free–free modes have X(0) = 2, X(L) = 2 (-1)^(n+1), and are symmetric or
    # antisymmetric about mid-span. The naive cosh - C sinh evaluation fails this at n = 10.
    n_b, L = 10, 6.0
    xi = np.linspace(0.0, L, 121)
    X = beams.slab_shapes(n_b, L, xi)[:, 2:]
    sign = (-1.0) ** np.arange(n_b)
    np.testing.assert_allclose(X[0], 2.0, rtol=1e-12)
    np.testing.assert_allclose(X[-1], 2.0 * sign, rtol=1e-12)
    np.testing.assert_allclose(X[::-1], X * sign, rtol=0, atol=1e-11)


def test_slab_rigid_modes():
    xi = np.array([0.0, 1.5, 3.0, 6.0])
    X = beams.slab_shapes(2, 6.0, xi)
    np.testing.assert_array_equal(X[:, 0], 1.0)
    np.testing.assert_allclose(X[:, 1], np.sqrt(3) * np.array([1, 0.5, 0, -1]), atol=1e-15)


# --------------------------------------------------------------------------- rail

def test_rail_modal_terms_symbolic():
    s = beams.sym
    t = beams.rail_modal_terms()
    assert sp.simplify(t["mass"] - 1) == 0
    assert sp.simplify(t["stiffness"] - t["eq11"]) == 0
    assert sp.simplify(t["eq11"] - s.E_r * s.I_r / s.m_r * (s.k * sp.pi / s.l_r) ** 4) == 0
    # Orthogonality for j != k, value 1 / Eq. 11 coefficient on the diagonal.
    assert t["mass_jk"].subs({s.j: 2, s.k: 5}) == 0
    assert t["stiffness_jk"].subs({s.j: 3, s.k: 4}) == 0
    assert sp.simplify(t["mass_jk"].subs(s.j, s.k) - 1) == 0


def test_rail_frequencies_from_sympy_stiffness():
    s = beams.sym
    n, l_r = 430, 258.0
    stiff = sp.lambdify((s.k, s.E_r, s.I_r, s.m_r, s.l_r), beams.rail_modal_terms()["stiffness"])
    k = np.arange(1, n + 1)
    from_sympy = np.array([stiff(int(kk), E_R, I_R, M_R, l_r) for kk in k])
    textbook = ((k * np.pi / l_r) ** 2 * np.sqrt(E_R * I_R / M_R)) ** 2
    np.testing.assert_allclose(from_sympy, textbook, rtol=1e-13)
    np.testing.assert_allclose(beams.rail_omega2(n, E_R, I_R, M_R, l_r), textbook, rtol=1e-13)


def test_rail_shapes_vs_sympy():
    s = beams.sym
    Y = sp.lambdify((s.k, s.x, s.l_r, s.m_r), beams.rail_shape_expr(), "mpmath")
    x = np.array([0.0, 0.3, 17.1, 128.9, 257.7, 258.0])
    num = beams.rail_shapes(430, 258.0, M_R, x)
    with mp.workdps(30):
        ref = np.array([[float(Y(k, mp.mpf(q), mp.mpf(258), mp.mpf(M_R))) for k in range(1, 431)]
                        for q in x])
    # The phase k pi x / l_r reaches 430 pi: its double rounding (about 1.5e-13 rad there) bounds
    # the error of the sine, so the bound is 4 ulp of that phase, not of the amplitude.
    phase_ulp = np.spacing(430 * np.pi)
    np.testing.assert_allclose(num, ref, rtol=0, atol=4 * phase_ulp * np.sqrt(2 / (M_R * 258.0)))


def test_fastener_positions():
    x = beams.fastener_positions(430, 0.6)
    assert x[0] == pytest.approx(0.3) and x[-1] == pytest.approx(258.0 - 0.3)
    np.testing.assert_allclose(np.diff(x), 0.6, rtol=1e-12)
    np.testing.assert_allclose(beams.fastener_positions(3, 2.0, x0=10.0), [11.0, 13.0, 15.0])


def test_rail_modes_discretely_orthogonal_at_fasteners():
    n_f, d = 430, 0.6
    l_r = n_f * d
    Y = beams.rail_shapes(n_f, l_r, M_R, beams.fastener_positions(n_f, d))
    G = Y.T @ Y
    diag = n_f / (M_R * l_r)
    off = G - np.diag(np.diag(G))
    assert np.max(np.abs(off)) <= 1e-12 * diag
    # DST-II: k < n_f gives n_f/2 times 2/(m l); k = n_f samples sin = +-1, twice as much.
    np.testing.assert_allclose(np.diag(G)[:-1], diag, rtol=1e-12)
    assert G[-1, -1] == pytest.approx(2 * diag, rel=1e-12)


def test_rail_shapes_are_the_normalised_sines():
    x = np.array([0.0, 0.3, 17.1, 257.7])
    assert np.array_equal(beams.rail_shapes(430, 258.0, M_R, x),
                          np.sqrt(2.0 / (M_R * 258.0)) * beams.rail_sines(430, 258.0, x))
    kpi = beams.rail_wavenumbers(430, 258.0)
    np.testing.assert_allclose(beams.rail_sines(430, 258.0, x), np.sin(np.outer(x, kpi)),
                               rtol=0, atol=1e-12)


def test_the_model_is_built_from_these_functions():
    """The assembled track matrices are exactly products of the shapes tested above (no copy
    of them in generator/assemble.py)."""
    from fstdyn.generated.spec import ModelSpec, RailSpec, SlabSpec
    from fstdyn.generator import assemble
    spec = ModelSpec(rail=RailSpec(n_modes=40), slab=SlabSpec(n_slabs=4))
    m, sl, d = assemble.track_matrices(spec), spec.slab, spec.fastener_spacing
    xf_local = beams.fastener_positions(sl.fasteners_per_slab, d)
    Phi = beams.rail_sines(40, spec.rail_length, beams.track_fastener_positions(4, sl.length, xf_local))
    Sf = np.kron(np.eye(4), beams.slab_shapes(sl.n_bending, sl.length,
                                              beams.fastener_positions(sl.fasteners_per_slab, d)))
    Sg = np.kron(np.eye(4), beams.slab_shapes(sl.n_bending, sl.length, sl.isolator_positions))
    assert np.array_equal(m.A, Phi.T @ Sf) and np.array_equal(m.Sg, Sg)
    assert np.array_equal(m.kpi, beams.rail_wavenumbers(40, spec.rail_length))
