"""The main job: one Table 4 case (or a user isolator) simulated on the default track.

A case run = model (by spec) + isolator parameters + irregularity sample + static equilibrium
+ integration + post-processing (DESIGN.md, "What is reported, and how"). Results go to a
folder a user can open: `summary.json`, `timeseries.npz`, `bands.csv`, and the figures are
drawn by the compare command.
"""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from fstdyn.generated.spec import ModelSpec, RunSpec, run_start, validate_run

from . import groups, integrate, irregularity, metrics, statics
from .model import Model, default_values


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

    def isolator_values(self) -> dict:
        if self.isolator is not None:
            return dict(self.isolator)
        g = groups.shipped().get(self.case)
        Kv, alpha, L, l_hat = g.params
        return {"Kv": Kv, "alpha": alpha, "L": L, "l_hat": l_hat}

    def to_dict(self) -> dict:
        d = asdict(self)
        d["spec"] = self.spec.structural()
        d["isolator_values"] = self.isolator_values()
        d["integrator"].pop("progress", None)
        return d

    def key(self) -> str:
        """Hash of the configuration: a stored result with the same key can be reused."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True, default=str).encode()).hexdigest()[:16]


@dataclass
class CaseResult:
    config: dict
    t: np.ndarray
    outputs: dict
    summary: dict


def parameters(model: Model, cfg: CaseConfig) -> tuple[np.ndarray, dict]:
    """The p vector of a case and a record of the irregularity used."""
    x0 = run_start(cfg.spec, cfg.run)
    knots = model.knots()
    if cfg.profile_csv:
        xs, es = irregularity.load_csv(cfg.profile_csv)
        coef = irregularity.bspline_coefficients(knots, xs, es)
        irr = {"source": str(cfg.profile_csv)}
    else:
        coef, xs, es = irregularity.profile_for_model(knots, cfg.track_class, cfg.seed, cfg.band, cfg.psd_k)
        irr = {"source": f"FRA class {cfg.track_class}", "seed": cfg.seed, "band_m": list(cfg.band),
               "k": cfg.psd_k, "rms_mm": float(np.std(es) * 1e3)}
    vals = {**default_values(), **cfg.overrides, **cfg.isolator_values(),
            "v": cfg.run.speed, "x_front0": x0, "eta_coef": coef}
    return model.parameters(vals), irr


def _window(model: Model, cfg: CaseConfig, t: np.ndarray, p: np.ndarray) -> metrics.Window:
    lay = model.layout
    xw = np.array([model.wheel_positions(p, ti) for ti in t])
    o = lay["observed_slab"] * lay["slab_length"]
    return metrics.analysis_window(t, xw[:, 0], xw[:, -1], o, o + lay["slab_length"], lay["slab_length"])


def post_process(model: Model, cfg: CaseConfig, t: np.ndarray, out: dict, p: np.ndarray) -> dict:
    """The reported quantities of one case (DESIGN.md, "What is reported, and how")."""
    lay = model.layout
    fs = 1.0 / cfg.integrator.dt_out
    w = _window(model, cfg, t, p).slice
    pts = list(lay["slab_points"])
    mid = pts.index(min(pts, key=lambda x: abs(x - lay["slab_length"] / 2)))
    iso = lay["isolator_positions"]
    k_iso = int(np.argmin(np.abs(np.asarray(iso) - lay["slab_length"] / 2)))
    Z_r, Z_s, A_s = out["Z_r"][w], out["Z_s"][w], out["A_s"][w]
    P_w, F_iso, F_tot = out["P_w"][w], out["F_iso"][w], out["F_iso_total"][w]
    P0 = model.static_wheel_load({**default_values(), **cfg.overrides})
    bands = metrics.third_octave_bands(1.0, 200.0)
    val = metrics.val_db(metrics.band_rms(A_s[:, mid], fs, bands))
    F_band = metrics.band_rms(F_iso[:, k_iso], fs, bands)
    F_tot_band = metrics.band_rms(F_tot[:, 0], fs, bands)
    vz = metrics.vlz(A_s[:, mid], fs, bands)
    summary = {
        "window_s": [float(t[w][0]), float(t[w][-1])],
        "max_rail_mid_mm": metrics.max_abs(Z_r[:, mid]) * 1e3,
        "max_rail_slab_mm": metrics.max_abs(Z_r) * 1e3,
        "max_slab_mid_mm": metrics.max_abs(Z_s[:, mid]) * 1e3,
        "max_slab_slab_mm": metrics.max_abs(Z_s) * 1e3,
        "max_wheel_force_kN": float(np.max(P_w)) / 1e3,
        "min_wheel_force_kN": float(np.min(P_w)) / 1e3,
        "static_wheel_load_kN": P0 / 1e3,
        "wheel_load_reduction": metrics.wheel_load_reduction(P_w.T, P0, cfg.wheel_force_cutoff_hz, fs),
        "slab_acc_rms_m_s2": float(np.std(A_s[:, mid])),
        "VLz_dB": vz.overall_db,
        "max_isolator_force_kN": float(np.max(F_iso[:, k_iso])) / 1e3,
        "bands_hz": bands.nominal.tolist(),
        "VAL_dB": np.asarray(val).tolist(),
        "isolator_force_band_N": F_band.tolist(),
        "slab_support_force_band_N": F_tot_band.tolist(),
        "resonance_band_hz": metrics.resonance_band((bands.nominal, val)),
        "observed": {"slab": lay["observed_slab"], "point_m": pts[mid], "isolator_m": iso[k_iso]},
    }
    summary["safety"] = metrics.safety_checks(summary["max_slab_slab_mm"], summary["max_rail_slab_mm"],
                                              summary["wheel_load_reduction"])
    return summary


def run_case(cfg: CaseConfig, model: Model | None = None, log=print) -> CaseResult:
    """Simulate one case end to end; raises StaticError / IntegrationError with their cause."""
    validate_run(cfg.spec, cfg.run)
    t0 = time.perf_counter()
    model = model or Model.load(cfg.spec)
    t_load = time.perf_counter() - t0
    p, irr = parameters(model, cfg)
    t1 = time.perf_counter()
    st = statics.solve(model, p, t0=0.0)
    t_static = time.perf_counter() - t1
    log(f"  static equilibrium: {st.iterations} Newton iterations, wheel loads "
        f"{st.wheel_forces.min() / 1e3:.2f}–{st.wheel_forces.max() / 1e3:.2f} kN ({t_static:.1f} s)")
    res = integrate.simulate(model, p, st.x, 0.0, cfg.run.duration, cfg.integrator)
    if res.failure:
        log(f"  WARNING: {res.failure}")
    t2 = time.perf_counter()
    summary = post_process(model, cfg, res.t, res.outputs, p) if not res.failure else {}
    summary.update({"case": cfg.case, "isolator": cfg.isolator_values(), "irregularity": irr,
                    "integrator": {"method": cfg.integrator.method, "stats": res.stats,
                                   "failure": res.failure},
                    "timing_s": {"model_load": t_load, "static": t_static, "integration": res.wall,
                                 "post_processing": time.perf_counter() - t2,
                                 "per_simulated_second": res.wall / cfg.run.duration},
                    "key": cfg.key()})
    return CaseResult(config=cfg.to_dict(), t=res.t, outputs=res.outputs, summary=summary)


def save(result: CaseResult, folder: Path) -> Path:
    """Write summary.json, timeseries.npz (with the units) and bands.csv into `folder`."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "summary.json").write_text(json.dumps(metrics._jsonable(
        {"config": result.config, **result.summary}), indent=2))
    units = {"t": "s", "Z_r": "m", "Z_s": "m", "A_s": "m/s^2", "P_w": "N", "dz": "m",
             "F_iso": "N", "F_iso_total": "N"}
    np.savez_compressed(folder / "timeseries.npz", t=result.t, units=json.dumps(units),
                        **result.outputs)
    s = result.summary
    if "bands_hz" in s:
        rows = ["band_hz,VAL_dB,isolator_force_rms_N,slab_support_force_rms_N"]
        rows += [f"{f:g},{v:.3f},{a:.3f},{b:.3f}" for f, v, a, b in
                 zip(s["bands_hz"], s["VAL_dB"], s["isolator_force_band_N"], s["slab_support_force_band_N"])]
        (folder / "bands.csv").write_text("\n".join(rows) + "\n")
    return folder


def load_saved(folder: Path) -> CaseResult | None:
    """A saved case (summary and time series), or None if absent or incomplete."""
    try:
        d = json.loads((folder / "summary.json").read_text())
        with np.load(folder / "timeseries.npz") as z:
            outputs = {k: z[k] for k in z.files if k not in ("t", "units")}
            t = z["t"]
    except (OSError, ValueError, KeyError):
        return None
    config = d.pop("config")
    return CaseResult(config=config, t=t, outputs=outputs, summary=d)
