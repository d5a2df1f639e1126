"""Post-processing (runtime/metrics.py) and response figures (runtime/plots_response.py).

Expected values are independent: IEC 61260 / ISO 266 band tables, closed forms (the RMS of a
sine, the variance of white noise in a band, asymptotes of W_k), ISO 2631-1 Table 3 W_k
factors, and hand-built synthetic signals and spectra.
"""
from __future__ import annotations

import ast
import csv
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fstdyn.runtime.core import metrics as M
from fstdyn.runtime.report import figures as PR

RUNTIME = Path(M.__file__).resolve().parent.parent


def bin_centred(f: float, n: int = 16384, fs_approx: float = 1024.0):
    """(t, fs): a grid of n samples on which frequency f falls exactly on an FFT bin."""
    k = round(f * n / fs_approx)
    fs = f * n / k
    return np.arange(n) / fs, fs


def sine_val(amplitude: float) -> float:
    return 20 * np.log10(amplitude / np.sqrt(2) / 1e-6)


# --------------------------------------------------------------------------- bands
IEC_NOMINAL = [1, 1.25, 1.6, 2, 2.5, 3.15, 4, 5, 6.3, 8, 10, 12.5, 16, 20, 25, 31.5, 40, 50, 63,
               80, 100, 125, 160, 200]


def test_band_centres_and_edges_follow_iec_61260():
    b = M.third_octave_bands()
    assert b.nominal.tolist() == IEC_NOMINAL
    assert np.allclose(b.centre, 10 ** (np.arange(24) / 10), rtol=1e-12)
    # exact centres stay within 3 % of the nominal labels
    assert np.all(np.abs(b.centre / b.nominal - 1) < 0.03)
    # IEC 61260 base-10 edges: 1 Hz band 0.891–1.122 Hz, 200 Hz band 177.8–223.9 Hz
    assert b.lower[0] == pytest.approx(0.8913, abs=1e-4)
    assert b.upper[0] == pytest.approx(1.1220, abs=1e-4)
    assert (b.lower[-1], b.upper[-1]) == (pytest.approx(177.83, abs=0.01),
                                          pytest.approx(223.87, abs=0.01))
    assert np.allclose(np.sqrt(b.lower * b.upper), b.centre, rtol=1e-12)
    assert np.allclose(b.upper / b.lower, 10 ** 0.1, rtol=1e-12)
    # tiling: each band starts exactly where the previous one ends
    assert np.array_equal(b.lower[1:], b.upper[:-1])
    # other ranges and labels across decades
    b2 = M.third_octave_bands(0.1, 1000)
    assert b2.nominal[0] == 0.1 and b2.nominal[-1] == 1000 and len(b2) == 41
    assert M.nominal_label(-3) == 0.5 and M.nominal_label(25) == 315
    with pytest.raises(ValueError):
        M.third_octave_bands(10, 5)


# --------------------------------------------------------------------------- band levels
@pytest.mark.parametrize("n_band", [0, 9, 11, 17])        # 1, 8, 12.5, 50 Hz
def test_sine_at_band_centre_gives_its_val(n_band):
    b = M.third_octave_bands()
    f, A = 10 ** (n_band / 10), 0.37
    t, fs = bin_centred(f)
    L = M.val_db(M.band_rms(A * np.sin(2 * np.pi * f * t + 0.3) + 0.05, fs, b))
    assert L[n_band] == pytest.approx(sine_val(A), abs=0.05)
    others = np.delete(L, n_band)
    assert np.all(others < L[n_band] - 100)                 # bin-centred: no leakage


def test_sine_off_bin_leaks_little():
    """A 10 Hz sine over 100.5 periods (worst-case leakage of a rectangular window)."""
    fs, A = 1000.0, 0.2
    t = np.arange(10050) / fs
    L = M.val_db(M.band_rms(A * np.sin(2 * np.pi * 10 * t), fs))
    assert L[10] == pytest.approx(sine_val(A), abs=0.1)
    assert np.all(np.delete(L, 10) < L[10] - 20)


def test_two_sines_land_in_their_bands():
    f1, f2 = 10 ** 0.7, 10 ** 1.6                           # 5 Hz and 40 Hz bands
    t, fs = bin_centred(f1, n=32768)
    k2 = round(f2 * len(t) / fs)
    f2 = k2 * fs / len(t)                                   # nearest bin, still in the 40 Hz band
    x = 2.0 * np.sin(2 * np.pi * f1 * t) + 0.1 * np.cos(2 * np.pi * f2 * t)
    nom, L = M.spectrum_levels(x, fs)
    assert L[7] == pytest.approx(sine_val(2.0), abs=0.05)
    assert L[16] == pytest.approx(sine_val(0.1), abs=0.05)
    assert np.all(np.delete(L, [7, 16]) < L[16] - 100)
    nom, F = M.spectrum_levels(1e3 * x, fs, kind="force")   # force: band RMS in N
    assert F[7] == pytest.approx(2e3 / np.sqrt(2), rel=1e-9)
    assert nom[16] == 40


