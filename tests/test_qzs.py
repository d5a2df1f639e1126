"""The QZS isolator, Sections 2.1–2.2 and the natural frequencies of Section 4.

Numbers the paper prints are compared at its printed precision only where Eqs. 4–5 reproduce
them; the others are asserted at the formula's value (closed form) and listed in the
"computed vs printed" table of docs/validation.md (checked against the code in
test_validation_table_matches_code).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from fstdyn.generator import qzs as sym
from fstdyn.runtime.core import isolator as core_isolator
from fstdyn.runtime.core.groups import KN_PER_MM, MM, Group, shipped

LIMIT = 3.0 * MM


def ev(name: str, **changes) -> core_isolator.Evaluation:
    g = shipped().get(name)
    return core_isolator.evaluate(g.with_(**changes) if changes else g)


def kN_mm(v: float) -> float:
    return v / KN_PER_MM


def printed(value: float, text: str) -> bool:
    """`value` rounded to the number of decimals of the printed `text` equals it."""
    decimals = len(text.split(".")[1]) if "." in text else 0
    return round(value, decimals) == float(text)


# ---------------------------------------------------------------------------------- SymPy

def test_eq5_is_the_derivative_of_eq4():
    assert sp.simplify(sp.diff(sym.force(), sym.x) - sym.stiffness_eq5()) == 0


def test_eq1_plus_sign_is_not_consistent_with_eq5():
    """Eq. 1's '+ F_i sin(theta)' gives a law whose derivative is not Eq. 5 (no negative stiffness)."""
    s = sp.sqrt(sym.x**2 + sym.l**2)
    plus = sym.Kv * sym.x + sym.nKh * (sym.L - s) * sym.x / s
    assert sp.simplify(sp.diff(plus, sym.x) - sym.stiffness_eq5()) != 0


def test_dimensionless_force_follows_from_eq4_and_printed_eq7_does_not():
    xh, lh, a = sym.x_hat, sym.l_hat, sym.alpha
    # Eq. 6's definitions applied to Eq. 4, here (not via the generator's helper)
    from_eq4 = sym.force().subs({sym.x: xh * sym.L, sym.l: lh * sym.L, sym.nKh: a * sym.Kv}) \
        / (sym.Kv * sym.L)
    expected = xh + a * xh * (1 - 1 / sp.sqrt(xh**2 + lh**2))
    assert sp.simplify(sp.factor_terms(from_eq4 - expected)) == 0
    assert sp.simplify(sym.force_hat() - expected) == 0
    point = {xh: sp.Rational(3, 10), lh: sp.Rational(1, 2), a: sp.Rational(1, 2)}
    diff = (sym.force_eq7_printed() - expected).subs(point)
    assert abs(float(diff)) > 0.1          # printed Eq. 7 is a different function
    # ... and is not even real for x_hat > l_hat (e.g. Table 1 case 4 at 3 mm: x_hat = l_hat = 0.3)
    assert not sym.force_eq7_printed().subs({xh: sp.Rational(2, 5), lh: sp.Rational(3, 10),
                                             a: 1}).is_real


def test_eq8_is_the_derivative_of_the_dimensionless_force():
    xh, lh, a = sym.x_hat, sym.l_hat, sym.alpha
    eq8_printed = 1 + a * (1 - lh**2 / (lh**2 + xh**2) ** sp.Rational(3, 2))
    assert sp.simplify(sp.diff(sym.force_hat(), xh) - eq8_printed) == 0
    assert sp.simplify(sym.stiffness_hat() - eq8_printed) == 0
    # the printed Eq. 7 does not have Eq. 8 as its derivative
    assert sp.simplify(sp.diff(sym.force_eq7_printed(), xh) - eq8_printed) != 0


# ---------------------------------------------------------------------------- CasADi law

