"""Vertical track irregularity: FRA class PSD, random-phase samples, CSV profiles, B-spline fit.

The paper (Section 4, Fig. 7) runs the train over a "Grade 5 line (Hamid and Yang, 1981)" with
wavelengths 0.1-30.0 m. This module supplies that profile to a generated model:

* `psd` - the FRA classes 1-6 vertical-profile PSD of Hamid & Yang (1981), one-sided;
* `sample` - a realisation by random-phase superposition of cosines (documented seed);
* `load_csv` / `save_csv` - a measured or saved profile in a two-column text file;
* `bspline_coefficients`, `bspline_eval`, `profile_for_model` - the clamped cubic B-spline
  that carries eta(x) inside the CasADi graph (parameter block ``eta_coef``);
* `plot_profile` - a Fig. 7 style plot (PNG and PDF).

Conventions
-----------
* eta(x) in metres, positive **downward**: eta > 0 means the rail surface lies lower than its
  nominal level, like every displacement in fstdyn (contact compression dz = Z_w - Z_r - eta).
* Omega (rad/m) is the spatial angular frequency, Omega = 2*pi / wavelength.
* `band` is (shortest, longest) wavelength in metres; default (0.1, 30.0) as in the paper.
* PSD one-sided in Omega: the variance of eta is the integral of S over Omega > 0.

Only NumPy (and Matplotlib, lazily, for the plot) is used; no SymPy, no generator import.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from fstdyn.runtime.errors import FileInputError, InputError

#: Default seed of the phase generator (numpy.random.default_rng). 1981 = Hamid & Yang's year.
#: Every function taking ``seed`` uses it when none is given, so default runs are reproducible.
DEFAULT_SEED = 1981

#: Cut-off spatial frequency Omega_c (rad/m), the same for all six FRA classes.
OMEGA_C = 0.8245

#: A_v (cm^2 rad/m) of the FRA vertical profile PSD for track classes 1..6.
A_V_CM2 = {1: 1.2107, 2: 1.0181, 3: 0.6816, 4: 0.5376, 5: 0.2095, 6: 0.0339}

#: Default band (shortest, longest wavelength, m): the paper's 0.1-30.0 m.
DEFAULT_BAND = (0.1, 30.0)

#: Default PSD factor k (Hamid & Yang use 0.25 for the one-sided spectrum, Eq. form below).
DEFAULT_K = 0.25

_CM2 = 1e-4                     # m^2 per cm^2
_MIN_WAVES = 1024               # smallest default number of cosines
_DIRECT_BLOCK = 1 << 21         # elements of one (points x waves) block in the direct sum
_FAST_MIN_WORK = 1 << 22        # points*waves above which a uniform grid uses the chirp-z sum
_FAST_BLOCK = 1 << 14           # output points per chirp-z block


# ----------------------------------------------------------------------------------------------
# PSD
# ----------------------------------------------------------------------------------------------
def _check_class(track_class) -> int:
    if isinstance(track_class, bool) or track_class not in A_V_CM2:
        raise InputError("track_class", track_class, "one of the FRA classes 1, 2, 3, 4, 5, 6")
    return int(track_class)


def _check_k(k) -> float:
    k = float(k)
    if not (math.isfinite(k) and k > 0.0):
        raise InputError("k", k, "a finite number > 0")
    return k


def _band_omegas(band) -> tuple[float, float]:
    """(Omega_lo, Omega_hi) rad/m from a (shortest, longest) wavelength band in m."""
    try:
        lam_min, lam_max = (float(b) for b in band)
    except (TypeError, ValueError):
        raise InputError("band", band, "two wavelengths (shortest, longest) in m") from None
    if not (math.isfinite(lam_min) and math.isfinite(lam_max) and 0.0 < lam_min < lam_max):
        raise InputError("band", band, "0 < shortest < longest wavelength (m), finite")
    return 2.0 * math.pi / lam_max, 2.0 * math.pi / lam_min


def psd(omega, track_class: int = 5, k: float = DEFAULT_K):
    """One-sided vertical-profile PSD of FRA track class 1..6 (Hamid & Yang 1981), SI units.

    S(Omega) = k * A_v * Omega_c^2 / (Omega^2 * (Omega^2 + Omega_c^2))

    with Omega the spatial angular frequency (rad/m), Omega_c = 0.8245 rad/m, k = 0.25 and A_v
    = 1.2107, 1.0181, 0.6816, 0.5376, 0.2095, 0.0339 cm^2 rad/m for classes 1..6 (class 6 is the
    smoothest). In those units S is in cm^2/(rad/m); this function returns it in
    **m^2/(rad/m)** (1 cm^2 = 1e-4 m^2). One-sided: var(eta) = integral of S dOmega over
    Omega > 0 (see `band_variance`).

    omega: scalar or array (rad/m), every value finite and > 0 (S diverges at 0).
    """
    track_class = _check_class(track_class)
    k = _check_k(k)
    w = np.asarray(omega, dtype=float)
    if not np.all(np.isfinite(w) & (w > 0.0)):
        bad = w[~(np.isfinite(w) & (w > 0.0))].ravel()[0]
        raise InputError("omega", float(bad), "finite spatial frequencies > 0 (rad/m)")
    w2 = w * w
    s = k * A_V_CM2[track_class] * OMEGA_C**2 / (w2 * (w2 + OMEGA_C**2)) * _CM2
    return float(s) if s.ndim == 0 else s


def _psd_integral(a, b, kA: float):
    """Integral of S from a to b (arrays, 0 < a <= b), in the units of kA, cancellation-free.

    S = kA*(1/W^2 - 1/(W^2 + Wc^2)) integrates to kA*[(b-a)/(ab) - atan(Wc(b-a)/(Wc^2+ab))/Wc].
    """
    d = b - a
    ab = a * b
    return kA * (d / ab - np.arctan(OMEGA_C * d / (OMEGA_C**2 + ab)) / OMEGA_C)


def band_variance(track_class: int = 5, band=DEFAULT_BAND, k: float = DEFAULT_K) -> float:
    """Variance of eta over the band (m^2): the integral of `psd` from 2pi/longest to 2pi/shortest.

    Class 5, k = 0.25, 0.1-30 m: 1.661e-5 m^2, i.e. an RMS of 4.08 mm.
    """
    lo, hi = _band_omegas(band)
    kA = _check_k(k) * A_V_CM2[_check_class(track_class)] * _CM2
    return float(_psd_integral(np.float64(lo), np.float64(hi), kA))


# ----------------------------------------------------------------------------------------------
# Random-phase samples
# ----------------------------------------------------------------------------------------------
def default_n_waves(span: float, band=DEFAULT_BAND) -> int:
    """Number of cosines used by `sample` when none is given, for a profile of length span (m).

    The spacing dOmega = (Omega_hi - Omega_lo)/n must satisfy dOmega <= 2pi/(4 span): the sum is
    periodic (up to a constant phase turn) with period 2pi/dOmega >= 4 span, so the profile never
    repeats within the simulated length. At least 1024 cosines are used. Default run (258 m,
    0.1-30 m): 10,286 cosines.
    """
    lo, hi = _band_omegas(band)
    span = float(span)
    if not math.isfinite(span) or span < 0.0:
        raise InputError("span", span, "a finite length >= 0 (m)")
    need = math.ceil(4.0 * span * (hi - lo) / (2.0 * math.pi) * (1.0 + 1e-12))
    return max(_MIN_WAVES, need)


def components(track_class: int = 5, seed: int | None = DEFAULT_SEED, band=DEFAULT_BAND,
               k: float = DEFAULT_K, n_waves: int = _MIN_WAVES):
    """The cosines of a realisation: (omega rad/m, amplitude m, phase rad), each of length n_waves.

    eta(x) = sum_n a_n cos(Omega_n x + phi_n), with
      Omega_n = Omega_lo + (n + 1/2) dOmega, dOmega = (Omega_hi - Omega_lo)/n_waves (bin centres,
          so every Omega_n lies strictly inside the band);
      a_n = sqrt(2 * integral of S over bin n) (~ sqrt(2 S(Omega_n) dOmega)): with phases
          uniform on [0, 2pi), E[a_n^2 cos^2] = a_n^2/2, so the variance of eta is exactly the
          integral of the one-sided S over the band, whatever n_waves;
      phi_n = numpy.random.default_rng(seed).uniform(0, 2pi, n_waves).
    seed None means DEFAULT_SEED (not fresh entropy: runs stay reproducible).
    """
    track_class = _check_class(track_class)
    k = _check_k(k)
    lo, hi = _band_omegas(band)
    if isinstance(n_waves, bool) or int(n_waves) != n_waves or n_waves < 1:
        raise InputError("n_waves", n_waves, "an integer >= 1")
    n_waves = int(n_waves)
    seed = DEFAULT_SEED if seed is None else seed
    dw = (hi - lo) / n_waves
    edges = lo + dw * np.arange(n_waves + 1, dtype=float)
    edges[-1] = hi
    omega = 0.5 * (edges[:-1] + edges[1:])
    kA = k * A_V_CM2[track_class] * _CM2
    amp = np.sqrt(2.0 * _psd_integral(edges[:-1], edges[1:], kA))
    phase = np.random.default_rng(seed).uniform(0.0, 2.0 * np.pi, n_waves)
    return omega, amp, phase


def _uniform_step(x: np.ndarray) -> float | None:
    """The step h if x is an increasing uniform grid x0 + j h (to rounding), else None."""
    if x.size < 2:
        return None
    h = (x[-1] - x[0]) / (x.size - 1)
    if not h > 0.0:
        return None
    j = np.arange(x.size, dtype=float)
    tol = 8.0 * np.finfo(float).eps * (np.max(np.abs(x)) + h)
    if np.max(np.abs(x - (x[0] + j * h))) > tol:
        return None
    return float(h)


def _sum_direct(x: np.ndarray, omega, amp, phase) -> np.ndarray:
    """sum_n a_n cos(Omega_n x + phi_n) at arbitrary points, in blocks of bounded memory."""
    out = np.empty(x.size)
    rows = max(1, _DIRECT_BLOCK // omega.size)
    for s in range(0, x.size, rows):
        ph = np.multiply.outer(x[s:s + rows], omega)
        ph += phase
        np.cos(ph, out=ph)
        out[s:s + rows] = ph @ amp
    return out


def _sum_uniform(x0: float, h: float, m: int, omega, amp, phase) -> np.ndarray:
    """The same sum on the grid x0 + j h (j < m), by chirp-z transforms (Bluestein), blockwise.

    With Omega_n = Omega_0 + n dOmega and x = X + j h: eta = Re[e^{i Omega_0 j h}
    sum_n d_n e^{i n j theta}], d_n = a_n e^{i(Omega_n X + phi_n)}, theta = dOmega h; and
    n j = (n^2 + j^2 - (j - n)^2)/2 turns the inner sum into a convolution (FFT). Agrees with
    `_sum_direct` to ~1e-13 of the RMS; O((N + m) log) instead of O(N m).
    """
    n = omega.size
    dw = (omega[-1] - omega[0]) / (n - 1) if n > 1 else 0.0
    theta = dw * h
    nn = np.arange(n, dtype=float)
    chirp_n = np.exp(0.5j * theta * nn * nn)
    out = np.empty(m)
    blk = min(m, _FAST_BLOCK)
    L = 1 << int(math.ceil(math.log2(n + blk - 1))) if n + blk > 2 else 2
    kk = np.arange(-(n - 1), blk, dtype=float)
    v = np.zeros(L, dtype=complex)
    v[np.arange(-(n - 1), blk) % L] = np.exp(-0.5j * theta * kk * kk)
    V = np.fft.fft(v)
    jj = np.arange(blk, dtype=float)
    post = np.exp(0.5j * theta * jj * jj) * np.exp(1j * omega[0] * h * jj)
    u = np.zeros(L, dtype=complex)
    for s in range(0, m, blk):
        X = x0 + s * h
        u[:n] = amp * np.exp(1j * (omega * X + phase)) * chirp_n
        conv = np.fft.ifft(np.fft.fft(u) * V)
        c = min(blk, m - s)
        out[s:s + c] = (post[:c] * conv[:c]).real
    return out


def sample(x, track_class: int = 5, seed: int | None = DEFAULT_SEED, band=DEFAULT_BAND,
           k: float = DEFAULT_K, n_waves: int | None = None) -> np.ndarray:
    """A random-phase realisation of the FRA class profile at positions x (m) -> eta (m, down).

    eta(x) = sum_n a_n cos(Omega_n x + phi_n) over n_waves cosines evenly spaced in Omega across
    the band (bin centres); a_n = sqrt(2 * integral of S over bin n) ~ sqrt(2 S(Omega_n) dOmega),
    the amplitude for a **one-sided** PSD: var(eta) = sum a_n^2/2 = integral of S over the band
    (`band_variance`). Phases phi_n uniform on [0, 2pi) from numpy.random.default_rng(seed). See
    `components` for the exact construction.

    x: positions (m), any shape; eta has the same shape. Positive eta: rail surface lower.
    band: (shortest, longest) wavelength (m), default the paper's (0.1, 30.0); no energy outside.
    n_waves: default `default_n_waves(max(x) - min(x), band)` (the profile does not repeat within
        the span of x). The realisation is a fixed function of x for given (track_class, seed,
        band, k, n_waves): the same arguments give the same values bit for bit, and two different
        x grids give the same function only if they use the same n_waves (pass it explicitly
        when evaluating a profile piecewise or on several grids).
    Memory stays bounded (blocked sums); on a uniform grid a chirp-z (FFT) evaluation is used,
    equal to the direct sum to ~1e-13 of the RMS.
    """
    xa = np.asarray(x, dtype=float)
    flat = xa.ravel()
    if not np.all(np.isfinite(flat)):
        raise InputError("x", "non-finite", "finite positions (m)")
    if flat.size == 0:
        return np.zeros(xa.shape)
    if n_waves is None:
        n_waves = default_n_waves(float(flat.max() - flat.min()), band)
    omega, amp, phase = components(track_class, seed, band, k, n_waves)
    h = _uniform_step(flat) if flat.size * omega.size >= _FAST_MIN_WORK and omega.size > 1 else None
    if h is not None:
        eta = _sum_uniform(float(flat[0]), h, flat.size, omega, amp, phase)
    else:
        eta = _sum_direct(flat, omega, amp, phase)
    return eta.reshape(xa.shape)


# ----------------------------------------------------------------------------------------------
# CSV profiles
# ----------------------------------------------------------------------------------------------
CSV_HEADER = "x_m,eta_mm"
_SPLIT = re.compile(r"[,;\s]+")
#: Length units a profile header may name, in m: "x_mm", "eta (m)", "eta[um]" are honoured.
LENGTH_UNITS = {"nm": 1e-9, "um": 1e-6, "µm": 1e-6, "mm": 1e-3, "cm": 1e-2, "m": 1.0,
                "km": 1e3}
#: Unit words that are lengths but not SI: refused rather than guessed.
FOREIGN_UNITS = ("in", "inch", "inches", "ft", "feet", "mil", "mils", "yd")
_UNIT_WORD = re.compile(r"(?:[_\s]|^)\(?\[?(?P<unit>[A-Za-zµ]+)\]?\)?$|\((?P<p>[A-Za-zµ]+)\)$"
                        r"|\[(?P<b>[A-Za-zµ]+)\]$")


def header_scales(path, lineno: int, line: str) -> tuple[float, float]:
    """(m per unit of x, m per unit of eta) from a profile's header line: a column whose name
    ends in a length unit ("x_mm", "eta (m)", "eta[um]") is read in it; one without a unit is x
    in m and eta in mm; a non-SI unit (inch, ft) is refused (FileInputError)."""
    cols = [c.strip() for c in re.split(r"[,;\t]", line) if c.strip()]
    if len(cols) != 2:
        cols = [c for c in re.split(r"\s+", line) if c]
    if len(cols) != 2:
        return 1.0, 1e-3                              # free text: the default units
    scales = []
    for col, default, what in zip(cols, (1.0, 1e-3), ("x (position)", "eta (irregularity)")):
        m = _UNIT_WORD.search(col)
        unit = next((g for g in (m.group("unit"), m.group("p"), m.group("b")) if g), None) \
            if m else None
        if unit is not None and unit.lower() in FOREIGN_UNITS:
            raise FileInputError(path, f"line {lineno}: the header gives {what} in {unit!r}: "
                                       f"use a metric length unit ({', '.join(LENGTH_UNITS)})")
        scales.append(LENGTH_UNITS.get(unit, LENGTH_UNITS.get((unit or "").lower(), default))
                      if unit else default)
    return scales[0], scales[1]


def load_csv(path):
    """Read a measured profile -> (x_m, eta_m), both float arrays in metres.

    Format: a text file, first non-blank line a header (any text that is not two numbers, e.g.
    ``x_m,eta_mm``; a column name ending in a length unit, ``x_mm`` or ``eta (m)``, is read in
    that unit, see `header_scales`), then one point per line: position x (m) and irregularity eta (mm, positive
    **downward**: the rail surface that far below nominal; flip the sign of an upward
    "elevation"), separated by a comma, semicolon or white space. Blank lines and lines starting
    with '#' are skipped. Positions strictly increasing, at least 4 points, all values finite.
    Problems raise `FileInputError` (a ValueError) whose one-line message names the file and line.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise FileInputError(p, f"cannot read the profile ({type(exc).__name__}: {exc})") from None
    xs: list[float] = []
    es: list[float] = []
    header_seen = False
    last_line = 0
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f for f in _SPLIT.split(line) if f]
        if not header_seen:
            header_seen = True
            try:
                [float(f) for f in fields]
                numeric = len(fields) == 2
            except ValueError:
                numeric = False
            if numeric:
                raise FileInputError(p, f"line {lineno}: expected a header line such as "
                                        f"'{CSV_HEADER}', got numbers {line!r}")
            sx, se = header_scales(p, lineno, line)
            continue
        if len(fields) != 2:
            raise FileInputError(p, f"line {lineno}: expected 2 columns (x in m, eta in mm), "
                                    f"got {len(fields)}: {line[:60]!r}")
        try:
            xv, ev = float(fields[0]), float(fields[1])
        except ValueError:
            raise FileInputError(p, f"line {lineno}: not a number: {line[:60]!r}") from None
        if not (math.isfinite(xv) and math.isfinite(ev)):
            raise FileInputError(p, f"line {lineno}: non-finite value (NaN or inf): {line[:60]!r}")
        if xs and not xv > xs[-1]:
            raise FileInputError(p, f"line {lineno}: position {xv:g} m is not greater than the "
                                    f"previous {xs[-1]:g} m (positions must increase)")
        xs.append(xv)
        es.append(ev)
        last_line = lineno
    if not header_seen:
        raise FileInputError(p, "empty file: expected a header line and at least 4 points")
    if len(xs) < 4:
        where = f" (last data line {last_line})" if last_line else ""
        raise FileInputError(p, f"only {len(xs)} data points{where}: at least 4 needed")
    eta = np.array(es) * se
    peak = float(np.max(np.abs(eta)))
    if peak > MAX_PROFILE_ETA:
        raise FileInputError(p, f"an irregularity of up to {peak * 1e3:.4g} mm, above "
                                f"{MAX_PROFILE_ETA * 1e3:g} mm: no track stays in service so rough "
                                f"(FRA class 1 stays within a few tens of mm); is eta in µm where "
                                f"mm is read? Name its unit in the header (e.g. 'x_m,eta_um')")
    return np.array(xs) * sx, eta