def test_parseval_bands_covering_all_bins_sum_to_variance():
    rng = np.random.default_rng(1)
    fs, n = 1000.0, 10000                                    # bins 0.1 … 500 Hz
    x = 3.0 + rng.standard_normal(n)
    b = M.third_octave_bands(0.1, 500)
    assert b.lower[0] < fs / n and b.upper[-1] > fs / 2
    assert np.sum(M.band_rms(x, fs, b) ** 2) == pytest.approx(np.var(x), rel=1e-10)


@settings(max_examples=25, deadline=None)
@given(n=st.integers(16, 600), seed=st.integers(0, 2 ** 16))
def test_one_sided_power_is_parseval_for_odd_and_even_lengths(n, seed):
    x = np.random.default_rng(seed).standard_normal(n)
    f, P = M.one_sided_power(x, 100.0, detrend=None)
    assert len(f) == n // 2 + 1
    assert P.sum() == pytest.approx(np.mean(x ** 2), rel=1e-9)


def test_white_noise_band_energy_matches_its_share_of_the_variance():
    rng = np.random.default_rng(7)
    fs, n, sigma = 1000.0, 2 ** 16, 0.5
    x = sigma * rng.standard_normal(n)
    b = M.third_octave_bands()
    ms = M.band_rms(x, fs, b) ** 2
    # flat one-sided PSD sigma²/(fs/2): the bands hold sigma² (223.87 − 0.891)/500
    expected_total = sigma ** 2 * (b.upper[-1] - b.lower[0]) / (fs / 2)
    assert ms.sum() == pytest.approx(expected_total, rel=0.03)   # ~14,600 bins: 1 sigma ~ 0.8 %
    wide = b.centre >= 19                    # >= 300 bins per band: 1 sigma <= 6 % (measured <= 7.5 %)
    per_band = sigma ** 2 * (b.upper - b.lower) / (fs / 2)
    assert np.all(np.abs(ms[wide] / per_band[wide] - 1) < 0.25)


def test_mean_is_removed_and_never_reaches_a_band():
    rng = np.random.default_rng(3)
    fs = 500.0
    x = rng.standard_normal(3000)
    f, P = M.one_sided_power(x + 78.4e3, fs)
    assert f[0] == 0 and P[0] < 1e-20                          # rounding of the mean only
    f, P0 = M.one_sided_power(x + 78.4e3, fs, detrend=None)
    assert P0[0] == pytest.approx(np.mean(x + 78.4e3) ** 2, rel=1e-12)
    b = M.third_octave_bands(0.16, 200)                 # first band holds the first bin, df = 1/6 Hz
    assert M.band_bin_counts(3000, fs, b)[0] == 1
    assert np.allclose(M.band_rms(x + 78.4e3, fs, b), M.band_rms(x, fs, b), rtol=1e-6)
    # a linear drift leaks into the low bands unless removed
    drift = 1e3 * np.arange(3000) / fs
    assert M.band_rms(x + drift, fs, b)[0] > 100 * M.band_rms(x, fs, b)[0]
    assert M.band_rms(x + drift, fs, b, detrend="linear")[0] < 2 * M.band_rms(x, fs, b)[0]


def test_band_bin_counts_expose_short_records():
    counts = M.band_bin_counts(int(4.5 * 2000), 2000.0)      # df = 0.222 Hz
    assert counts[0] == 1                                      # 1 Hz band is 0.23 Hz wide
    assert counts[-1] == int(np.floor(223.87 / (1 / 4.5))) - int(np.ceil(177.83 / (1 / 4.5))) + 1


def test_val_db_reference():
    assert M.val_db(1e-6) == 0.0
    assert M.val_db(1.0) == pytest.approx(120.0)
    assert M.val_db(0.0) == -np.inf


# --------------------------------------------------------------------------- W_k, VLz
# ISO 2631-1:1997 Table 3, W_k factors at the nominal band frequencies
ISO_WK = {1: 0.482, 2: 0.531, 4: 0.967, 6.3: 1.054, 8: 1.036, 10: 0.988, 16: 0.768,
          31.5: 0.405, 63: 0.186, 100: 0.0887}