@pytest.mark.parametrize("name", shipped().names())
def test_casadi_stiffness_equals_sympy_derivative_and_finite_difference(name):
    g = shipped().get(name)
    x = np.linspace(-LIMIT, LIMIT, 601)
    K = core_isolator.stiffness(g, x)
    scale = np.max(np.abs(K))
    K_sym = sp.lambdify([sym.x, sym.Kv, sym.alpha, sym.L, sym.l_hat],
                        sp.diff(sym.force_parametric(), sym.x), "numpy")
    K_ref = np.broadcast_to(K_sym(x, *g.params), x.shape)
    assert np.max(np.abs(K - K_ref)) <= 1e-8 * scale
    h = 3e-8                                       # m; truncation and round-off both ~1e-11
    fd = (core_isolator.force(g, x + h) - core_isolator.force(g, x - h)) / (2 * h)
    assert np.max(np.abs(K - fd)) <= 1e-8 * scale
    dK_fd = (core_isolator.stiffness(g, x + h) - core_isolator.stiffness(g, x - h)) / (2 * h)
    dK = core_isolator.stiffness_slope(g, x)
    assert np.max(np.abs(dK - dK_fd)) <= 1e-6 * max(np.max(np.abs(dK)), scale / g.L)


def _gauss_integral_of_K(g: Group, x: float) -> float:
    """integral_0^x K, composite Gauss–Legendre with panels no wider than l (K's scale)."""
    if x == 0:
        return 0.0
    panels = int(math.ceil(abs(x) / (g.l_hat * g.L))) + 1
    t, w = np.polynomial.legendre.leggauss(12)
    edges = np.linspace(0.0, x, panels + 1)
    a, b = edges[:-1, None], edges[1:, None]
    nodes = (0.5 * (b - a) * t + 0.5 * (a + b)).ravel()
    weights = (0.5 * (b - a) * w).ravel()
    return float(np.sum(weights * core_isolator.stiffness(g, nodes)))


groups_st = st.builds(
    lambda Kv, a, L, lh: Group("random", Kv * KN_PER_MM, a, L * MM, lh),
    st.floats(0.5, 50.0), st.floats(0.0, 3.0), st.floats(2.0, 50.0), st.floats(0.05, 0.95))


@settings(max_examples=60, deadline=None)
@given(g=groups_st, u=st.floats(-1.0, 1.0), limit_mm=st.floats(0.5, 10.0))
def test_property_force_odd_stiffness_even_force_is_integral_of_stiffness(g, u, limit_mm):
    x = u * limit_mm * MM
    F, K = core_isolator.force(g, [x, -x]), core_isolator.stiffness(g, [x, -x])
    F_scale = g.Kv * (1 + g.alpha) * max(abs(x), g.L)
    K_scale = g.Kv * (1 + g.alpha + g.alpha / g.l_hat)      # bounds |K| everywhere
    assert abs(F[0] + F[1]) <= 1e-12 * F_scale
    assert abs(K[0] - K[1]) <= 1e-12 * K_scale
    assert abs(core_isolator.force(g, 0.0)[0]) == 0.0
    integral = _gauss_integral_of_K(g, x)
    assert abs(F[0] - integral) <= 1e-10 * K_scale * max(abs(x), 1e-6)


# ------------------------------------------------------------ evaluation of a group

def test_extrema_are_refined_not_just_sampled():
    coarse = core_isolator.evaluate(shipped().get("case5"), samples=6)
    fine = core_isolator.evaluate(shipped().get("case5"), samples=4001)
    closed_min = 20 * (1 + 1.1 * (1 - 1 / 0.6))                 # K(0) of Eq. 5, kN/mm
    assert kN_mm(coarse.K_min) == pytest.approx(closed_min, rel=1e-12)
    assert coarse.K_max == pytest.approx(fine.K_max, rel=1e-12)
    assert abs(coarse.x_K_max) == pytest.approx(LIMIT, rel=1e-12)