#: The largest |eta| (m) a measured profile may hold: above it the column's unit is wrong.
MAX_PROFILE_ETA = 0.1


def save_csv(path, x, eta) -> Path:
    """Write a profile (x in m, eta in m, downward positive) in the `load_csv` format.

    Header ``x_m,eta_mm``; eta written in mm; 17 significant digits, so a round trip is exact
    up to the mm<->m scaling (~1 ulp). The same checks as `load_csv` (>= 4 points, increasing,
    finite) are applied before writing, so a saved file always loads.
    """
    xa = np.asarray(x, dtype=float).ravel()
    ea = np.asarray(eta, dtype=float).ravel()
    if xa.size != ea.size:
        raise InputError("eta", f"{ea.size} values", f"as many as x ({xa.size})")
    if xa.size < 4:
        raise InputError("x", f"{xa.size} points", "at least 4")
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ea))):
        raise InputError("x, eta", "non-finite", "finite values")
    if not np.all(np.diff(xa) > 0):
        raise InputError("x", "not increasing", "strictly increasing positions")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    lines = [CSV_HEADER] + [f"{a:.17g},{b * 1e3:.17g}" for a, b in zip(xa, ea)]
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p


# ----------------------------------------------------------------------------------------------
# Cubic B-spline
# ----------------------------------------------------------------------------------------------
def _check_knots(knots) -> np.ndarray:
    t = np.asarray(knots, dtype=float).ravel()
    if t.size < 8 or not np.all(np.isfinite(t)):
        raise InputError("knots", f"{t.size} values", "a finite clamped cubic knot vector (>= 8)")
    if np.any(np.diff(t) < 0) or not (np.all(t[:4] == t[0]) and np.all(t[-4:] == t[-1])) \
            or not t[-1] > t[0]:
        raise InputError("knots", "not clamped", "non-decreasing, first and last knot 4 times")
    return t


