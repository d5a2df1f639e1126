"""Track irregularity: FRA PSD, random-phase samples, CSV profiles, B-spline fit (fast, no SciPy)."""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from fstdyn.runtime.core import irregularity as ir
from fstdyn.runtime.report import figures

BAND = (0.1, 30.0)
W_LO, W_HI = 2 * math.pi / 30.0, 2 * math.pi / 0.1


def clamped_knots(x0: float, x1: float, n: int) -> np.ndarray:
    """The generated model's knot vector: [x0]*3 + linspace(x0, x1, n+1) + [x1]*3."""
    return np.concatenate([[x0] * 3, np.linspace(x0, x1, n + 1), [x1] * 3])


def welch_psd(eta: np.ndarray, h: float, seg: int):
    """One-sided PSD in m^2/(rad/m) by Hann-windowed, 50 %-overlapping segment periodograms."""
    w = np.hanning(seg)
    starts = range(0, eta.size - seg + 1, seg // 2)
    acc = np.zeros(seg // 2 + 1)
    for s in starts:
        acc += np.abs(np.fft.rfft(w * eta[s:s + seg])) ** 2
    acc /= len(starts)
    G = 2.0 * h * acc / np.sum(w**2)            # one-sided, per (cycle/m)
    omega = 2 * np.pi * np.fft.rfftfreq(seg, h)
    return omega[1:-1], G[1:-1] / (2 * np.pi)    # per (rad/m); drop DC and Nyquist


# --- PSD ---------------------------------------------------------------------------------------
def test_psd_class5_hand_value():
    # Hand computation at Omega = 2 rad/m, class 5, k = 0.25:
    # k*A = 0.25*0.2095 = 0.052375; * Wc^2 (0.67980025) = 0.0356045...;
    # Omega^2 (Omega^2 + Wc^2) = 4 * 4.67980025 = 18.719201  ->  1.902033e-3 cm^2/(rad/m)
    assert ir.psd(2.0) == pytest.approx(1.902033e-3 * 1e-4, rel=1e-6)
    assert ir.psd(2.0, 5, k=0.5) == pytest.approx(2 * 1.902033e-7, rel=1e-6)
    # low- and high-frequency asymptotes: k A / Omega^2 and k A Wc^2 / Omega^4
    assert ir.psd(1e-3) == pytest.approx(0.052375e-4 / 1e-6, rel=1e-5)
    assert ir.psd(1e3) == pytest.approx(0.052375e-4 * 0.67980025 / 1e12, rel=1e-5)


def test_psd_classes_ordered_and_checked():
    w = np.geomspace(0.05, 100.0, 50)
    S = np.array([ir.psd(w, c) for c in range(1, 7)])
    assert np.all(np.diff(S, axis=0) < 0)              # class 1 roughest ... class 6 smoothest
    assert S[5] == pytest.approx(S[4] * 0.0339 / 0.2095, rel=1e-12)
    for bad in (0, 7, 5.5, True):
        with pytest.raises(ValueError, match="track_class"):
            ir.psd(1.0, bad)
    with pytest.raises(ValueError, match="omega"):
        ir.psd(np.array([1.0, 0.0]))
    with pytest.raises(ValueError, match="band"):
        ir.sample([0.0, 1.0], band=(30.0, 0.1))


def test_band_variance_equals_numerical_integral():
    # trapezoid on a fine logarithmic grid (integrand * Omega in d ln Omega)
    u = np.linspace(math.log(W_LO), math.log(W_HI), 200_001)
    w = np.exp(u)
    f = ir.psd(w) * w
    num = float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(u)))
    assert ir.band_variance() == pytest.approx(num, rel=1e-8)
    assert math.sqrt(ir.band_variance()) == pytest.approx(4.075e-3, rel=1e-3)   # RMS 4.08 mm
    # the amplitudes carry exactly the band's variance: sum a^2/2 = integral of S
    om, amp, ph = ir.components(n_waves=300)
    assert np.sum(amp**2) / 2 == pytest.approx(num, rel=1e-8)