def test_bistable_case4_is_unusable_with_rests_from_F_equal_zero():
    e = ev("T1-4")
    Kv, a, L, l = 10.0, 0.5, 10.0, 3.0                          # kN/mm, -, mm, mm
    # F = 0 off x = 0: 1 = a (L / s - 1), s = sqrt(x^2 + l^2)  =>  x^2 = (a L / (1 + a))^2 - l^2
    x_rest = math.sqrt((a * L / (1 + a)) ** 2 - l**2)
    assert not e.usable and e.status == "UNUSABLE" and not e.positive
    assert e.f_min is None and e.ratio_min is None
    assert kN_mm(e.K0) == pytest.approx(Kv * (1 + a * (1 - L / l)), rel=1e-12)
    rests = sorted(x / MM for x in e.stable_rests)
    assert rests == pytest.approx([-x_rest, x_rest], rel=1e-10)
    assert round(x_rest, 2) == 1.45                             # docs/model.md: "about ±1.45 mm"
    assert any(x == 0.0 and k < 0 for x, k in e.equilibria)     # x = 0 is the unstable one
    assert "±1.45 mm" in e.reason and "negative stiffness" in e.reason


def test_usable_groups_and_frequencies_of_the_default_mass():
    assert core_isolator.DEFAULT_MASS == pytest.approx(1.6 * 0.5 * 6.0 * 2500 / 5)      # 2400 kg
    e = ev("case1")
    assert e.usable and e.reason == ""
    assert e.f_min == pytest.approx(math.sqrt(1e7 / 2400) / (2 * math.pi), rel=1e-12)
    assert e.ratio_min == pytest.approx(1.0, rel=1e-12) and e.ratio_max == pytest.approx(1.0)
    usable = [g.name for g in shipped() if core_isolator.evaluate(g).usable]
    assert usable == [n for n in shipped().names() if n != "T1-4"]


def test_bad_limit_and_mass_are_refused():
    g = shipped().get("T1-1")
    from fstdyn.runtime.errors import InputError
    with pytest.raises(InputError, match="limit"):
        core_isolator.evaluate(g, limit=0.0)
    with pytest.raises(InputError, match="mass"):
        core_isolator.evaluate(g, mass=-1.0)


def test_shipped_groups_are_the_tables_as_printed():
    table1 = {1: (20.0, 0.5, 10.0, 0.5), 2: (15.0, 0.5, 10.0, 0.5), 3: (10.0, 0.5, 10.0, 0.5),
              4: (10.0, 0.3, 10.0, 0.5), 5: (10.0, 0.7, 10.0, 0.5), 6: (10.0, 0.7, 10.0, 1.0),
              7: (10.0, 0.6, 15.0, 0.5), 8: (10.0, 0.6, 15.0, 1.0), 9: (10.0, 0.6, 20.0, 0.5),
              10: (10.0, 0.6, 20.0, 1.0)}                        # (L mm, l_hat, Kv kN/mm, alpha)
    for case, (L, lh, Kv, a) in table1.items():
        g = shipped().get(f"T1-{case}")
        assert (g.L_mm, g.l_hat, g.Kv_kN_per_mm, g.alpha) == pytest.approx((L, lh, Kv, a))
        assert g.L == pytest.approx(L * 1e-3) and g.Kv == pytest.approx(Kv * 1e6)
    table4 = {1: (10.0, 0.0), 2: (7.0, 0.0), 3: (10.0, 0.5), 4: (15.0, 0.8), 5: (20.0, 1.1)}
    for case, (Kv, a) in table4.items():
        g = shipped().get(f"case{case}")
        assert shipped().get(f"T4-{case}") is g and shipped().get(f"TABLE4-CASE{case}") is g
        assert (g.Kv_kN_per_mm, g.alpha) == pytest.approx((Kv, a))
        if a > 0:
            assert (g.L_mm, g.l_hat) == pytest.approx((10.0, 0.6))
    assert len(shipped()) == 15


# ------------------------------------------------- Sections 2.2.1–2.2.3, printed numbers