def _basis(t: np.ndarray, x: np.ndarray):
    """Span index mu (t[mu] <= x < t[mu+1], last span closed) and the 4 cubic basis values.

    Basis functions mu-3..mu are nonzero on that span; N[:, r] is B_{mu-3+r}(x). Cox-de Boor
    triangle, vectorised over x (x inside [t0, t_end]).
    """
    n_coef = t.size - 4
    mu = np.searchsorted(t, x, side="right") - 1
    mu = np.clip(mu, 3, n_coef - 1)
    N = np.zeros((x.size, 4))
    N[:, 0] = 1.0
    left = np.empty((x.size, 4))
    right = np.empty((x.size, 4))
    for j in range(1, 4):
        left[:, j] = x - t[mu + 1 - j]
        right[:, j] = t[mu + j] - x
        saved = np.zeros(x.size)
        for r in range(j):
            den = right[:, r + 1] + left[:, j - r]
            temp = N[:, r] / den
            N[:, r] = saved + right[:, r + 1] * temp
            saved = left[:, j - r] * temp
        N[:, j] = saved
    return mu, N


def bspline_eval(knots, coef, x) -> np.ndarray:
    """Evaluate the clamped cubic B-spline sum_i coef_i B_i(x) (NumPy, vectorised, Cox-de Boor).

    de Boor convention as CasADi's `bspline`: basis i lives on knots[i..i+4], n_coef =
    len(knots) - 4. Like CasADi, the value is 0 outside [knots[0], knots[-1]] (closed interval;
    at knots[-1] it equals coef[-1]). x any shape; the result has that shape.
    """
    t = _check_knots(knots)
    c = np.asarray(coef, dtype=float).ravel()
    if c.size != t.size - 4:
        raise InputError("coef", f"{c.size} values", f"len(knots) - 4 = {t.size - 4}")
    xa = np.asarray(x, dtype=float)
    flat = xa.ravel()
    out = np.zeros(flat.size)
    inside = (flat >= t[0]) & (flat <= t[-1])
    if np.any(inside):
        mu, N = _basis(t, flat[inside])
        idx = mu[:, None] - 3 + np.arange(4)
        out[inside] = np.sum(N * c[idx], axis=1)
    return out.reshape(xa.shape)