@pytest.mark.parametrize("f, w", sorted(ISO_WK.items()))
def test_wk_matches_iso_2631_table(f, w):
    assert M.wk_weighting(f) == pytest.approx(w, rel=0.02)


def test_wk_asymptotes():
    # f << f1: Butterworth high pass (f/f1)² times the upward step's (f5/f6)²
    f = 0.01
    assert M.wk_weighting(f) == pytest.approx((f / 0.4) ** 2 * (2.37 / 3.35) ** 2, rel=1e-3)
    # f >> f2: low pass (f2/f)² times the a–v transition f4²/(f3 f); the upward step -> 1
    f = 2e4
    assert M.wk_weighting(f) == pytest.approx((100 / f) ** 2 * 12.5 ** 2 / (12.5 * f), rel=0.01)
    assert M.wk_weighting(0.0) == 0.0
    assert M.wk_weighting(np.array([0.0, 1.0])).shape == (2,)


@pytest.mark.parametrize("f", [10.0, 10 ** 0.6])
def test_vlz_of_a_sine(f):
    t, fs = bin_centred(f, n=32768, fs_approx=2048.0)
    a = np.sqrt(2) * np.sin(2 * np.pi * f * t)              # 1 m/s² rms
    r = M.vlz(a, fs)
    assert r.a_w_rms == pytest.approx(M.wk_weighting(f), rel=1e-9)
    assert r.overall_db == pytest.approx(20 * np.log10(M.wk_weighting(f) / 1e-6), abs=1e-6)
    if f == 10.0:     # against the table, independently of our formula
        assert r.overall_db == pytest.approx(20 * np.log10(0.988 / 1e-6), abs=0.05)
    j = int(round(10 * np.log10(f)))
    assert r.band_db[j] == pytest.approx(r.overall_db, abs=1e-6)
    json.dumps(r.to_dict(), allow_nan=False)


def test_vlz_weights_low_frequencies_down():
    t, fs = bin_centred(1.0, n=32768, fs_approx=2048.0)
    a = np.sqrt(2) * np.sin(2 * np.pi * 1.0 * t)
    assert M.vlz(a, fs).overall_db == pytest.approx(120 + 20 * np.log10(0.482), abs=0.2)


# --------------------------------------------------------------------------- window, maxima
def test_analysis_window_from_wheel_positions():
    v, dt, train = 80 / 3.6, 1e-3, 86.6
    t = np.arange(0, 13, dt)
    x0 = 100.0123                                            # no sample lands on an edge
    x_first = x0 + v * t
    w = M.analysis_window(t, x_first, x_first - train, 126.0, 132.0, 6.0)
    t0, t1 = (120.0 - x0) / v, (138.0 + train - x0) / v
    assert t0 <= w.t_start < t0 + dt and t1 <= w.t_end < t1 + dt
    assert w.stop - w.start == len(t[w.slice]) and t[w.slice][-1] == w.t_end
    assert x_first[w.start] >= 120 > x_first[w.start - 1]
    # the same run in the other direction
    xr = 300.0123 - v * t
    wr = M.analysis_window(t, xr, xr + train, 132.0, 126.0, 6.0)
    t0r, t1r = (300.0123 - 138.0) / v, (300.0123 - 120.0 + train) / v
    assert t0r <= wr.t_start < t0r + dt and t1r <= wr.t_end < t1r + dt
    with pytest.raises(ValueError, match="does not cover"):
        M.analysis_window(t[:3000], x_first[:3000], x_first[:3000] - train, 126, 132, 6)


def test_max_abs():
    assert M.max_abs([1.0, -3.5, 2.0]) == 3.5
    assert M.max_abs(np.array([[1, -2], [0.5, 4]]), axis=1).tolist() == [2, 4]


def synthetic_wheel_forces(fs=2000.0, P0=78.4e3):
    """Wheel A: P0 + 15 kN sin(2π 1.5 t); wheel B: P0 + 5 kN sin(2π 3 t) with a 50 kN,
    0.5 ms Gaussian dip at t = 1 s (where the sine is zero)."""
    t = np.arange(int(3 * fs)) / fs
    A = P0 + 15e3 * np.sin(2 * np.pi * 1.5 * t)
    B = P0 + 5e3 * np.sin(2 * np.pi * 3 * t) - 50e3 * np.exp(-0.5 * ((t - 1.0) / 0.5e-3) ** 2)
    return t, np.vstack([A, B]), P0