# --- samples -----------------------------------------------------------------------------------
def test_sample_variance_over_one_period_matches_psd_integral():
    """Over one period 2pi/dOmega of the sum the cross terms vanish: mean eta^2 = integral of S."""
    n = 2000
    period = 2 * math.pi / ((W_HI - W_LO) / n)           # 200.7 m
    x = np.arange(0.0, period, 0.02)
    target = ir.band_variance()
    for seed in range(4):
        eta = ir.sample(x, seed=seed, n_waves=n)
        assert np.mean(eta**2) == pytest.approx(target, rel=0.03)
    # a factor-2 amplitude convention error (a_n = sqrt(S dOmega)) would give 0.5
    assert np.mean(ir.sample(x, n_waves=n) ** 2) / target > 0.9


def test_sample_periodogram_follows_psd():
    h, length = 0.02, 4000.0
    x = np.arange(0.0, length, h)
    eta = ir.sample(x, seed=7)
    om, P = welch_psd(eta, h, seg=10_000)                # 200 m segments, 39 averages
    mid = (om > 2 * math.pi / 10.0) & (om < 2 * math.pi / 0.5)
    ratio = P[mid] / ir.psd(om[mid])
    assert np.mean(ratio) == pytest.approx(1.0, abs=0.2)
    # and octave by octave (each octave averages many bins)
    edges = 2 * math.pi / np.array([10.0, 5.0, 2.5, 1.25, 0.625])
    for a, b in zip(edges[:-1], edges[1:]):
        sel = (om >= a) & (om < b)
        assert np.mean(P[sel]) / np.mean(ir.psd(om[sel])) == pytest.approx(1.0, abs=0.3)


def test_same_seed_same_profile_different_seed_differs():
    x = np.linspace(0.0, 258.0, 12_901)
    a = ir.sample(x)                                      # DEFAULT_SEED
    assert np.array_equal(a, ir.sample(x, seed=ir.DEFAULT_SEED))
    assert np.array_equal(a, ir.sample(x, seed=None))
    b = ir.sample(x, seed=ir.DEFAULT_SEED + 1)
    assert not np.allclose(a, b)
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.3
    assert a.shape == x.shape
    assert ir.sample(x.reshape(-1, 1)).shape == (x.size, 1)


def test_fast_uniform_path_equals_direct_sum_and_subranges_agree():
    x = np.linspace(0.0, 100.0, 5001)                     # uniform -> chirp-z evaluation
    n = ir.default_n_waves(100.0)
    fast = ir.sample(x, seed=3, n_waves=n)
    direct = ir.sample(x[::-1], seed=3, n_waves=n)[::-1]   # not increasing -> direct sum
    rms = np.sqrt(np.mean(direct**2))
    assert np.max(np.abs(fast - direct)) < 1e-11 * rms
    # the realisation is a function of x: a sub-range with the same n_waves gives the same values
    part = ir.sample(x[1234:2345], seed=3, n_waves=n)
    assert np.max(np.abs(part - direct[1234:2345])) < 1e-11 * rms
    # default n_waves: period 2pi/dOmega >= 4 x span
    dw = (W_HI - W_LO) / ir.default_n_waves(258.0)
    assert 2 * math.pi / dw >= 4 * 258.0


