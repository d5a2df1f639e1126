"""Checks of the symbolic 10-DOF car (generator/vehicle.py).

Coordinates: Zc, beta_c, Zt1, beta_t1, Zt2, beta_t2, Zw1..Zw4; Z down, beta front-down,
per-rail (half car) values; equations M q'' + C q' + K q = f_g - B p.
"""

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from sympy.physics.mechanics import LagrangesMethod, Point, ReferenceFrame

from fstdyn.generator import vehicle as veh

CAR = veh.derive_car()
TYPE_A = veh.type_a_per_rail()
IDX = {name: i for i, name in enumerate(veh.COORDINATE_NAMES)}


def _sym(name):
    return CAR.params[name]


def _modal(values=None, fixed_wheels=True):
    """Natural frequencies (Hz) and mass-scaled mode shapes of the car."""
    mats = veh.numeric_matrices(values)
    n = 6 if fixed_wheels else 10
    M, K = mats["M"][:n, :n], mats["K"][:n, :n]
    d = 1.0 / np.sqrt(np.diag(M))          # M is diagonal
    w2, V = np.linalg.eigh(d[:, None] * K * d[None, :])
    return np.sqrt(np.clip(w2, 0, None)) / (2 * np.pi), d[:, None] * V


def _mode_frequency(freqs, shapes, pattern):
    """Frequency of the mode whose shape is best aligned with ``pattern`` (6 fixed-wheel DOFs)."""
    pattern = np.asarray(pattern, float)
    cos = [abs(shapes[:, k] @ pattern) / (np.linalg.norm(shapes[:, k]) * np.linalg.norm(pattern))
           for k in range(shapes.shape[1])]
    k = int(np.argmax(cos))
    assert cos[k] > 0.99, f"no mode shaped like {pattern}: best alignment {cos[k]:.3f}"
    return freqs[k]


# --- API, conventions ---------------------------------------------------------------------

def test_api_names_and_shapes():
    assert tuple(str(qi.func) for qi in CAR.q) == veh.COORDINATE_NAMES
    assert set(CAR.params) == set(veh.PARAMETER_NAMES)
    assert CAR.M.shape == CAR.C.shape == CAR.K.shape == (10, 10)
    assert CAR.f_g.shape == (10, 1) and CAR.B.shape == (10, 4)
    assert set(veh.UNITS) == set(TYPE_A)


def test_type_a_per_rail_is_half_table_2():
    expected = {"M_c": 25440.0, "M_t": 1360.0, "M_w": 950.0, "J_c": 1.25e6, "J_t": 1.8e3,
                "K_pz": 1.05e6, "C_pz": 2.45e4, "K_sz": 1.25e6, "C_sz": 1.0e5,
                "l_c": 7.85, "l_t": 1.25, "g": 9.81}
    assert TYPE_A == pytest.approx(expected, rel=1e-12)


def test_wheel_offsets_front_to_back():
    assert veh.wheel_offsets(7.85, 1.25) == pytest.approx((9.1, 6.6, -6.6, -9.1))


def test_front_down_pitch_compresses_front_secondary_spring():
    # body pitched front-down, everything else at rest: the elastic force -K q pushes the
    # front bogie down (+) and pulls the rear bogie up (-), restoring moment on the body < 0.
    K = veh.numeric_matrices()["K"]
    q = np.zeros(10)
    q[IDX["beta_c"]] = 1e-3
    force = -K @ q
    expected = TYPE_A["K_sz"] * TYPE_A["l_c"] * 1e-3
    assert force[IDX["Zt1"]] == pytest.approx(expected, rel=1e-12)
    assert force[IDX["Zt2"]] == pytest.approx(-expected, rel=1e-12)
    assert force[IDX["beta_c"]] < 0


def test_contact_force_pushes_wheel_up_and_gravity_down():
    B = np.array(CAR.B, dtype=float)
    assert np.array_equal(B[6:], np.eye(4)) and not B[:6].any()
    g = _sym("g")
    expected_fg = [_sym("M_c") * g, 0, _sym("M_t") * g, 0, _sym("M_t") * g, 0] + [_sym("M_w") * g] * 4
    assert sp.simplify(CAR.f_g - sp.Matrix(expected_fg)) == sp.zeros(10, 1)


# --- matrix properties ----------------------------------------------------------------------

@pytest.mark.parametrize("name", ["M", "C", "K"])
def test_matrices_symmetric(name):
    A = getattr(CAR, name)
    assert sp.expand(A - A.T) == sp.zeros(10, 10)


