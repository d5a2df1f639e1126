"""A case's configuration and result: :class:`CaseConfig` (isolator, model spec, run,
integrator, irregularity; SI) and :class:`CaseResult`.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from fstdyn.generated.spec import ModelSpec, RunSpec
from fstdyn.runtime.core import groups, integrate, irregularity, metrics
from fstdyn.runtime.core.model import artefact_key
from fstdyn.runtime.core.sources import source_hash
from fstdyn.runtime.errors import FstdynError

#: Bump when the meaning or layout of the saved results changes (saved results are then
#: re-simulated rather than reused).
RESULTS_VERSION = 2

#: Unit of every array in timeseries.npz.
ARRAY_UNITS = {"t": "s", "Z_r": "m", "Z_s": "m", "A_s": "m/s^2", "P_w": "N", "dz": "m",
               "F_iso": "N", "F_iso_total": "N", "x_w": "m", "irr_x": "m", "irr_eta": "m"}
ARRAY_DESCRIPTIONS = {
    "t": "time",
    "Z_r": "rail displacement at the slab_points of the observed slab (positive downward)",
    "Z_s": "slab displacement at the slab_points of the observed slab (positive downward)",
    "A_s": "slab vertical acceleration at the slab_points of the observed slab",
    "P_w": "wheel-rail contact force per wheel (front to back)",
    "dz": "Hertz compression per wheel (positive: in contact)",
    "F_iso": "isolator force of the observed slab's isolators (vehicle-induced, upward on slab)",
    "F_iso_total": "sum of the observed slab's isolator forces (the slab's supporting force)",
    "x_w": "wheel positions along the rail",
    "irr_x": "irregularity sample positions",
    "irr_eta": "vertical irregularity (positive downward) used by the run",
}

#: (key, unit, description) of the scalars of a summary, in report order.
SCALARS = (
    ("max_rail_mid_mm", "mm", "max |rail displacement| at the observed slab's mid-point"),
    ("max_rail_slab_mm", "mm", "max |rail displacement| over the observed slab's output points"),
    ("max_slab_mid_mm", "mm", "max |slab displacement| at the observed slab's mid-point"),
    ("max_slab_slab_mm", "mm", "max |slab displacement| over the observed slab's output points"),
    ("max_wheel_force_kN", "kN", "max wheel-rail force, all wheels"),
    ("min_wheel_force_kN", "kN", "min wheel-rail force, all wheels"),
    ("static_wheel_load_kN", "kN", "static wheel load P0"),
    ("wheel_load_reduction", "-", "wheel-load reduction ratio max (P0 - P_min) / P0"),
    ("max_slab_acc_mid_m_s2", "m/s^2", "max |slab acceleration| at the mid-point"),
    ("slab_acc_rms_m_s2", "m/s^2", "RMS slab acceleration at the mid-point"),
    ("VLz_dB", "dB", "Z-weighted vibration level (ISO 2631-1 W_k) at the mid-point, re 1e-6 m/s^2"),
    ("resonance_band_hz", "Hz", "resonance band: VAL peak band within 5-20 Hz"),
    ("resonance_band_force_hz", "Hz", "supporting-force peak band within 5-20 Hz"),
    ("max_isolator_force_kN", "kN", "max supporting force of the isolator nearest the mid-point"),
    ("max_support_force_total_kN", "kN", "max total supporting force of the observed slab"),
)
UNITS = {k: u for k, u, _ in SCALARS}


class RunError(FstdynError, RuntimeError):
    """A case without a usable static equilibrium (failed solve, snap-through): the CLI prints
    it as one line naming the cause and exits with status 1."""


def code_hash() -> str:
    """SHA-256 over the runtime sources that shape a case result: the core numerics, the case
    layer and the shipped data (:func:`fstdyn.runtime.core.sources.source_hash`)."""
    return source_hash("core", "case", "data")


def _file_sha256(path) -> str:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return "unreadable"


@dataclass
class CaseConfig:
    """Everything that defines one simulated case (SI units)."""
    case: str = "case1"                         # a shipped group name (Table 4: case1..case5)
    isolator: dict | None = None                # explicit {Kv, alpha, L, l_hat} overriding `case`
    overrides: dict = field(default_factory=dict)   # other physical parameters (SI)
    spec: ModelSpec = field(default_factory=ModelSpec)
    run: RunSpec = field(default_factory=RunSpec)
    track_class: int = 5
    seed: int = irregularity.DEFAULT_SEED
    band: tuple = irregularity.DEFAULT_BAND
    psd_k: float = irregularity.DEFAULT_K
    profile_csv: str | None = None
    integrator: integrate.Options = field(default_factory=integrate.Options)
    wheel_force_cutoff_hz: float | None = None
    source: str = ""                            # where the case comes from (shown, not hashed)

    def isolator_values(self) -> dict:
        if self.isolator is not None:
            return dict(self.isolator)
        g = groups.shipped().get(self.case)
        Kv, alpha, L, l_hat = g.params
        return {"Kv": Kv, "alpha": alpha, "L": L, "l_hat": l_hat}

    def irregularity_dict(self) -> dict:
        """The irregularity settings (what `compare` keeps the same across cases)."""
        if self.profile_csv:
            return {"profile_csv": str(self.profile_csv),
                    "profile_sha256": _file_sha256(self.profile_csv)}
        return {"class": self.track_class, "seed": self.seed, "band_m": list(self.band),
                "k": self.psd_k}

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("source", None)
        d["spec"] = self.spec.structural()
        d["isolator_values"] = self.isolator_values()
        d["integrator"].pop("progress", None)
        if self.profile_csv:
            d["profile_sha256"] = _file_sha256(self.profile_csv)
        # what else decides the numbers: the generated model (structure + generator sources
        # + SymPy/CasADi versions), the runtime code and the results layout
        d["model_key"] = artefact_key("model", self.spec)[:16]
        d["code"] = code_hash()[:16]
        d["results_version"] = RESULTS_VERSION
        return d

    def key(self) -> str:
        """Hash of the configuration: a stored result with the same key can be reused."""
        return hashlib.sha256(json.dumps(metrics.jsonable(self.to_dict()), sort_keys=True,
                                         default=str).encode()).hexdigest()[:16]


@dataclass
class CaseResult:
    config: dict
    t: np.ndarray
    outputs: dict
    summary: dict
    arrays: dict = field(default_factory=dict)   # x_w, irr_x, irr_eta (m)
    meta: dict = field(default_factory=dict)     # layout, observation points, window

    @property
    def complete(self) -> bool:
        return bool(self.summary.get("complete", False))