def test_band_limits_respected():
    om, amp, _ = ir.components(n_waves=5000)
    assert om.min() > W_LO and om.max() < W_HI and np.all(amp > 0)
    # narrow band 2-4 m: the windowed spectrum of a long record has no energy outside it
    h, x = 0.05, np.arange(0.0, 2000.0, 0.05)
    eta = ir.sample(x, band=(2.0, 4.0), seed=11)
    F = np.abs(np.fft.rfft(np.hanning(x.size) * eta)) ** 2
    w = 2 * np.pi * np.fft.rfftfreq(x.size, h)
    outside = (w < 0.97 * 2 * np.pi / 4.0) | (w > 1.03 * 2 * np.pi / 2.0)
    assert F[outside].sum() < 1e-8 * F.sum()
    # paper band: nothing below 0.1 m wavelength (sampled at 0.01 m, Nyquist 0.02 m)
    h, x = 0.01, np.arange(0.0, 400.0, 0.01)
    eta = ir.sample(x, seed=5)
    om, P = welch_psd(eta, h, seg=8192)
    just_in = (om > 0.8 * W_HI) & (om < 0.95 * W_HI)
    beyond = (om > 1.1 * W_HI)
    assert np.mean(P[just_in]) / np.mean(ir.psd(om[just_in])) == pytest.approx(1.0, abs=0.3)
    assert P[beyond].max() < 1e-4 * ir.psd(W_HI)
    # nothing above 30 m wavelength: windowed spectrum of a 2000 m record below 0.8 Omega_lo
    x = np.arange(0.0, 2000.0, 0.05)
    seg = 40_000                                          # 2000 m, resolution 0.00314 rad/m
    F = np.abs(np.fft.rfft(np.hanning(seg) * ir.sample(x, seed=5))) ** 2
    w = 2 * np.pi * np.fft.rfftfreq(seg, 0.05)
    assert F[(w > 0) & (w < 0.8 * W_LO)].sum() < 1e-6 * F.sum()


# --- CSV ---------------------------------------------------------------------------------------
def test_csv_round_trip(tmp_path):
    x = np.linspace(0.0, 50.0, 2001)
    eta = ir.sample(x)
    p = ir.save_csv(tmp_path / "sub" / "profile.csv", x, eta)
    text = p.read_text().splitlines()
    assert text[0] == "x_m,eta_mm"
    assert float(text[1].split(",")[1]) == pytest.approx(eta[0] * 1e3, rel=1e-15)
    x2, e2 = ir.load_csv(p)
    assert np.array_equal(x2, x)
    assert np.allclose(e2, eta, rtol=1e-15, atol=0)
    # other separators, comments and blank lines
    q = tmp_path / "ws.txt"
    q.write_text("# measured\nposition elevation\n\n0 1.5\n0.5; 2\n1.0,\t-1\n# end\n2 0\n")
    xq, eq = ir.load_csv(q)
    assert np.array_equal(xq, [0, 0.5, 1.0, 2.0]) and np.allclose(eq, [1.5e-3, 2e-3, -1e-3, 0])


@pytest.mark.parametrize("body, words", [
    ("x_m,eta_mm\n0,1\n1,abc\n2,3\n3,4\n", ["line 3", "not a number"]),
    ("x_m,eta_mm\n0,1\n1,2\n1,3\n3,4\n", ["line 4", "not greater", "increase"]),
    ("x_m,eta_mm\n0,1\n2,2\n1,3\n3,4\n", ["line 4", "not greater"]),
    ("x_m,eta_mm\n0,1\n1,2\n2,3\n", ["only 3 data points", "at least 4"]),
    ("x_m,eta_mm\n0,1\n1,nan\n2,3\n3,4\n", ["line 3", "NaN"]),
    ("x_m,eta_mm\n0,1\n1,2,5\n2,3\n3,4\n", ["line 3", "2 columns"]),
    ("0,1\n1,2\n2,3\n3,4\n", ["line 1", "header"]),
    ("", ["empty"]),
])
def test_csv_errors_are_one_line_and_name_file_and_line(tmp_path, body, words):
    p = tmp_path / "bad_profile.csv"
    p.write_text(body)
    with pytest.raises(ValueError) as exc:
        ir.load_csv(p)
    msg = str(exc.value)
    assert "\n" not in msg and "bad_profile.csv" in msg
    for w in words:
        assert w in msg


def test_csv_missing_file_and_save_checks(tmp_path):
    with pytest.raises(ValueError, match="nothere.csv"):
        ir.load_csv(tmp_path / "nothere.csv")
    with pytest.raises(ValueError, match="increasing"):
        ir.save_csv(tmp_path / "a.csv", [0, 2, 1, 3], [0, 0, 0, 0])
    with pytest.raises(ValueError, match="at least 4"):
        ir.save_csv(tmp_path / "a.csv", [0, 1, 2], [0, 0, 0])