def test_mass_matrix_diagonal_positive():
    M = veh.numeric_matrices()["M"]
    assert np.array_equal(M, np.diag(np.diag(M))) and np.all(np.diag(M) > 0)


def _zero_energy_modes():
    """Motions of the free car (wheels unsupported) that stretch no spring."""
    l_c, l_t = _sym("l_c"), _sym("l_t")
    bounce = sp.Matrix([1, 0, 1, 0, 1, 0, 1, 1, 1, 1])
    pitch = sp.Matrix([0, 1, l_c, 1, -l_c, 1, *veh.wheel_offsets(l_c, l_t)])
    # each bogie pitching with its wheelsets about its centre: the secondary spring sits at
    # the bogie centre, so it is not stretched either
    bogie1 = sp.Matrix([0, 0, 0, 1, 0, 0, l_t, -l_t, 0, 0])
    bogie2 = sp.Matrix([0, 0, 0, 0, 0, 1, 0, 0, l_t, -l_t])
    return bounce, pitch, bogie1, bogie2


def test_free_car_stiffness_null_space():
    modes = _zero_energy_modes()
    for mode in modes:
        assert sp.expand(CAR.K * mode) == sp.zeros(10, 1)
        assert sp.expand(CAR.C * mode) == sp.zeros(10, 1)
    K = veh.numeric_matrices()["K"]
    eig = np.linalg.eigvalsh(K)
    # rank 6: the null space is exactly the span of the four zero-energy modes
    assert np.linalg.matrix_rank(K, tol=1e-9 * eig.max()) == 6
    values = {CAR.params[k]: v for k, v in TYPE_A.items()}
    N = np.array(sp.Matrix.hstack(*modes).subs(values), dtype=float)
    assert np.linalg.matrix_rank(N) == 4
    assert eig.min() > -1e-9 * eig.max()          # positive semi-definite
    assert eig[4] > 1e5                           # fifth-smallest clearly non-zero


def test_stiffness_positive_definite_with_contact_springs():
    K = veh.numeric_matrices()["K"]
    k_H = 1.4e9                                   # N/m, order of a linearised Hertz spring
    K_total = K + np.diag([0.0] * 6 + [k_H] * 4)
    np.linalg.cholesky(K_total)                   # raises if not positive definite
    assert np.linalg.eigvalsh(K_total).min() > 1e5


# --- equations of motion: three routes --------------------------------------------------------

def test_lagrange_by_hand_equals_matrix_form():
    diff = (veh.lagrange_equations(CAR) - veh.matrix_residual(CAR)).applyfunc(sp.simplify)
    assert diff == sp.zeros(10, 1)


def test_sympy_lagranges_method_equals_matrix_form():
    # independent Euler-Lagrange operator: sympy.physics.mechanics with the damping and
    # contact forces as non-conservative generalised forces on one point per coordinate
    N = ReferenceFrame("N")
    forces = []
    for qi, qdi in zip(CAR.q, CAR.qd):
        P = Point(f"P_{qi.func}")
        P.set_vel(N, qdi * N.x)
        Q = -sp.diff(CAR.D, qdi) + sp.diff(CAR.W_p, qi)
        forces.append((P, Q * N.x))
    lm = LagrangesMethod(CAR.T - CAR.V_el - CAR.V_g, list(CAR.q), forcelist=forces, frame=N)
    eom = lm.form_lagranges_equations()
    assert sp.expand(eom - veh.matrix_residual(CAR)) == sp.zeros(10, 1)


