"""Tables of the loaded track's frequency response (`fstdyn frf`): terminal, CSV.

Spectra and band levels are per unit input: the rail force (N) or the roughness under the wheel
(m). Band levels are 10 log10 of the band's mean |H|^2 in dB re 1 SI unit of the ratio (1 m/N,
1 N/N, 1 N/m); the insertion loss is the reference track's level of the force into the invert
minus the floating slab track's.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from fstdyn.runtime.case.modal import FrequencyResponse
from fstdyn.runtime.core import frf

def ratio_unit(output: str, inp: str) -> str:
    """'m/N', 'N/N', 'm/m', 'N/m' of an output per unit input."""
    return f"{frf.OUTPUTS[output][0]}/{frf.INPUTS[inp][0]}"


def _pairs(r: FrequencyResponse, reference: bool):
    for i, inp in enumerate(r.inputs):
        for o, out in enumerate(r.outputs):
            if reference and out == "slab":
                continue
            yield i, inp, o, out


def _columns(r: FrequencyResponse, level, label, loss) -> dict[str, np.ndarray]:
    """A column per (output, input) of the track, then of the reference track, then the
    insertion losses of the force into the invert: level(reference, o, i) a column,
    label(out, inp) its header, loss(out, inp) an insertion loss (dB)."""
    cols = {}
    for reference, prefix in ((False, ""), (True, "reference ")):
        for i, inp, o, out in _pairs(r, reference):
            cols[prefix + label(out, inp)] = level(reference, o, i)
    for inp in r.inputs:
        for out in ("invert_observed", "invert_all"):
            cols[f"insertion loss {out}/{inp} [dB]"] = loss(out, inp)
    return cols


def write_spectra(r: FrequencyResponse, path: Path) -> Path:
    """|H| of every output per input on the grid, the reference track's, and the insertion
    losses (dB) of the force into the invert; SI units in the headers."""
    cols = {"f [Hz]": r.f_hz, **_columns(
        r, lambda ref, o, i: np.abs((r.H_ref if ref else r.H)[:, o, i]),
        lambda out, inp: f"|{out}/{inp}| [{ratio_unit(out, inp)}]",
        r.insertion_loss_spectrum)}
    _write(path, cols)
    return path


def band_rows(r: FrequencyResponse) -> dict[str, np.ndarray]:
    """Per 1/3-octave band: nominal, centre and edges (Hz), the levels (dB re 1 SI unit) of the
    track and of the reference track, and the insertion losses (dB)."""
    b = r.bands
    return {"band [Hz]": b.nominal, "centre [Hz]": b.centre, "lower [Hz]": b.lower,
            "upper [Hz]": b.upper, **_columns(
                r, lambda ref, o, i: frf.db((r.band_ms_ref if ref else r.band_ms)[:, o, i]),
                lambda out, inp: f"{out}/{inp} [dB re 1 {ratio_unit(out, inp)}]",
                r.insertion_loss)}


def write_bands(r: FrequencyResponse, path: Path) -> Path:
    _write(path, band_rows(r))
    return path


def _write(path: Path, cols: dict) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(list(cols))
        for row in zip(*cols.values()):
            w.writerow([f"{float(v):.8g}" for v in row])


def frf_text(r: FrequencyResponse) -> str:
    """The band table a terminal shows: per input, the force into the invert (all isolators)
    per unit input and the insertion losses, band by band."""
    where = ("empty track" if r.load_factor == 0 else
             f"train standing, first wheel at {r.x_front_m:.2f} m, load factor {r.load_factor:g}")
    lines = [f"{r.case}: frequency response, {where}; reference track: slabs held to the "
             "invert (both on a rigid invert)"]
    for inp in r.inputs:
        i = r.inputs.index(inp)
        unit = ratio_unit("invert_all", inp)
        lines += [f"  input: {frf.INPUTS[inp][1]} ({frf.INPUTS[inp][0]})",
                  f"  {'band [Hz]':>9} {'F_invert,all':>13} {'reference':>10} {'IL all':>7} "
                  f"{'IL observed':>11} {'rail':>9}",
                  f"  {'':>9} {'dB re 1 ' + unit:>13} {'dB':>10} {'dB':>7} {'dB':>11} "
                  f"{'dB re 1 ' + ratio_unit('rail', inp):>9}"]
        o_all, o_rail = r.outputs.index("invert_all"), r.outputs.index("rail")
        il_all, il_obs = r.insertion_loss("invert_all", inp), r.insertion_loss("invert_observed", inp)
        for k, nom in enumerate(r.bands.nominal):
            lines.append(f"  {nom:9g} {frf.db(r.band_ms[k, o_all, i])[()]:13.2f} "
                         f"{frf.db(r.band_ms_ref[k, o_all, i])[()]:10.2f} {il_all[k]:7.2f} "
                         f"{il_obs[k]:11.2f} {frf.db(r.band_ms[k, o_rail, i])[()]:9.2f}")
    return "\n".join(lines)