# --- B-spline ----------------------------------------------------------------------------------
def test_bspline_eval_matches_casadi_bspline():
    rng = np.random.default_rng(0)
    kn = clamped_knots(0.0, 3.0, 15)
    n_coef = kn.size - 4
    assert n_coef == 15 + 3
    coef = rng.normal(size=n_coef)
    xs = np.concatenate([rng.uniform(0.0, 3.0, 400), np.linspace(0.0, 3.0, 16),
                         [-0.5, -1e-9, 3.0 + 1e-9, 4.0]])
    X, C = ca.MX.sym("x"), ca.MX.sym("c", n_coef)
    f = ca.Function("f", [X, C], [ca.bspline(X, C, [kn.tolist()], [3], 1, {})])
    ref = np.array(f.map(xs.size)(xs.reshape(1, -1), np.tile(coef[:, None], xs.size))).ravel()
    mine = ir.bspline_eval(kn, coef, xs)
    assert np.max(np.abs(mine - ref)) < 1e-12
    assert np.all(mine[-4:] == 0.0) and ref[-3] == 0.0     # zero outside [x0, x1], like CasADi
    assert ir.bspline_eval(kn, coef, 3.0) == pytest.approx(coef[-1], abs=1e-15)
    # partition of unity
    assert np.allclose(ir.bspline_eval(kn, np.ones(n_coef), xs[:-4]), 1.0, atol=1e-14)


def test_bspline_fit_smooth_function():
    kn = clamped_knots(0.0, 10.0, 100)                    # h = 0.1 m
    xs = np.linspace(0.0, 10.0, 2001)
    f = lambda x: np.sin(2 * np.pi * x / 3.0) + 0.3 * (x / 10.0) ** 3 - 0.2
    c = ir.bspline_coefficients(kn, xs, f(xs))
    xf = np.linspace(0.0, 10.0, 10_007)
    err = np.max(np.abs(ir.bspline_eval(kn, c, xf) - f(xf)))
    # O(h^4): (2 pi h / 3)^4 * 5/384 ~ 2.5e-6; the linear interpolation at x0 + h/3 adds ~1e-6
    assert err < 2e-5


def test_bspline_fit_short_sine_at_model_knot_spacing():
    """0.1 m wavelength at 0.02 m knots (5 knots per wavelength): amplitude kept within 1 %."""
    kn = clamped_knots(0.0, 20.0, 1000)
    xs = np.linspace(0.0, 20.0, 4001)                     # samples at h/4, as profile_for_model
    w, p0 = 2 * np.pi / 0.1, 0.3
    c = ir.bspline_coefficients(kn, xs, np.sin(w * xs + p0))
    xf = np.linspace(2.0, 18.0, 160_001)                  # 160 wavelengths, away from the ends
    s = ir.bspline_eval(kn, c, xf)
    amp = np.hypot(2 * np.mean(s * np.sin(w * xf + p0)), 2 * np.mean(s * np.cos(w * xf + p0)))
    assert amp == pytest.approx(0.9951, abs=0.002)        # theory: sinc^4(pi/5)/((2+cos(2pi/5))/3)
    assert abs(1 - amp) < 0.01
    assert np.max(np.abs(s - np.sin(w * xf + p0))) < 0.012   # incl. ~0.4 % aliased ripple


def test_profile_for_model_class5_reproduces_samples():
    kn = clamped_knots(0.0, 60.0, 3000)                   # knot spacing 0.02 m
    coef, xs, es = ir.profile_for_model(kn, seed=2)
    assert coef.size == 3003 and xs.size == 4 * 3000 + 1
    assert xs[0] == 0.0 and xs[-1] == 60.0 and np.allclose(np.diff(xs), 0.005)
    assert np.array_equal(es, ir.sample(xs, seed=2))
    rms = np.sqrt(np.mean(es**2))
    err = np.abs(ir.bspline_eval(kn, coef, xs) - es)
    assert err.max() < 1e-4 * rms                         # measured ~1e-5: 0.1 m content is tiny
    assert np.all(err[::4] < 1e-12 * rms + 1e-18)         # interpolates at the knots
    with pytest.raises(ValueError, match="knots"):
        ir.profile_for_model(np.r_[0, 0, 0, 0, 1, 3, 3, 3, 3])