def test_matrix_form_matches_zhai_published_equations():
    # Zhai & Sun (1994) vertical car equations, typed out (front bogie at +l_c)
    t = CAR.t
    Zc, bc, Zt1, bt1, Zt2, bt2, Zw1, Zw2, Zw3, Zw4 = CAR.q
    d = lambda f: f.diff(t)
    dd = lambda f: f.diff(t, 2)
    s = CAR.params
    Mc, Jc, Mt, Jt, Mw = s["M_c"], s["J_c"], s["M_t"], s["J_t"], s["M_w"]
    Kp, Cp, Ks, Cs, lc, lt, g = (s[k] for k in ("K_pz", "C_pz", "K_sz", "C_sz", "l_c", "l_t", "g"))
    p1, p2, p3, p4 = CAR.p

    def bogie(Zt, bt, sign, Zf, Zr):
        bounce = (Mt * dd(Zt) + (2 * Cp + Cs) * d(Zt) - Cp * (d(Zf) + d(Zr))
                  - Cs * (d(Zc) + sign * lc * d(bc)) + (2 * Kp + Ks) * Zt - Kp * (Zf + Zr)
                  - Ks * (Zc + sign * lc * bc) - Mt * g)
        pitch = (Jt * dd(bt) + 2 * Cp * lt**2 * d(bt) - Cp * lt * (d(Zf) - d(Zr))
                 + 2 * Kp * lt**2 * bt - Kp * lt * (Zf - Zr))
        return [bounce, pitch]

    def wheel(Zw, Zt, bt, sign, p):
        return (Mw * dd(Zw) + Cp * (d(Zw) - d(Zt) - sign * lt * d(bt))
                + Kp * (Zw - Zt - sign * lt * bt) - Mw * g + p)

    zhai = sp.Matrix([
        Mc * dd(Zc) + 2 * Cs * d(Zc) - Cs * (d(Zt1) + d(Zt2)) + 2 * Ks * Zc - Ks * (Zt1 + Zt2)
        - Mc * g,
        Jc * dd(bc) + 2 * Cs * lc**2 * d(bc) - Cs * lc * (d(Zt1) - d(Zt2))
        + 2 * Ks * lc**2 * bc - Ks * lc * (Zt1 - Zt2),
        *bogie(Zt1, bt1, +1, Zw1, Zw2), *bogie(Zt2, bt2, -1, Zw3, Zw4),
        wheel(Zw1, Zt1, bt1, +1, p1), wheel(Zw2, Zt1, bt1, -1, p2),
        wheel(Zw3, Zt2, bt2, +1, p3), wheel(Zw4, Zt2, bt2, -1, p4)])
    assert sp.expand(zhai - veh.matrix_residual(CAR)) == sp.zeros(10, 1)


# --- statics ---------------------------------------------------------------------------------

def _weight(v):
    return (v["M_c"] + 2 * v["M_t"] + 4 * v["M_w"]) * v["g"]


def test_static_wheel_loads_type_a():
    p = veh.static_wheel_loads()
    assert p.sum() == pytest.approx(_weight(TYPE_A), rel=1e-9)
    assert np.all((78.0e3 < p) & (p < 78.8e3))            # measured 78.382 kN
    assert np.allclose(p, p[0], rtol=1e-9, atol=0)


@settings(max_examples=20, deadline=None)
@given(mc=st.floats(1e4, 4e4), mt=st.floats(5e2, 3e3), mw=st.floats(5e2, 2e3),
       lc=st.floats(3.0, 10.0), lt=st.floats(0.8, 1.5), kp=st.floats(5e5, 5e6),
       ks=st.floats(2e5, 5e6))
def test_static_wheel_loads_sum_to_weight_any_car(mc, mt, mw, lc, lt, kp, ks):
    v = dict(TYPE_A, M_c=mc, M_t=mt, M_w=mw, l_c=lc, l_t=lt, K_pz=kp, K_sz=ks)
    p = veh.static_wheel_loads(v)
    assert p.sum() == pytest.approx(_weight(v), rel=1e-9)
    # symmetric car: each wheel carries a quarter (the suspension does not matter)
    assert p == pytest.approx([_weight(v) / 4] * 4, rel=1e-9)


def test_static_deflections_free_body_hand_check():
    v = TYPE_A
    q = veh.static_deflection_fixed_wheels(v)
    # free body of the car body: two secondary springs carry M_c g  -> each M_c g / 2
    body_rel = (v["M_c"] * v["g"] / 2) / v["K_sz"]
    # free body of a bogie: its secondary spring load + its weight, on two primary springs
    bogie_rel = ((v["M_c"] * v["g"] / 2 + v["M_t"] * v["g"]) / 2) / v["K_pz"]
    assert q[IDX["Zc"]] - q[IDX["Zt1"]] == pytest.approx(body_rel, rel=1e-9)   # 99.8 mm
    assert q[IDX["Zc"]] - q[IDX["Zt2"]] == pytest.approx(body_rel, rel=1e-9)
    assert q[IDX["Zt1"]] == pytest.approx(bogie_rel, rel=1e-9)                 # 65.8 mm
    assert q[IDX["Zt2"]] == pytest.approx(bogie_rel, rel=1e-9)
    assert abs(q[IDX["beta_c"]]) < 1e-12 and abs(q[IDX["beta_t1"]]) < 1e-12
    assert np.all(q[6:] == 0)