def test_wheel_load_reduction_and_its_low_pass():
    t, P, P0 = synthetic_wheel_forces()
    assert M.wheel_load_reduction(P, P0) == pytest.approx(50 / 78.4, rel=1e-9)
    # a 20 Hz low pass flattens the 1 ms dip; wheel A's 1.5 Hz swing remains and wins
    filtered = M.wheel_load_reduction(P, P0, cutoff_hz=20.0, fs=2000.0)
    assert filtered == pytest.approx(15 / 78.4, rel=0.005)
    per_wheel = M.wheel_load_reduction_history(P, P0, 20.0, 2000.0).max(axis=1)
    assert per_wheel[1] < 0.1
    # per-wheel static loads, time on axis 0
    assert M.wheel_load_reduction(P.T, np.array([P0, 2 * P0]), axis=0) == pytest.approx(
        max(15 / 78.4, (P0 + 50e3) / (2 * P0)), rel=1e-9)
    with pytest.raises(ValueError):
        M.wheel_load_reduction(P, P0, cutoff_hz=20.0)


def test_fft_lowpass_keeps_smooth_records_including_their_ends():
    fs = 2000.0
    t = np.arange(int(3.3 * fs)) / fs                        # not a whole number of periods
    x = 78e3 + 15e3 * np.sin(2 * np.pi * 3 * t + 0.7) + 3e3 * t
    y = M.fft_lowpass(x, fs, 50.0)
    assert np.max(np.abs(y - x)) < 20.0                      # N, on a 15 kN swing
    assert np.allclose(M.fft_lowpass(np.full(100, 2.5), fs, 10.0), 2.5)


def test_lowpass_decimate_keeps_50_hz_and_removes_900_and_1300_hz():
    fs, fs_out = 10000.0, 2000.0
    t = np.arange(int(2.0137 * fs)) / fs
    keep = np.sin(2 * np.pi * 50 * t + 0.2)
    x = keep + 0.5 * np.sin(2 * np.pi * 900 * t) + 0.5 * np.sin(2 * np.pi * 1300 * t)
    y = M.lowpass_decimate(x, fs, fs_out)
    assert len(y) == len(t[::5])
    err = y - keep[::5]
    assert np.max(np.abs(err[40:-40])) < 0.02                 # away from the record ends
    assert np.sqrt(np.mean(err ** 2)) < 0.01
    hi = M.third_octave_bands(630, 1000)                       # 1300 Hz would alias to 700 Hz
    assert np.all(M.band_rms(y, fs_out, hi) < 0.01)
    naive = M.band_rms(x[::5], fs_out, hi)                     # without the anti-alias filter
    assert naive[[0, 2]] == pytest.approx([0.5 / np.sqrt(2)] * 2, rel=0.05)
    assert M.band_rms(y, fs_out, M.third_octave_bands(50, 50))[0] == pytest.approx(
        1 / np.sqrt(2), rel=0.01)
    with pytest.raises(ValueError):
        M.lowpass_decimate(x, fs, 3000.0)


# --------------------------------------------------------------------------- comparisons
def synthetic_spectra():
    """Reference peaking at 10 Hz (90 dB), case peaking at 8 Hz (86 dB), 4 dB per band."""
    b = M.third_octave_bands()
    ref = 90.0 - 4.0 * np.abs(b.n - 10)
    case = 86.0 - 4.0 * np.abs(b.n - 9)
    return b.nominal, ref, case


def test_compare_val_same_band_and_peak_band_readings():
    nom, ref, case = synthetic_spectra()
    r = M.compare_bands((nom, ref), (nom, case), "val")
    same = {row["band_hz"]: row["change"] for row in r["same_band"]}
    assert same == {8.0: 0.0, 10.0: -8.0, 12.5: -8.0}
    assert r["peak_band"] == {"ref_band_hz": 10.0, "case_band_hz": 8.0, "ref": 90.0,
                              "case": 86.0, "change": -4.0}
    assert r["unit"] == "dB" and len(r["per_band"]["change"]) == 24
    json.dumps(r, allow_nan=False)


def test_compare_force_in_percent():
    nom = M.third_octave_bands().nominal
    F_ref = np.full(24, 1000.0)
    F_case = np.full(24, 800.0)
    F_ref[10], F_ref[9] = 2000.0, 1000.0                      # 10 Hz peak
    F_case[9], F_case[10] = 900.0, 600.0                      # peak moves to 8 Hz
    r = M.compare_bands((nom, F_ref), dict(zip(nom, F_case)), "force")
    same = {row["band_hz"]: row["change"] for row in r["same_band"]}
    assert same == pytest.approx({8.0: -10.0, 10.0: -70.0, 12.5: -20.0})
    assert r["peak_band"]["change"] == pytest.approx(-55.0)
    assert (r["peak_band"]["ref_band_hz"], r["peak_band"]["case_band_hz"]) == (10.0, 8.0)
    F_ref[3] = 0.0                          # a band without force counts as FORCE_FLOOR_N
    r0 = M.compare_bands((nom, F_ref), (nom, F_case), "force")
    assert r0["per_band"]["change"][3] == pytest.approx(100 * (800.0 / M.FORCE_FLOOR_N - 1))
    F_ref[3] = np.nan                                           # a missing band stays missing
    r0 = M.compare_bands((nom, F_ref), (nom, F_case), "force")
    assert r0["per_band"]["change"][3] is None
    json.dumps(r0, allow_nan=False)
    with pytest.raises(ValueError):
        M.compare_bands((nom, F_ref), (nom, F_case), "dB")