def greville(knots) -> np.ndarray:
    """Greville abscissae (t[i+1] + t[i+2] + t[i+3]) / 3 of the cubic basis, i < n_coef (m)."""
    t = _check_knots(knots)
    return (t[1:-3] + t[2:-2] + t[3:-1]) / 3.0


def _solve_banded(rows_mu: np.ndarray, rows_N: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve the square collocation system A c = rhs, row i = N[i] at columns mu_i-3..mu_i.

    Gaussian elimination without pivoting on the band (lower and upper bandwidth <= 3): B-spline
    collocation matrices at Schoenberg-Whitney points are totally positive, for which this is
    stable (de Boor). Plain Python floats: ~50 ms for 13,000 rows.
    """
    n = rhs.size
    # A as a list of dicts {column: value}: at most 4 entries per row before fill-in (<= 7 after).
    A = [dict(zip(range(int(m) - 3, int(m) + 1), map(float, r))) for m, r in zip(rows_mu, rows_N)]
    b = [float(v) for v in rhs]
    for kcol in range(n):
        rowk = A[kcol]
        piv = rowk.get(kcol, 0.0)
        if piv == 0.0:
            raise ArithmeticError(f"singular B-spline collocation matrix at row {kcol}")
        for i in range(kcol + 1, min(kcol + 4, n)):
            rowi = A[i]
            a_ik = rowi.get(kcol)
            if not a_ik:
                continue
            f = a_ik / piv
            for j, v in rowk.items():
                if j > kcol:
                    rowi[j] = rowi.get(j, 0.0) - f * v
            del rowi[kcol]
            b[i] -= f * b[kcol]
    c = [0.0] * n
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j, v in A[i].items():
            if j > i:
                s -= v * c[j]
        c[i] = s / A[i][i]
    return np.array(c)


def bspline_coefficients(knots, x, eta) -> np.ndarray:
    """Coefficients of the clamped cubic B-spline on `knots` that carries the profile (x, eta).

    knots: clamped cubic knot vector, e.g. the model's `[x0]*3 + linspace(x0, x1, n+1) + [x1]*3`
        (n_coef = len(knots) - 4 = n + 3; de Boor/CasADi convention, basis i on knots[i..i+4]).
    x, eta: samples (m, m downward), x strictly increasing; finer or coarser than the knots.
    Method: the spline **interpolates** the piecewise-linear interpolant of the samples at the
    Greville abscissae (interior: the knots themselves; plus x0 + h/3 and x1 - h/3 near the
    ends); banded solve. Outside the sampled range [x[0], x[-1]] the profile is taken as **0**.
    A profile not ending near 0 thus has a step there, which the interpolating spline rings
    across (overshoot ~11 % of the step next to it, decaying by ~0.27 per knot interval): taper
    a partial profile to 0 at its ends, or cover [x0, x1].
    Samples finer than the knots are point-sampled at the Greville abscissae, not averaged:
    content at wavelengths below ~4 knot spacings should be filtered out beforehand.
    Accuracy (knot spacing h): a sine of wavelength 5h (0.1 m at 0.02 m) keeps 99.5 % of its
    amplitude, with aliased ripple of ~0.4 %; smooth content is reproduced to O(h^4).
    """
    t = _check_knots(knots)
    xs = np.asarray(x, dtype=float).ravel()
    es = np.asarray(eta, dtype=float).ravel()
    if xs.size != es.size or xs.size < 2:
        raise InputError("x, eta", f"{xs.size} and {es.size} values", "equal lengths >= 2")
    if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(es))):
        raise InputError("x, eta", "non-finite", "finite values")
    if not np.all(np.diff(xs) > 0):
        raise InputError("x", "not increasing", "strictly increasing sample positions")
    xi = greville(t)
    rhs = np.interp(xi, xs, es, left=0.0, right=0.0)
    mu, N = _basis(t, xi)
    return _solve_banded(mu, N, rhs)


def _uniform_knots(knots) -> tuple[np.ndarray, float, float, int]:
    t = _check_knots(knots)
    n = t.size - 7
    x0, x1 = float(t[0]), float(t[-1])
    if n < 1 or not np.allclose(t[3:-3], np.linspace(x0, x1, n + 1), rtol=0,
                                atol=1e-9 * max(1.0, abs(x0), abs(x1))):
        raise InputError("knots", "non-uniform interior", "[x0]*3 + linspace(x0, x1, n+1) + [x1]*3")
    return t, x0, x1, n


def profile_for_model(knots, track_class: int = 5, seed: int | None = DEFAULT_SEED,
                      band=DEFAULT_BAND, k: float = DEFAULT_K, n_waves: int | None = None):
    """The model's irregularity parameters -> (coef, x_samples, eta_samples), SI units.

    Samples `sample` at a quarter of the knot spacing over [x0, x1] (uniform knots, as the
    generated model's `knots()`), and fits them with `bspline_coefficients`. coef goes into the
    parameter block ``eta_coef``. n_waves default: `default_n_waves(x1 - x0, band)`.
    """
    t, x0, x1, n = _uniform_knots(knots)
    xs = np.linspace(x0, x1, 4 * n + 1)
    es = sample(xs, track_class=track_class, seed=seed, band=band, k=k, n_waves=n_waves)
    return bspline_coefficients(t, xs, es), xs, es