def test_extra_load_on_front_bogie_goes_to_front_wheels():
    # a heavier front bogie: its two wheels carry the extra, the rear ones nothing of it
    mats = veh.numeric_matrices()
    K, f = mats["K"], mats["f_g"].copy()
    f[IDX["Zt1"]] += 1.0e4                                  # 10 kN extra down on bogie 1
    q = np.zeros(10)
    q[:6] = np.linalg.solve(K[:6, :6], f[:6])
    p = f[6:] - K[6:] @ q
    p0 = veh.static_wheel_loads()
    assert p.sum() == pytest.approx(_weight(TYPE_A) + 1.0e4, rel=1e-9)
    assert p[:2] - p0[:2] == pytest.approx([5.0e3, 5.0e3], rel=1e-9)   # +5 kN each
    assert p[2:] - p0[2:] == pytest.approx([0.0, 0.0], abs=1e-6)
    assert p[0] == pytest.approx(p[1], rel=1e-9) and p[2] == pytest.approx(p[3], rel=1e-9)


# --- natural frequencies on fixed wheels -----------------------------------------------------

def _two_mass_frequencies(m1, m2, k1, k2):
    """Hz of m1 on spring k1 to m2, m2 on spring k2 to ground (quadratic in w^2)."""
    a = m1 * m2
    b = -(m1 * (k1 + k2) + m2 * k1)
    c = k1 * k2
    root = np.sqrt(b * b - 4 * a * c)
    return np.sqrt(np.array([(-b - root) / (2 * a), (-b + root) / (2 * a)])) / (2 * np.pi)


def test_body_bounce_frequency_two_mass_hand_calculation():
    v = TYPE_A
    freqs, shapes = _modal(v)
    bounce = _mode_frequency(freqs, shapes, [1, 0, 0.4, 0, 0.4, 0])
    # symmetric motion decouples: body M_c on 2 K_sz, both bogies 2 M_t on 4 K_pz
    low, high = _two_mass_frequencies(v["M_c"], 2 * v["M_t"], 2 * v["K_sz"], 4 * v["K_pz"])
    assert bounce == pytest.approx(low, rel=1e-9)          # measured 1.2397 Hz
    # bogie-bounce (in phase) is the second symmetric mode
    assert _mode_frequency(freqs, shapes, [-0.04, 0, 1, 0, 1, 0]) == pytest.approx(high, rel=1e-9)
    # body on series springs 2 K_sz + 4 K_pz, bogie mass ignored: 1.2492 Hz, 0.76 % above
    k_eff = 1.0 / (1.0 / (2 * v["K_sz"]) + 1.0 / (4 * v["K_pz"]))
    assert bounce == pytest.approx(np.sqrt(k_eff / v["M_c"]) / (2 * np.pi), rel=1e-2)


def test_body_pitch_and_bogie_pitch_frequencies():
    v = TYPE_A
    freqs, shapes = _modal(v)
    pitch = _mode_frequency(freqs, shapes, [0, 1 / v["l_c"], 0.4, 0, -0.4, 0])
    # antisymmetric motion (Zt2 = -Zt1) decouples: per side, body pitch as a mass
    # J_c / (2 l_c^2) at the bogie point on K_sz, bogie M_t on 2 K_pz
    low, _ = _two_mass_frequencies(v["J_c"] / (2 * v["l_c"] ** 2), v["M_t"], v["K_sz"],
                                   2 * v["K_pz"])
    assert pitch == pytest.approx(low, rel=1e-9)            # measured 1.3856 Hz
    # series-spring estimate (bogie mass ignored): 1.3989 Hz, 0.96 % above
    k_theta = 2 * v["l_c"] ** 2 / (1 / v["K_sz"] + 1 / (2 * v["K_pz"]))
    assert pitch == pytest.approx(np.sqrt(k_theta / v["J_c"]) / (2 * np.pi), rel=2e-2)
    # bogie pitch on fixed wheels is decoupled: sqrt(2 K_pz l_t^2 / J_t) = 6.795 Hz
    f_bt = np.sqrt(2 * v["K_pz"] * v["l_t"] ** 2 / v["J_t"]) / (2 * np.pi)
    # (a double eigenvalue, one per bogie, so compare frequencies rather than shapes)
    assert np.sum(np.isclose(freqs, f_bt, rtol=1e-9, atol=0)) == 2