def test_bspline_fit_partial_coverage_and_coarse_samples():
    kn = clamped_knots(0.0, 10.0, 500)                    # h = 0.02 m
    # samples cover only [2, 8]: zero outside, the profile inside
    xs = np.linspace(2.0, 8.0, 61)                        # 0.1 m spacing: coarser than the knots
    f = lambda x: 1e-3 * np.cos(2 * np.pi * x / 6.0)
    c = ir.bspline_coefficients(kn, xs, f(xs))
    # the step to 0 at the sample edges (0.5 mm here) rings: ~11 % of it next to the edge,
    # decaying by ~0.27 per knot interval
    ring = ir.bspline_eval(kn, c, np.linspace(1.9, 1.98, 801))   # the profile is 0 there
    assert 0.05 * 0.5e-3 < np.max(np.abs(ring)) < 0.15 * 0.5e-3
    out = np.r_[np.linspace(0.0, 1.8, 50), np.linspace(8.2, 10.0, 50)]
    assert np.max(np.abs(ir.bspline_eval(kn, c, out))) < 1e-8
    xin = np.linspace(2.2, 7.8, 999)
    lin = np.interp(xin, xs, f(xs))
    assert np.max(np.abs(ir.bspline_eval(kn, c, xin) - lin)) < 2e-3 * 1e-3
    with pytest.raises(ValueError, match="increasing"):
        ir.bspline_coefficients(kn, [0, 2, 1], [0, 0, 0])


def test_plot_profile_writes_png_and_pdf(tmp_path):
    x = np.linspace(0.0, 100.0, 2001)
    paths = figures.plot_profile(x, ir.sample(x), tmp_path / "fig7.class5", title="test")
    assert [p.name for p in paths] == ["fig7.class5.png", "fig7.class5.pdf"]
    assert all(p.stat().st_size > 1000 for p in paths)


@pytest.mark.parametrize("header, sx, se", [
    ("x_m,eta_mm", 1.0, 1e-3), ("x_mm,eta_mm", 1e-3, 1e-3), ("x_m,eta_m", 1.0, 1.0),
    ("x (m); eta (um)", 1.0, 1e-6), ("x[km]\teta[mm]", 1e3, 1e-3),
    ("position irregularity", 1.0, 1e-3),
])
def test_a_profile_header_unit_is_honoured(header, sx, se, tmp_path):
    p = tmp_path / "p.csv"
    sep = ";" if ";" in header else "\t" if "\t" in header else ","
    p.write_text(header + "\n" + "".join(f"{i}{sep}{0.05 * (i % 2)}\n" for i in range(1, 6)))
    x, eta = ir.load_csv(p)
    assert np.allclose(x, np.arange(1, 6) * sx) and np.allclose(eta, 0.05 * (np.arange(1, 6) % 2) * se)


def test_a_profile_rougher_than_any_track_is_refused_naming_the_likely_unit(tmp_path):
    p = tmp_path / "p.csv"
    p.write_text("x,eta\n" + "".join(f"{i},{2000.0 * (i % 2)}\n" for i in range(1, 6)))
    with pytest.raises(ir.FileInputError, match=r"up to 2000 mm, above 100 mm.*eta_um"):
        ir.load_csv(p)
    p.write_text("x,eta_um\n" + "".join(f"{i},{2000.0 * (i % 2)}\n" for i in range(1, 6)))
    assert np.max(ir.load_csv(p)[1]) == pytest.approx(2e-3)


@pytest.mark.parametrize("header, words", [("x_ft,eta_mm", ["x (position)", "'ft'"]),
                                           ("x_m,eta_in", ["eta (irregularity)", "'in'"])])
def test_a_non_metric_profile_header_unit_is_refused(header, words, tmp_path):
    p = tmp_path / "p.csv"
    p.write_text(header + "\n" + "".join(f"{i},0.1\n" for i in range(1, 6)))
    with pytest.raises(ir.FileInputError) as info:
        ir.load_csv(p)
    assert all(w in str(info.value) for w in words + ["line 1", "metric"]), str(info.value)
