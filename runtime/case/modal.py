"""The natural frequencies of a case's loaded track: one operating point, or a sweep over the
static load (docs/model.md, "Natural frequencies under load"); and its frequency response
beside the reference track's (docs/model.md, "Frequency response").

A case gives the physical values and the model spec; core/linear.py does the numerics. The
rows here are in user units (Hz, %, mm, kN, kN/mm), labelled.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fstdyn.runtime.case.config import CaseConfig
from fstdyn.runtime.case.run import parameter_values
from fstdyn.runtime.core import frf, linear, metrics, statics
from fstdyn.runtime.core.groups import KN_PER_MM, MM
from fstdyn.runtime.core.model import Model
from fstdyn.runtime.errors import InputError

#: Load factors of the sweep: the static wheel load over the nominal P0 (0 = empty track).
LOAD_FACTORS = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5)

#: Modes up to this frequency are listed (Hz): the slab band and the car's modes beside it.
F_MAX_HZ = 40.0


@dataclass
class ModalReport:
    """One case at one operating point: the listed modes (rows), the fundamental slab mode and
    the paper's single-mass (Eq. 5) frequency at the same operating stiffness (Hz; user units
    in the rows' keys).

    >>> r = fstdyn.modes("case1")                                  # doctest: +SKIP
    >>> r.fundamental["f [Hz]"], r.eq5_hz, r.band_hz               # doctest: +SKIP
    """
    case: str
    load_factor: float
    x_front_m: float
    wheel_load_kN: float
    slab_displacement_mm: float     # the observed slab's static mid-point displacement
    isolator_stiffness_kN_mm: float  # mean K(z_g) of its isolators at the operating point
    eq5_hz: float
    fundamental: dict
    band_hz: tuple[float, float]
    band_count: int
    rows: list[dict] = field(default_factory=list)
    overdamped: int = 0

    def summary_row(self) -> dict:
        """One line of the load sweep (user units in the keys)."""
        f = self.fundamental
        return {"case": self.case, "load factor [-]": self.load_factor,
                "wheel load [kN]": self.wheel_load_kN,
                "slab static displacement [mm]": self.slab_displacement_mm,
                "isolator K at operating point [kN/mm]": self.isolator_stiffness_kN_mm,
                "coupled slab mode [Hz]": f["f [Hz]"], "its damping [%]": f["zeta [%]"],
                "observed-slab bounce share [-]": f["observed bounce share [-]"],
                "Eq. 5 single mass [Hz]": self.eq5_hz,
                "slab band low [Hz]": self.band_hz[0], "slab band high [Hz]": self.band_hz[1]}


def mode_row(m: linear.Modes, i: int, role: str) -> dict:
    """One listed mode in user units."""
    def share(part: str) -> float:
        return float(m.share(part)[i]) if m.rows(part).size else 0.0
    return {"role": role, "f [Hz]": float(m.f_hz[i]), "zeta [%]": float(100 * m.zeta[i]),
            "shape": linear.shape_name(m, i),
            "observed slab share [-]": share("observed"),
            "observed bounce share [-]": share("observed_bounce"),
            "observed pitch share [-]": share("observed_pitch"),
            "slabs share [-]": share("slabs"), "rail share [-]": share("rail"),
            "car share [-]": share("car"),
            "car part": max(("body", "bogie", "wheel"), key=share) if share("car") > 0 else ""}


def analyse(model: Model, cfg: CaseConfig, load_factor: float = 1.0,
            x_front: float | None = None, f_max_hz: float = F_MAX_HZ) -> ModalReport:
    """The modes of a case's coupled track with the train standing at x_front (m; default: the
    leading bogie over the observed slab's mid-point) under load_factor x its static load."""
    vals = parameter_values(cfg)
    op = linear.operating_point(model, vals, x_front, load_factor)
    m = linear.modes(linear.linearise(model, op))
    sm = linear.slab_modes(m, f_max_hz=f_max_hz)
    i0 = sm.fundamental
    rows = [mode_row(m, i0, "fundamental slab mode")]
    rows += [mode_row(m, i, "observed slab") for i in sm.observed if i != i0]
    rows += [mode_row(m, i, "car") for i in sm.nearby]
    rows.sort(key=lambda r: r["f [Hz]"])
    z = statics.isolator_displacements(model, op.x[:model.n_dof])
    lay = model.layout
    n_iso = lay.isolators_per_slab
    z_obs = z[lay.observed_slab * n_iso:(lay.observed_slab + 1) * n_iso]
    K = linear.isolator_operating_stiffness(model, op)
    P0 = model.static_wheel_load(vals) * load_factor
    return ModalReport(case=cfg.case, load_factor=float(load_factor), x_front_m=op.x_front,
                       wheel_load_kN=P0 / 1e3,
                       slab_displacement_mm=float(z_obs[n_iso // 2] / MM),
                       isolator_stiffness_kN_mm=float(K.mean() / KN_PER_MM),
                       eq5_hz=linear.single_mass_frequency(model, op),
                       fundamental=mode_row(m, i0, "fundamental slab mode"),
                       band_hz=sm.band_hz, band_count=sm.band_count, rows=rows,
                       overdamped=m.overdamped)


def load_sweep(model: Model, cfg: CaseConfig, load_factors=LOAD_FACTORS,
               x_front: float | None = None) -> list[ModalReport]:
    """analyse() at each load factor (>= 0; 0 is the empty track)."""
    return [analyse(model, cfg, float(k), x_front) for k in load_factors]


def sweep_arrays(reports: list[ModalReport]) -> dict[str, np.ndarray]:
    """The sweep as arrays (load factor, coupled and Eq. 5 frequencies, band edges; Hz)."""
    return {"load": np.array([r.load_factor for r in reports]),
            "coupled": np.array([r.fundamental["f [Hz]"] for r in reports]),
            "eq5": np.array([r.eq5_hz for r in reports]),
            "band_lo": np.array([r.band_hz[0] for r in reports]),
            "band_hi": np.array([r.band_hz[1] for r in reports])}


# ------------------------------------------------------------------------------ frequency response
@dataclass
class FrequencyResponse:
    """A case's frequency response at one operating point, and its reference track's.

    f_hz: the grid (Hz); H, H_ref: (len(f), outputs, inputs) complex transfer functions of the
    track and of the reference track (slabs held to the invert), SI (m/N, N/N, m/m, N/m);
    bands: the 1/3-octave bands; band_ms, band_ms_ref: per band the mean of |H|^2 over it.

    >>> r = fstdyn.frf("case4")                                    # doctest: +SKIP
    >>> dict(zip(r.bands.nominal, r.insertion_loss("invert_all", "force")))   # doctest: +SKIP
    """
    case: str
    load_factor: float
    x_front_m: float
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    f_hz: np.ndarray
    H: np.ndarray
    H_ref: np.ndarray
    bands: object
    band_ms: np.ndarray
    band_ms_ref: np.ndarray

    def insertion_loss(self, output: str = "invert_all", inp: str = "force") -> np.ndarray:
        """Insertion loss per band (dB), one value per band of self.bands (centres
        self.bands.centre, Hz): the reference track's band level of `output` minus the
        floating slab track's, for the input `inp` (positive: the floating slab isolates).

        >>> il = r.insertion_loss("invert_all", "force")                # doctest: +SKIP
        >>> dict(zip(r.bands.nominal, il.round(1)))                     # {band Hz: dB}
        """
        o, i = self._index(output, inp)
        return frf.db(self.band_ms_ref[:, o, i] / self.band_ms[:, o, i])

    def insertion_loss_spectrum(self, output: str = "invert_all", inp: str = "force") -> np.ndarray:
        """The insertion loss on the frequency grid self.f_hz (dB), 20 log10 |H_ref / H|."""
        o, i = self._index(output, inp)
        return frf.db(np.abs(self.H_ref[:, o, i]) ** 2 / np.abs(self.H[:, o, i]) ** 2)

    def _index(self, output: str, inp: str) -> tuple[int, int]:
        for name, value, names in (("output", output, self.outputs), ("input", inp, self.inputs)):
            if value not in names:
                raise InputError(name, value, "one of " + ", ".join(map(repr, names)))
        return self.outputs.index(output), self.inputs.index(inp)


def frequency_response(model: Model, cfg: CaseConfig, load_factor: float = 1.0,
                       x_front: float | None = None, f_lo: float = 1.0, f_hi: float = 200.0,
                       inputs=("force", "roughness")) -> FrequencyResponse:
    """The frequency response of a case's loaded track (core/frf.py), f_lo..f_hi (Hz, the
    1/3-octave bands covering them), for the rail-force and wheel-roughness inputs."""
    vals = parameter_values(cfg)
    op = linear.operating_point(model, vals, x_front, load_factor)
    inputs = tuple(i for i in inputs if not (op.empty and i == "roughness"))
    fst = frf.state_space(model, op, inputs=inputs)
    ref = frf.state_space(model, op, reference=True, inputs=inputs)
    f = frf.frequency_grid([fst, ref], f_lo, f_hi)
    H, H_ref = fst.response(f), ref.response(f)
    bands = metrics.third_octave_bands(f_lo, f_hi)
    return FrequencyResponse(case=cfg.case, load_factor=float(load_factor), x_front_m=op.x_front,
                             inputs=inputs, outputs=fst.outputs, f_hz=f, H=H, H_ref=H_ref,
                             bands=bands, band_ms=frf.band_mean_square(f, np.abs(H) ** 2, bands),
                             band_ms_ref=frf.band_mean_square(f, np.abs(H_ref) ** 2, bands))