def test_section_221_original_length():
    """K(0) = 5 kN/mm for cases 1–3; the 3 mm values belong to L = 10/15/20 mm (cases 3/2/1)."""
    for c in ("T1-1", "T1-2", "T1-3"):
        assert printed(kN_mm(ev(c).K0), "5")
    K3 = {c: kN_mm(core_isolator.stiffness(shipped().get(c), LIMIT)[0]) for c in ("T1-1", "T1-2", "T1-3")}
    F3 = {c: ev(c).F_limit / 1e3 for c in K3}
    # printed "cases 1, 2, 3: 8.7, 7.0, 6.2 kN/mm; 19.3, 17.1, 16.3 kN" -> L = 10, 15, 20 mm
    for case, k, f in (("T1-3", "8.7", "19.3"), ("T1-2", "7.0", "17.1"), ("T1-1", "6.2", "16.3")):
        assert printed(K3[case], k) and printed(F3[case], f)
    assert not printed(K3["T1-1"], "8.7") and not printed(F3["T1-1"], "19.3")   # text's order
    # "the shorter the original length, the higher the stiffness at the limit and the capacity"
    assert K3["T1-3"] > K3["T1-2"] > K3["T1-1"] and F3["T1-3"] > F3["T1-2"] > F3["T1-1"]


def test_section_222_length_ratio():
    for case, k3, k0, f in (("T1-3", "8.7", "5.0", "19.3"), ("T1-4", "9.1", "-1.7", "9.6"),
                            ("T1-5", "9.5", "7.9", "25.3")):
        e = ev(case)
        assert printed(kN_mm(core_isolator.stiffness(e.group, LIMIT)[0]), k3)
        assert printed(kN_mm(e.K0), k0) and printed(e.F_limit / 1e3, f)
    # proposed l_hat = 0.6 (= Table 4 case 3): "6.6 kN/mm to 9.0 kN/mm ... 22.6 kN"
    e = ev("T1-3", l_hat=0.6)
    assert printed(kN_mm(e.K_max), "9.0") and printed(e.F_limit / 1e3, "22.6")
    # the lower value is K(0) = 10 (1 + 0.5 (1 - 1/0.6)) = 6.67, printed 6.6 (docs/validation.md)
    assert kN_mm(e.K_min) == pytest.approx(10 * (1 + 0.5 * (1 - 1 / 0.6)), rel=1e-12)
    assert not printed(kN_mm(e.K_min), "6.6")


def test_section_223_cases_5_6_follow_from_l_hat_06_not_table1():
    """The text's 6.7–9.0 / 22.6 and 3.3–(8.0) / 15.3 are computed here with l_hat = 0.6."""
    for case, lo, hi, f in (("T1-5", "6.7", "9.0", "22.6"), ("T1-6", "3.3", None, "15.3")):
        e = ev(case, l_hat=0.6)
        assert printed(kN_mm(e.K_min), lo) and printed(e.F_limit / 1e3, f)
        assert hi is None or printed(kN_mm(e.K_max), hi)
        as_printed = ev(case)                                   # Table 1's l_hat = 0.7
        assert not printed(kN_mm(as_printed.K_min), lo) and not printed(as_printed.F_limit / 1e3, f)
    # case 6's upper end, printed 8.0: even with l_hat = 0.6 the formula gives 8.07 (docs/validation.md)
    e6 = ev("T1-6", l_hat=0.6)
    assert kN_mm(e6.K_max) == pytest.approx(_closed(10.0, 1.0, 0.6, 3.0)[1], rel=1e-12)
    assert not printed(kN_mm(e6.K_max), "8.0")


def test_section_223_cases_7_to_10_and_table4_groups():
    reproduced = {"T1-7": ("10.0", "13.6", "34.0"), "T1-8": ("5.0", "12.1", None),
                  "T1-9": ("13.3", "18.1", None), "case5": (None, None, "27.6")}
    for case, (lo, hi, f) in reproduced.items():
        e = ev(case)
        assert lo is None or printed(kN_mm(e.K_min), lo)
        assert hi is None or printed(kN_mm(e.K_max), hi)
        assert f is None or printed(e.F_limit / 1e3, f)


def _closed(Kv, a, lh, x_mm, L=10.0):
    """Eqs. 4 and 5 in kN, kN/mm, mm, written out here independently of the generator."""
    l = lh * L
    s = math.hypot(x_mm, l)
    return Kv * x_mm - a * Kv * (L - s) * x_mm / s, Kv + a * Kv * (1 - L * l * l / s**3)


