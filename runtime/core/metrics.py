"""Post-processing of simulated time histories: 1/3-octave levels, VLz, maxima, comparisons.

Everything here is pure NumPy and works on samples on a uniform time grid in SI units
(m, N, m/s², s, Hz). Arrays of several signals (wheels, output points) carry time on the axis
given by ``axis`` (default: the last one).

Spectral conventions (one place, used by every function below):

- **Spectrum of the window.** The analysed record is the whole array passed in (cut it first
  with :func:`analysis_window`); its mean is removed (``detrend="mean"``, or ``"linear"`` /
  ``None``) and it is transformed with a plain FFT, i.e. a rectangular window, no zero padding,
  no averaging. The one-sided power of bin k is ``P_k = c_k |X_k|² / N²`` with ``c_k = 2``
  except for the DC bin and (N even) the Nyquist bin, where ``c_k = 1``; then ``sum(P_k)`` is the
  mean square of the (detrended) record exactly (Parseval). The resolution is ``df = fs / N``
  = 1 / record length: the 1 Hz band (0.89–1.12 Hz) holds a single bin of a 4.5 s record, see
  :func:`band_bin_counts`.
- **Ideal (brick-wall) band filter.** The mean square in a band is the sum of ``P_k`` over the
  bins with ``lower <= f_k < upper``; adjacent bands share their edges, so the bands tile the
  frequency axis and every bin is counted at most once. A sine that is not bin-centred leaks into
  neighbouring bins (rectangular window), so a little of its energy may land in the adjacent
  band; with a few periods per band width this is below 0.1 dB.
- **Zero-phase low pass.** :func:`fft_lowpass` extends the record at both ends by its point
  reflection (continuous value and slope), zeroes every bin above the cut-off and transforms
  back: an ideal, zero-phase response. Like any brick wall it rings (Gibbs) at about the
  cut-off frequency around sharp features; keep record ends out of the analysis window.

Levels: ``VAL = 20 log10(a_rms / 1e-6 m/s²)`` per band (:func:`val_db`); the Z-weighted level
``VLz = 20 log10(a_w,rms / 1e-6 m/s²)`` with the ISO 2631-1 weighting W_k (:func:`wk_weighting`).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Mapping, Sequence

import numpy as np

A_REF = 1e-6  # m/s², reference acceleration of VAL and VLz

#: ISO 266 / IEC 61260 R10 series of nominal (preferred) band labels within one decade.
R10 = (1.0, 1.25, 1.6, 2.0, 2.5, 3.15, 4.0, 5.0, 6.3, 8.0)

#: The bands at which case changes are reported, Hz (nominal), and the resonance range, Hz.
REPORT_BANDS = (8.0, 10.0, 12.5)
RESONANCE_RANGE = (5.0, 20.0)
#: Band RMS forces (N) below this count as this in a force change: a band without force (a
#: zero from a short record or a pinned support) would make the ratio 0 or infinite and its
#: log undefined. 1 mN is far below any band of a vehicle-induced force (see docs/model.md,
#: "Changes and their statistics"), so it moves only bands without force.
FORCE_FLOOR_N = 1e-3


# --------------------------------------------------------------------------- bands
@dataclass(frozen=True)
class Bands:
    """Base-10 one-third-octave bands (IEC 61260): band number n, centre 10^(n/10) Hz,
    edges 10^((n ± 1/2)/10) Hz, and the nominal label (ISO 266 R10, e.g. 12.5 for 12.589 Hz)."""
    n: np.ndarray
    nominal: np.ndarray
    centre: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def __len__(self) -> int:
        return len(self.n)

    @property
    def edges(self) -> np.ndarray:
        """The len+1 band edges in Hz (lower edges, then the last upper edge)."""
        return np.append(self.lower, self.upper[-1])

    def index(self, nominal_hz: float) -> int:
        """Position of the band whose nominal label is `nominal_hz` (ValueError if none)."""
        return band_position(self.nominal, nominal_hz)

    def to_dict(self) -> dict:
        return {k: np.asarray(v).tolist() for k, v in asdict(self).items()}


def nominal_label(n: int) -> float:
    """Nominal (preferred) label of base-10 band number n: R10[n mod 10] · 10^(n div 10)."""
    n = int(n)
    return float(f"{R10[n % 10] * 10.0 ** (n // 10):.4g}")


def third_octave_bands(f_lo: float = 1.0, f_hi: float = 200.0) -> Bands:
    """The 1/3-octave bands whose centres run from `f_lo` to `f_hi` (Hz, nominal or exact).

    Band numbers n = round(10 log10 f); default 1–200 Hz is n = 0…23 (24 bands, centres
    1.000 … 199.5 Hz, edges 0.891 … 223.9 Hz).
    """
    f_lo, f_hi = float(f_lo), float(f_hi)
    if not (f_lo > 0 and f_hi >= f_lo and np.isfinite(f_hi)):
        raise ValueError(f"third_octave_bands: need 0 < f_lo <= f_hi, got {f_lo}, {f_hi}")
    n0, n1 = int(round(10 * np.log10(f_lo))), int(round(10 * np.log10(f_hi)))
    n = np.arange(n0, n1 + 1)
    edges = 10.0 ** ((np.arange(n0, n1 + 2) - 0.5) / 10.0)   # shared edges: exact tiling
    return Bands(n=n, nominal=np.array([nominal_label(k) for k in n]),
                 centre=10.0 ** (n / 10.0), lower=edges[:-1], upper=edges[1:])


def band_position(nominal: np.ndarray, f: float) -> int:
    hit = np.flatnonzero(np.isclose(np.asarray(nominal, float), float(f), rtol=1e-3, atol=0))
    if hit.size != 1:
        raise ValueError(f"no 1/3-octave band labelled {f:g} Hz among {list(np.asarray(nominal))}")
    return int(hit[0])


# --------------------------------------------------------------------------- spectra
def _time_last(x, axis: int) -> np.ndarray:
    return np.moveaxis(np.asarray(x, dtype=float), axis, -1)


def _detrend(x: np.ndarray, detrend: str | None) -> np.ndarray:
    if detrend is None:
        return x
    if detrend == "mean":
        return x - x.mean(axis=-1, keepdims=True)
    if detrend == "linear":
        t = np.arange(x.shape[-1], dtype=float)
        t -= t.mean()
        slope = (x * t).sum(axis=-1, keepdims=True) / (t @ t)
        return x - x.mean(axis=-1, keepdims=True) - slope * t
    raise ValueError(f"detrend must be 'mean', 'linear' or None, got {detrend!r}")


def one_sided_power(signal, fs: float, axis: int = -1, detrend: str | None = "mean"):
    """(f, P): bin frequencies (Hz) and one-sided power per bin (signal unit²) of the window.

    sum(P) over the last axis equals the mean square of the detrended record (Parseval).
    """
    x = _detrend(_time_last(signal, axis), detrend)
    N = x.shape[-1]
    if N < 2:
        raise ValueError("need at least 2 samples")
    X = np.fft.rfft(x, axis=-1)
    P = (X.real ** 2 + X.imag ** 2) / float(N) ** 2
    P[..., 1:] *= 2.0
    if N % 2 == 0:
        P[..., -1] /= 2.0            # the Nyquist bin has no mirror
    return np.fft.rfftfreq(N, 1.0 / fs), P


def _band_sum(f: np.ndarray, P: np.ndarray, bands: Bands) -> np.ndarray:
    """Sum of P over the bins in each band, lower <= f < upper; shape (..., n_bands)."""
    which = np.searchsorted(bands.edges, f, side="right") - 1
    out = np.zeros(P.shape[:-1] + (len(bands),))
    for j in range(len(bands)):
        m = which == j
        if m.any():
            out[..., j] = P[..., m].sum(axis=-1)
    return out


def band_bin_counts(n_samples: int, fs: float, bands: Bands | None = None) -> np.ndarray:
    """How many FFT bins of an `n_samples` record fall in each band (0 means the band is empty:
    the record is too short for it)."""
    bands = third_octave_bands() if bands is None else bands
    f = np.fft.rfftfreq(int(n_samples), 1.0 / fs)
    return _band_sum(f, np.ones_like(f), bands).astype(int)


def band_rms(signal, fs: float, bands: Bands | None = None, axis: int = -1,
             detrend: str | None = "mean") -> np.ndarray:
    """RMS of `signal` in each 1/3-octave band (signal unit; shape (..., n_bands)).

    Ideal brick-wall bands on the FFT of the whole record (module docstring): the band mean
    squares add up to the record's mean square restricted to the bands' frequency range.
    """
    bands = third_octave_bands() if bands is None else bands
    f, P = one_sided_power(signal, fs, axis, detrend)
    return np.sqrt(_band_sum(f, P, bands))


def val_db(a_rms, ref: float = A_REF):
    """Vibration acceleration level 20 log10(a_rms / ref) in dB, ref = 1e-6 m/s² (0 → -inf)."""
    with np.errstate(divide="ignore"):
        out = 20.0 * np.log10(np.asarray(a_rms, dtype=float) / ref)
    return float(out) if out.ndim == 0 else out


def spectrum_levels(signal, fs: float, kind: str = "acceleration", bands: Bands | None = None,
                    axis: int = -1):
    """(nominal centres in Hz, levels) of one record: ``kind="acceleration"`` gives VAL in dB
    (signal in m/s²), ``kind="force"`` the band RMS in N (signal in N; the supporting-force
    1/3-octave spectrum)."""
    bands = third_octave_bands() if bands is None else bands
    rms = band_rms(signal, fs, bands, axis=axis)
    if kind == "acceleration":
        return bands.nominal.copy(), val_db(rms)
    if kind == "force":
        return bands.nominal.copy(), rms
    raise ValueError(f"kind must be 'acceleration' or 'force', got {kind!r}")


# --------------------------------------------------------------------------- ISO 2631-1 W_k
#: ISO 2631-1 Annex A (Table A.1) parameters of W_k, Hz and -.
WK_PARAMS = dict(f1=0.4, f2=100.0, Q1=1 / np.sqrt(2), Q2=1 / np.sqrt(2), f3=12.5, f4=12.5,
                 Q4=0.63, f5=2.37, Q5=0.91, f6=3.35, Q6=0.91)


def wk_weighting(f) -> np.ndarray:
    """|W_k(f)| of ISO 2631-1 (vertical, z): the Annex A analytic filter H_h·H_l·H_t·H_s,

    H_h = 1 / (1 + √2 ω1/p + (ω1/p)²)            band-limiting high pass, f1 = 0.4 Hz
    H_l = 1 / (1 + √2 p/ω2 + (p/ω2)²)            band-limiting low pass, f2 = 100 Hz
    H_t = (1 + p/ω3) / (1 + p/(Q4 ω4) + (p/ω4)²)  a–v transition, f3 = f4 = 12.5 Hz, Q4 = 0.63
    H_s = (1 + p/(Q5 ω5) + (p/ω5)²) / (1 + p/(Q6 ω6) + (p/ω6)²) · (ω5/ω6)²
                                                  upward step, f5 = 2.37, f6 = 3.35 Hz, Q = 0.91
    with p = j 2π f. ISO 2631-1 Table 3 lists its values at the nominal band frequencies
    (e.g. 0.482 at 1 Hz, 1.036 at 8 Hz, 0.768 at 16 Hz). |W_k(0)| = 0.
    """
    c = WK_PARAMS
    f = np.asarray(f, dtype=float)
    out = np.zeros(f.shape)
    nz = f != 0
    p = 2j * np.pi * f[nz]
    w1, w2, w3, w4, w5, w6 = (2 * np.pi * c[k] for k in ("f1", "f2", "f3", "f4", "f5", "f6"))
    Hh = 1 / (1 + w1 / (c["Q1"] * p) + (w1 / p) ** 2)
    Hl = 1 / (1 + p / (c["Q2"] * w2) + (p / w2) ** 2)
    Ht = (1 + p / w3) / (1 + p / (c["Q4"] * w4) + (p / w4) ** 2)
    Hs = (1 + p / (c["Q5"] * w5) + (p / w5) ** 2) / (1 + p / (c["Q6"] * w6) + (p / w6) ** 2) \
        * (w5 / w6) ** 2
    out[nz] = np.abs(Hh * Hl * Ht * Hs)
    return out if out.ndim else float(out)


@dataclass
class VLz:
    """Z-weighted vibration level: overall and per band (dB re 1e-6 m/s²)."""
    overall_db: float
    a_w_rms: float                 # m/s², W_k-weighted RMS of the whole record
    nominal_hz: list
    band_db: list                  # W_k-weighted VAL per band

    def to_dict(self) -> dict:
        return jsonable(asdict(self))


def vlz(acc, fs: float, bands: Bands | None = None, detrend: str | None = "mean") -> VLz:
    """VLz = 20 log10(a_w,rms / 1e-6 m/s²) of a 1-D acceleration record (m/s²).

    |W_k(f)| (:func:`wk_weighting`) multiplies the FFT of the record (a zero-phase weighting);
    the overall a_w,rms sums all bins up to Nyquist (W_k itself band-limits to ~0.4–100 Hz),
    the per-band values sum the weighted bins of each 1/3-octave band.
    """
    bands = third_octave_bands() if bands is None else bands
    x = np.asarray(acc, dtype=float)
    if x.ndim != 1:
        raise ValueError("vlz takes one 1-D acceleration record")
    f, P = one_sided_power(x, fs, detrend=detrend)
    Pw = P * wk_weighting(f) ** 2
    aw = float(np.sqrt(Pw.sum()))
    return VLz(overall_db=val_db(aw), a_w_rms=aw, nominal_hz=bands.nominal.tolist(),
               band_db=np.atleast_1d(val_db(np.sqrt(_band_sum(f, Pw, bands)))).tolist())


# --------------------------------------------------------------------------- filtering
def fft_lowpass(signal, fs: float, cutoff_hz: float, axis: int = -1) -> np.ndarray:
    """Zero-phase ideal low pass (signal unit; same shape as `signal`): keep the FFT bins with
    f <= cutoff_hz of the record extended at both ends by its point reflection, drop the rest.

    The point (odd) reflection about each end sample, 2 x[0] − x[k] before and 2 x[-1] − x[-k]
    after, continues the record with continuous value and slope, so a smooth record keeps its
    ends (an even mirror would leave a kink there and a wrap-around jump would be worse still);
    the residual jump where the 3N-sample extension wraps lies N samples away from the data.
    A brick-wall response still rings (Gibbs, at about the cut-off frequency, decaying like
    1/distance) around sharp features and near ends where there is content close to the
    cut-off.
    """
    if not cutoff_hz > 0:
        raise ValueError(f"cutoff_hz must be > 0, got {cutoff_hz}")
    x = _time_last(signal, axis)
    N = x.shape[-1]
    if N < 2:
        return np.moveaxis(x.copy(), -1, axis)
    left = 2.0 * x[..., :1] - x[..., N - 1:0:-1]
    right = 2.0 * x[..., -1:] - x[..., -2::-1]
    ext = np.concatenate([left, x, right], axis=-1)
    M = ext.shape[-1]
    X = np.fft.rfft(ext, axis=-1)
    X[..., np.fft.rfftfreq(M, 1.0 / fs) > cutoff_hz] = 0.0
    y = np.fft.irfft(X, n=M, axis=-1)[..., N - 1:2 * N - 1]
    return np.moveaxis(y, -1, axis)


def lowpass_decimate(signal, fs: float, fs_out: float, cutoff_hz: float | None = None,
                     axis: int = -1) -> np.ndarray:
    """Anti-alias with :func:`fft_lowpass` (default cut-off 0.4 · fs_out), then keep every
    q-th sample, q = fs / fs_out (must be an integer). Sample i of the result is sample q·i of
    the input, so its time grid is ``t[::q]``."""
    q = fs / fs_out
    if not (fs_out > 0 and q >= 1 and abs(q - round(q)) <= 1e-9 * q):
        raise ValueError(f"fs / fs_out must be an integer >= 1, got {fs} / {fs_out}")
    q = int(round(q))
    cutoff = 0.4 * fs_out if cutoff_hz is None else cutoff_hz
    y = fft_lowpass(signal, fs, cutoff, axis=axis) if cutoff < fs / 2 else np.asarray(signal, float)
    return np.take(y, np.arange(0, y.shape[axis], q), axis=axis)


# --------------------------------------------------------------------------- window, maxima
@dataclass
class Window:
    """Sample range [start, stop) of the analysis window and its times (s)."""
    start: int
    stop: int
    t_start: float
    t_end: float

    @property
    def slice(self) -> slice:
        return slice(self.start, self.stop)

    def to_dict(self) -> dict:
        return asdict(self)


def analysis_window(t, x_first_wheel, x_last_wheel, slab_start: float, slab_end: float,
                    slab_length: float) -> Window:
    """From the moment the first (leading) wheel is one slab length before the observed slab to
    the moment the last wheel is one slab length past it (positions in m along the rail, over
    the samples `t` in s; either running direction). Both end samples are included.
    ValueError if the record does not cover the window."""
    t = np.asarray(t, float)
    xf, xl = np.asarray(x_first_wheel, float), np.asarray(x_last_wheel, float)
    if not (t.shape == xf.shape == xl.shape and t.ndim == 1 and t.size >= 2):
        raise ValueError("t, x_first_wheel and x_last_wheel must be 1-D arrays of one length")
    a, b = min(slab_start, slab_end), max(slab_start, slab_end)
    if xf[-1] >= xf[0]:               # running towards +x
        enter, leave = xf >= a - slab_length, xl >= b + slab_length
    else:
        enter, leave = xf <= b + slab_length, xl <= a - slab_length
    if not enter.any() or not leave.any():
        raise ValueError(
            f"the record (t = {t[0]:g}…{t[-1]:g} s) does not cover the analysis window: the "
            f"first wheel must reach {a - slab_length:g} m and the last wheel pass "
            f"{b + slab_length:g} m (slab {a:g}–{b:g} m)")
    i0 = int(np.argmax(enter))
    i1 = int(np.argmax(leave))
    return Window(start=i0, stop=i1 + 1, t_start=float(t[i0]), t_end=float(t[i1]))


def max_abs(series, axis: int | None = None):
    """Largest |value| (over everything, or along `axis`); e.g. max slab displacement in m."""
    out = np.max(np.abs(np.asarray(series, dtype=float)), axis=axis)
    return float(out) if np.ndim(out) == 0 else out


def wheel_load_reduction_history(P, P0, cutoff_hz: float | None = None, fs: float | None = None,
                                 axis: int = -1) -> np.ndarray:
    """(P0 − P(t)) / P0 per wheel and sample: P wheel–rail forces in N (time on `axis`), P0 the
    static wheel load in N (scalar or one per wheel). With `cutoff_hz` (and `fs`), P is first
    low-passed with :func:`fft_lowpass`."""
    Pt = _time_last(P, axis)
    if cutoff_hz is not None:
        if fs is None:
            raise ValueError("a low-pass cut-off needs the sampling rate fs")
        Pt = fft_lowpass(Pt, fs, cutoff_hz)
    P0 = np.asarray(P0, dtype=float)
    if P0.ndim:
        P0 = P0[..., None]
    return np.moveaxis((P0 - Pt) / P0, -1, axis)


def wheel_load_reduction(P, P0, cutoff_hz: float | None = None, fs: float | None = None,
                         axis: int = -1) -> float:
    """Wheel-load reduction ratio max over wheels of (P0 − P_min) / P0 (dimensionless; 1 means
    contact loss). See :func:`wheel_load_reduction_history` for the arguments."""
    return float(np.max(wheel_load_reduction_history(P, P0, cutoff_hz, fs, axis)))


# --------------------------------------------------------------------------- comparisons
def _levels(levels) -> tuple[np.ndarray, np.ndarray]:
    """(nominal Hz, values) from a (nominal, values) pair or a {nominal: value} mapping."""
    if isinstance(levels, Mapping):
        f = np.array([float(k) for k in levels], dtype=float)
        v = np.array([float(levels[k]) for k in levels], dtype=float)
    else:
        f, v = (np.asarray(a, dtype=float) for a in levels)
    if f.shape != v.shape or f.ndim != 1:
        raise ValueError("levels must be (nominal centres, values) of one length")
    return f, v


def pct_to_db(pct):
    """A percentage change of a positive quantity (an amplitude: a band RMS force) as a level
    change in dB, 20 log10(1 + pct / 100); pct must exceed -100 (NaN stays NaN; the force
    floor of :func:`compare_bands` keeps its changes above -100 %).

    >>> float(pct_to_db(100.0))                       # twice the force: +6.02 dB
    6.020599913279624
    """
    r = 1.0 + np.asarray(pct, float) / 100.0
    if np.any(r <= 0):
        raise ValueError("a percentage change of a positive quantity must exceed -100 %")
    return 20.0 * np.log10(r)


def db_to_pct(db):
    """The percentage change of an amplitude of a level change in dB: 100 (10^(dB / 20) - 1),
    always above -100 %."""
    return 100.0 * (10.0 ** (np.asarray(db, float) / 20.0) - 1.0)


def _change(ref, case, kind: str):
    ref, case = np.asarray(ref, float), np.asarray(case, float)
    if kind == "val":
        return case - ref
    if kind == "force":
        with np.errstate(invalid="ignore"):     # NaN (a missing band) stays NaN
            return 100.0 * (np.maximum(case, FORCE_FLOOR_N) / np.maximum(ref, FORCE_FLOOR_N) - 1.0)
    raise ValueError(f"kind must be 'val' (dB) or 'force' (%), got {kind!r}")


def resonance_band(levels, f_lo: float = RESONANCE_RANGE[0],
                   f_hi: float = RESONANCE_RANGE[1]) -> float:
    """Nominal centre (Hz) of the band with the largest level among those with nominal centre in
    [f_lo, f_hi] (first one on ties)."""
    f, v = _levels(levels)
    inside = np.flatnonzero((f >= f_lo * (1 - 1e-9)) & (f <= f_hi * (1 + 1e-9)))
    if inside.size == 0:
        raise ValueError(f"no band between {f_lo:g} and {f_hi:g} Hz")
    return float(f[inside[np.argmax(v[inside])]])


def compare_bands(levels_ref, levels_case, kind: str, report_bands: Sequence[float] = REPORT_BANDS,
                  peak_range: tuple[float, float] = RESONANCE_RANGE) -> dict:
    """Change of a case against a reference, per 1/3-octave band, in both readings.

    kind ``"val"``: levels are VAL in dB, change = L_case − L_ref (dB);
    kind ``"force"``: levels are band RMS forces, change = 100 (F_case / F_ref − 1) (%), both
    forces at least FORCE_FLOOR_N (1 mN), so the change is finite and above −100 %.
    Levels are (nominal centres, values) pairs (as from :func:`spectrum_levels`) on the same bands.

    Returns a JSON-ready dict: ``unit``; ``same_band``: one record per report band (8, 10,
    12.5 Hz) {band_hz, ref, case, change}; ``peak_band``: the peak band of each within
    `peak_range` {ref_band_hz, case_band_hz, ref, case, change}; ``per_band``: {nominal_hz,
    change} for every band.
    """
    fr, vr = _levels(levels_ref)
    fc, vc = _levels(levels_case)
    if fr.shape != fc.shape or not np.allclose(fr, fc, rtol=1e-6):
        raise ValueError("the two spectra must be on the same bands")
    unit = {"val": "dB", "force": "%"}.get(kind)
    change = _change(vr, vc, kind)
    same = []
    for fb in report_bands:
        j = band_position(fr, fb)
        same.append({"band_hz": float(fr[j]), "ref": vr[j], "case": vc[j], "change": change[j]})
    br, bc = resonance_band((fr, vr), *peak_range), resonance_band((fc, vc), *peak_range)
    jr, jc = band_position(fr, br), band_position(fc, bc)
    peak = {"ref_band_hz": br, "case_band_hz": bc, "ref": vr[jr], "case": vc[jc],
            "change": float(_change(vr[jr], vc[jc], kind))}
    return jsonable({"kind": kind, "unit": unit, "same_band": same, "peak_band": peak,
                      "per_band": {"nominal_hz": fr, "change": change}})


# --------------------------------------------------------------------------- safety
SAFETY_LIMITS = (3.0, 4.0, 0.65)   # slab mm, rail mm, wheel-load reduction (MOHURD 2012)


def safety_checks(max_slab_mm: float, max_rail_mm: float, wlr: float,
                  limits: tuple[float, float, float] = SAFETY_LIMITS) -> list[dict]:
    """The paper's safety criteria as records {quantity, value, limit, unit, ok}: maximum slab
    displacement <= 3 mm, maximum rail displacement <= 4 mm ("should not exceed"), wheel-load
    reduction ratio < 0.65 ("less than"). A non-finite value is never ok."""
    s, r, w = (float(v) for v in limits)
    rows = [("max slab displacement", max_slab_mm, s, "mm", lambda v, l: v <= l),
            ("max rail displacement", max_rail_mm, r, "mm", lambda v, l: v <= l),
            ("wheel-load reduction ratio", wlr, w, "-", lambda v, l: v < l)]
    return [{"quantity": q, "value": float(v), "limit": l, "unit": u,
             "ok": bool(np.isfinite(v) and ok(float(v), l))} for q, v, l, u, ok in rows]


# --------------------------------------------------------------------------- JSON
def jsonable(obj):
    """Plain Python types for json.dumps: arrays → lists, NumPy scalars → float/int/bool,
    non-finite floats → None."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [jsonable(v) for v in (obj.tolist() if isinstance(obj, np.ndarray) else obj)]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    return obj
