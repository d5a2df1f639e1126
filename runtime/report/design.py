"""Tables of `fstdyn design`: the text report of one design (starts, distinct minima, best,
robustness, time-domain check) and the trade-off table of the best steel spring and the best
QZS isolator per deflection limit (Markdown and CSV columns). Input: ``DesignResult.to_dict()``
records, so that a saved design.json prints the same.
"""
from __future__ import annotations

import numpy as np

from fstdyn.runtime.optimize.design import fmt_design

#: the bands of the trade-off table's insertion-loss columns (Hz)
TRADEOFF_BANDS_HZ = (6.3, 10.0, 16.0, 25.0, 40.0, 63.0, 80.0)


def _end(values: dict) -> str:
    return ", ".join(f"{n} {v:.4g}" for n, v in values.items())


def design_text(r: dict) -> str:
    """The starts, the distinct minima and the best design, its robustness and its check.
    `r`: DesignResult.to_dict()."""
    s = r["screening"]
    lines = [f"{r['kind']} design, static deflection <= {r['static_limit_mm']:g} mm (slab limit "
             f"{r['limit_mm']:g} mm); objective: force into the invert, 1/3-octave bands "
             "5-80 Hz, dB re 1 (N/N)^2 Hz", "starts:"]
    for k, st in enumerate(s["starts"], 1):
        lines.append(f"  {k}. {_end(st['end'])}: J {st['objective_dB']:.3f} dB, deflection "
                     f"{st['deflection_mm']:.3f} mm, {st['point']} ({st['status']}, "
                     f"{st['iterations']} it)")
    lines.append(f"distinct local minima: {len(s['minima'])}")
    for fit in r.get("fit", []):
        lines.append(f"  static limit {fit['static_limit_mm']:.3f} mm: simulated slab "
                     f"{fit['max_slab_mm']:.3f} mm, rail {fit['max_rail_mm']:.3f} mm")
    if s["best"] is None:
        return "\n".join(lines + ["no start converged: no design to report"])
    lines.append(f"best: {_end(s['best']['end'])}, J {s['best']['objective_dB']:.3f} dB")
    for d in r["sensitivity"]["damping"]:
        lines.append(f"  isolator damping x{d['factor']:g}: J {d['objective_dB']:.3f} dB")
    for d in r["sensitivity"]["load"]:
        lines.append(f"  static load x{d['factor']:g}: J {d['objective_dB']:.3f} dB, deflection "
                     f"{d['deflection_mm']:.3f} mm")
    v = r["verification"]
    if v:
        lines.append(f"time domain ({v['design']}): slab {v['max_slab_mm']:.3f} mm, rail "
                     f"{v['max_rail_mm']:.3f} mm, wheel-load reduction "
                     f"{v['wheel_load_reduction']:.3f}: {'safe' if v['safe'] else 'NOT SAFE'}")
        lines.append("  isolator force per band (RMS, kN): " + ", ".join(
            f"{b:g} Hz {F / 1e3:.3g}" for b, F in zip(v["bands_hz"], v["isolator_force_band_N"])))
    return "\n".join(lines)


def fundamental_hz(p: dict) -> float:
    """The coupled fundamental slab mode of a design's properties (Hz), or NaN where it is not
    one clear slab bounce mode (beyond twice the Eq. 5 estimate: the observed slab's bounce
    then participates most in a higher mode)."""
    f, eq5 = p.get("f_natural_hz", float("nan")), p.get("f_eq5_hz", float("nan"))
    return f if f < 2 * eq5 else float("nan")


def _band(p: dict, band: float) -> float:
    k = [i for i, b in enumerate(p["bands_hz"]) if abs(b - band) < 1e-6 * band]
    return float(p["insertion_loss_dB"][k[0]]) if k else float("nan")


def tradeoff_rows(results: list[dict]) -> list[dict]:
    """One row per design: limit (mm), isolator, best design, J (dB), natural frequency under
    load and Eq. 5 (Hz), insertion loss in TRADEOFF_BANDS_HZ (dB) and, where simulated, the
    time-domain maxima (mm), wheel-load reduction and verdict against the safety limits (safe,
    NOT SAFE; — where not simulated)."""
    rows = []
    for r in sorted(results, key=lambda r: (r["static_limit_mm"], r["kind"] != "steel spring")):
        best, p, v = r["screening"]["best"], r["properties"], r["verification"] or {}
        row = {"static limit [mm]": r["static_limit_mm"], "isolator": r["kind"],
               "best design": fmt_design(best["values"]) if best else "none",
               "J [dB]": best["objective_dB"] if best else float("nan"),
               "f under load [Hz]": fundamental_hz(p),
               "f Eq. 5 [Hz]": p.get("f_eq5_hz", float("nan"))}
        row.update({f"IL {b:g} Hz [dB]": _band(p, b) if p else float("nan")
                    for b in TRADEOFF_BANDS_HZ})
        row.update({"slab max [mm]": v.get("max_slab_mm", float("nan")),
                    "rail max [mm]": v.get("max_rail_mm", float("nan")),
                    "wheel-load reduction [-]": v.get("wheel_load_reduction", float("nan")),
                    "time domain": ("safe" if v["safe"] else "NOT SAFE") if v else "—"})
        rows.append(row)
    return rows


def _cell(v) -> str:
    if isinstance(v, str):
        return v
    return "—" if not np.isfinite(v) else f"{v:.2f}"


def tradeoff_markdown(results: list[dict]) -> str:
    """The trade-off table in Markdown (— where a value was not computed)."""
    rows = tradeoff_rows(results)
    if not rows:
        return ""
    head = list(rows[0])
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(_cell(r[h]) for h in head) + " |" for r in rows]
    return "\n".join(out)