@pytest.mark.parametrize("case, quantity, paper, at_x", [
    ("T1-8", "F", 23.0, 3.0), ("T1-9", "F", 45.0, 3.0), ("T1-10", "F", 30.5, 3.0),
    ("T1-10", "K", 4.0, 0.0), ("T1-10", "K", 15.4, 3.0),
    ("case4", "K", 6.3, 0.0), ("case4", "K", 12.5, 3.0), ("case4", "F", 27.4, 3.0),
    ("case5", "K", 4.0, 0.0), ("case5", "K", 15.4, 3.0),
])
def test_section_223_values_the_formulas_do_not_reproduce(case, quantity, paper, at_x):
    """Asserted at the formula's value; the printed value is in docs/validation.md's table."""
    e = ev(case)
    g = e.group
    F_c, K_c = _closed(g.Kv_kN_per_mm, g.alpha, g.l_hat, at_x)
    if quantity == "F":
        got = e.F_limit / 1e3
        assert got == pytest.approx(F_c, rel=1e-12)
    else:
        got = kN_mm(e.K_min if at_x == 0 else e.K_max)
        assert got == pytest.approx(K_c, rel=1e-12)
    assert not printed(got, f"{paper:.1f}")


# ------------------------------------------------------ Section 4 natural frequencies

def _paper_hz(ratio):
    """The paper's case-1 frequency, 10.0 Hz, scaled by f / f_case1 = sqrt(K / K_case1)."""
    return 10.0 * ratio


def test_section4_natural_frequencies_as_ratios_to_case1():
    r = {c: ev(c) for c in ("case1", "case2", "case3", "case4", "case5")}
    assert r["case1"].ratio_min == 1.0 and r["case1"].ratio_max == 1.0
    assert printed(_paper_hz(r["case2"].ratio_min), "8.4") and printed(_paper_hz(r["case2"].ratio_max), "8.4")
    assert printed(_paper_hz(r["case3"].ratio_min), "8.2") and printed(_paper_hz(r["case3"].ratio_max), "9.5")
    assert printed(_paper_hz(r["case4"].ratio_max), "11.3")
    # "about 12.5 Hz": 10 sqrt(15.76 / 10) = 12.56 (12.6 at printed precision; docs/validation.md)
    f5 = _paper_hz(r["case5"].ratio_max)
    assert 12.5 <= f5 < 12.6
    # lower bounds printed 8.0 and 6.4 Hz: the formula gives 10 sqrt(7/10) and 10 sqrt(5.33/10)
    assert _paper_hz(r["case4"].ratio_min) == pytest.approx(10 * math.sqrt(0.7), rel=1e-12)
    assert _paper_hz(r["case5"].ratio_min) == pytest.approx(10 * math.sqrt(16 / 30), rel=1e-12)
    assert not printed(_paper_hz(r["case4"].ratio_min), "8.0")
    assert not printed(_paper_hz(r["case5"].ratio_min), "6.4")
    # "the same minimum natural frequency under different axle loads": f_min is at x = 0
    for e in r.values():
        assert e.K_min == pytest.approx(e.K0, rel=1e-12)


# --------------------------------------------------------------- docs/validation.md

def test_validation_table_matches_code():
    import paper_table
    page = paper_table.PAGE.read_text(encoding="utf-8")
    begin, end = paper_table.MARKERS
    assert begin in page and end in page
    block = page.split(begin, 1)[1].split(end, 1)[0].strip()
    assert block == paper_table.markdown().strip(), \
        "docs/validation.md's table is stale: run `.venv/bin/python tests/paper_table.py --write`"


def test_root_refinement_finds_interior_stationary_points():
    """The refinement evaluate() applies to dK/dx, on a function with interior extrema."""
    f = math.cos                                    # zeros at ±pi/2, ±3pi/2 inside [-5, 5]
    xs = np.linspace(-5.0, 5.0, 8)                  # coarse: no sample near a zero
    roots = core_isolator.sign_change_roots(f, xs, np.cos(xs))
    assert roots == pytest.approx([-1.5 * math.pi, -0.5 * math.pi, 0.5 * math.pi, 1.5 * math.pi],
                                  abs=1e-14)