def test_resonance_band_is_peak_within_5_to_20_hz():
    nom, ref, case = synthetic_spectra()
    assert M.resonance_band((nom, ref)) == 10.0
    assert M.resonance_band((nom, case)) == 8.0
    spiky = ref.copy()
    spiky[3] = 200.0                                            # 2 Hz: outside the range
    spiky[14] = 150.0                                           # 25 Hz: outside too
    assert M.resonance_band((nom, spiky)) == 10.0
    assert M.resonance_band((nom, spiky), 1, 30) == 2.0


def test_safety_checks():
    rows = M.safety_checks(3.0, 4.2, 0.57)
    assert [r["ok"] for r in rows] == [True, False, True]
    assert [(r["limit"], r["unit"]) for r in rows] == [(3.0, "mm"), (4.0, "mm"), (0.65, "-")]
    assert M.safety_checks(2.9, 3.6, 0.65)[2]["ok"] is False    # "less than 0.65"
    assert M.safety_checks(float("nan"), 1.0, 0.1)[0]["ok"] is False
    json.dumps(M.safety_checks(2.9, 3.6, 0.57), allow_nan=False)


def test_runtime_metrics_do_not_import_sympy_or_the_generator():
    for name in ("core/metrics.py", "report/figures.py"):
        tree = ast.parse((RUNTIME / name).read_text())
        mods = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        mods |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        assert not any(m.split(".")[0] in ("sympy", "scipy", "casadi") or "generator" in m
                       for m in mods), (name, mods)


# --------------------------------------------------------------------------- plots
def _is_png_and_pdf(paths):
    png, pdf = paths[:2]
    return png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and pdf.read_bytes()[:5] == b"%PDF-"


@pytest.mark.slow                 # tests/test_figures.py renders these figures in the fast tier
def test_plots_write_png_and_pdf(tmp_path):
    fs = 500.0
    t = np.arange(1000) / fs
    disp = {f"case {i}": (t, 1e-3 * i * np.sin(2 * np.pi * 2 * t)) for i in (1, 3, 4)}
    acc = {name: (tt, 1e3 * y) for name, (tt, y) in disp.items()}
    val = {name: M.spectrum_levels(a, fs) for name, (_, a) in acc.items()}
    force = {name: M.spectrum_levels(1e6 * y, fs, kind="force") for name, (_, y) in disp.items()}
    nom, ref, case = synthetic_spectra()
    cmp_ = M.compare_bands((nom, ref), (nom, case), "val")
    written = [
        PR.plot_time_histories(disp, "Fig. 12 — slab", tmp_path / "fig12", "slab_displacement",
                               limit=3e-3),
        PR.plot_band_spectra(force, "supporting force", tmp_path / "sub" / "force",
                             "force_band"),
        PR.plot_time_and_spectrum(acc, val, "Fig. 13", tmp_path / "fig13"),
        PR.plot_panels([{"kind": "time", "cases": disp, "quantity": "rail_displacement",
                         "subtitle": "rail"},
                        {"kind": "time", "cases": disp, "quantity": "slab_displacement",
                         "subtitle": "slab"}], "Fig. 8", tmp_path / "fig8"),
        PR.plot_band_changes({"case 4 vs 1": cmp_, "other": (nom, case - ref + 1)},
                             "ΔVAL", tmp_path / "dval", bands=[6.3, 8, 10, 12.5, 16]),
    ]
    for paths in written:       # the band values beside a figure with band spectra
        assert [p.suffix for p in paths][:2] == [".png", ".pdf"] and _is_png_and_pdf(paths)
        assert [p.suffix for p in paths][2:] in ([], [".csv"])
    with open(written[1][2]) as f:                 # linear band forces, in N
        rows = list(csv.DictReader(f))
    assert {r["unit"] for r in rows} == {"N"} and len(rows) == 3 * len(force["case 1"][0])
    with pytest.raises(ValueError):
        PR.plot_time_histories(disp, "x", tmp_path / "bad", quantity="speed")
