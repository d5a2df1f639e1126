"""Running one case: parameters, static equilibrium, integration and post-processing.
"""
from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from typing import Callable

import numpy as np

from fstdyn.generated.spec import ModelSpec, RunSpec, run_start, validate_run
from fstdyn.runtime.case.config import UNITS, CaseConfig, CaseResult, RunError
from fstdyn.runtime.core import integrate, irregularity, metrics, statics
from fstdyn.runtime.core.model import Model, artefact_path, default_values, hertz_constant, is_stored
from fstdyn.runtime.core.threads import single_blas_thread
from fstdyn.runtime.errors import InputError


class CaseLog:
    """A log whose lines start with the case's name, so that the stage lines of cases
    simulated in turn or side by side say which case they belong to (picklable when `log` is,
    to reach a forked worker).

    >>> CaseLog("case4", print)("[2/4] static equilibrium")
    case4: [2/4] static equilibrium
    """

    def __init__(self, name: str, log: Callable[[str], None]):
        self.name, self.log = name, log

    def __call__(self, msg: str) -> None:
        self.log(f"{self.name}: {msg}")


# ------------------------------------------------------------------------------ set-up
def required_duration(spec: ModelSpec, run: RunSpec) -> float:
    """Least simulated time (s) for the analysis window: the last wheel one slab length past
    the observed slab (docs/model.md, "What is reported")."""
    o_end = (spec.observed_slab + 1) * spec.slab.length
    back0 = run_start(spec, run) - spec.train_span()
    if run.speed <= 0:
        return math.inf
    return max(0.0, (o_end + spec.slab.length - back0) / run.speed)


def check_run(spec: ModelSpec, run: RunSpec) -> None:
    """SpecError if wheels would leave the rail; InputError if the run is too short to cover
    the analysis window."""
    validate_run(spec, run)
    need = required_duration(spec, run)
    if run.duration < need - 1e-9:
        raise InputError("duration", run.duration,
                         f">= {need:.3f} s at {run.speed * 3.6:g} km/h (a speed given without a "
                         f"duration scales the run's to the same distance): the last wheel must "
                         f"pass one slab length beyond the "
                         f"observed slab (slab {spec.observed_slab}, "
                         f"{spec.observed_slab * spec.slab.length:g}–"
                         f"{(spec.observed_slab + 1) * spec.slab.length:g} m) within the run")


def parameter_values(cfg: CaseConfig) -> dict:
    """Physical parameter values (SI) of a case: track.toml, then overrides, then isolator."""
    over = dict(cfg.overrides)
    if "wheel_radius" in over:
        over["contact"] = hertz_constant(float(over.pop("wheel_radius")))
    return {**default_values(), **over, **cfg.isolator_values(), "v": cfg.run.speed}


def parameters(model: Model, cfg: CaseConfig) -> tuple[np.ndarray, dict, tuple]:
    """The p vector of a case, a record of the irregularity used and its samples (x, eta) in m."""
    x0 = run_start(cfg.spec, cfg.run)
    knots = model.knots()
    if cfg.profile_csv:
        xs, es = irregularity.load_csv(cfg.profile_csv)
        coef = irregularity.bspline_coefficients(knots, xs, es)
        irr = {"source": str(cfg.profile_csv), "rms_mm": float(np.sqrt(np.mean(es ** 2)) * 1e3)}
    else:
        coef, xs, es = irregularity.profile_for_model(knots, cfg.track_class, cfg.seed, cfg.band,
                                                      cfg.psd_k)
        irr = {"source": f"FRA class {cfg.track_class}", "class": cfg.track_class,
               "seed": cfg.seed, "band_m": list(cfg.band), "k": cfg.psd_k,
               "rms_mm": float(np.std(es) * 1e3)}
    vals = {**parameter_values(cfg), "x_front0": x0, "eta_coef": coef}
    return model.parameters(vals), irr, (np.asarray(xs), np.asarray(es))


def wheel_positions(model: Model, p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """x_w(t) (m), shape (len(t), n_wheels): x_front0 + a_j + v t."""
    b = model.parameter_blocks
    a = np.asarray(model.layout.wheel_offsets, float)
    return p[b["x_front0"]][0] + a[None, :] + p[b["v"]][0] * np.asarray(t, float)[:, None]


def layout_meta(model: Model, cfg: CaseConfig, p: np.ndarray) -> dict:
    """What a reader of the results needs to place them: observation points, slab, wheels."""
    lay = model.layout
    pts = [float(x) for x in lay.slab_points]
    L = float(lay.slab_length)
    mid = pts.index(min(pts, key=lambda x: abs(x - L / 2)))
    iso = [float(x) for x in lay.isolator_positions]
    k_iso = int(np.argmin(np.abs(np.asarray(iso) - L / 2)))
    b = model.parameter_blocks
    return {"slab_points_m": pts, "mid_index": mid, "isolator_positions_m": iso,
            "isolator_index": k_iso, "observed_slab": int(lay.observed_slab),
            "observed_slab_start_m": lay.observed_slab * L, "slab_length_m": L,
            "rail_length_m": float(lay.rail_length),
            "wheel_offsets_m": [float(a) for a in lay.wheel_offsets],
            "x_front0_m": float(p[b["x_front0"]][0]), "speed_m_s": float(p[b["v"]][0]),
            "n_wheels": len(lay.wheel_offsets)}


# ------------------------------------------------------------------------------ post-processing
def _nan_if_empty(values, n_bins) -> np.ndarray:
    v = np.asarray(values, float).copy()
    v[np.asarray(n_bins) == 0] = np.nan
    return v


def post_process(model: Model, cfg: CaseConfig, t: np.ndarray, out: dict, p: np.ndarray,
                 complete: bool = True) -> tuple[dict, dict]:
    """The reported quantities of one case (docs/model.md, "What is reported") and the
    layout record (observation points, analysis window).

    With complete=False (a failed integration) the window is cut at the end of the record and
    whatever it holds is evaluated; the summary says so.
    """
    meta = layout_meta(model, cfg, p)
    t = np.asarray(t, float)
    xw = wheel_positions(model, p, t)
    o, L = meta["observed_slab_start_m"], meta["slab_length_m"]
    try:
        win = metrics.analysis_window(t, xw[:, 0], xw[:, -1], o, o + L, L)
        partial = False
    except ValueError:
        if complete:
            raise
        enter = np.flatnonzero(xw[:, 0] >= o - L) if t.size else np.array([], int)
        i0 = int(enter[0]) if enter.size else 0
        win = metrics.Window(i0, t.size, float(t[i0]) if t.size else 0.0,
                             float(t[-1]) if t.size else 0.0)
        partial = True
    meta["window"] = win.to_dict()
    w = win.slice
    n = win.stop - win.start
    summary: dict = {"complete": complete and not partial,
                     "window_s": [win.t_start, win.t_end]}
    if n < 2:
        summary["note"] = "no samples in the analysis window: nothing to evaluate"
        return summary, meta
    mid, k_iso = meta["mid_index"], meta["isolator_index"]
    fs = 1.0 / float(np.median(np.diff(t)))
    Z_r, Z_s, A_s = out["Z_r"][w], out["Z_s"][w], out["A_s"][w]
    P_w, F_iso, F_tot = out["P_w"][w], out["F_iso"][w], out["F_iso_total"][w]
    P0 = model.static_wheel_load(parameter_values(cfg))
    bands = metrics.third_octave_bands(1.0, 200.0)
    n_bins = metrics.band_bin_counts(n, fs, bands)
    val = _nan_if_empty(metrics.val_db(metrics.band_rms(A_s[:, mid], fs, bands)), n_bins)
    F_band = _nan_if_empty(metrics.band_rms(F_iso[:, k_iso], fs, bands), n_bins)
    F_tot_band = _nan_if_empty(metrics.band_rms(F_tot[:, 0], fs, bands), n_bins)
    vz = metrics.vlz(A_s[:, mid], fs, bands)
    wlr_w = np.max(metrics.wheel_load_reduction_history(P_w.T, P0, cfg.wheel_force_cutoff_hz, fs),
                   axis=-1)

    def peak(levels):
        v = np.where(np.isfinite(levels), levels, -np.inf)
        return metrics.resonance_band((bands.nominal, v))

    summary.update({
        "max_rail_mid_mm": metrics.max_abs(Z_r[:, mid]) * 1e3,
        "max_rail_slab_mm": metrics.max_abs(Z_r) * 1e3,
        "max_slab_mid_mm": metrics.max_abs(Z_s[:, mid]) * 1e3,
        "max_slab_slab_mm": metrics.max_abs(Z_s) * 1e3,
        "max_wheel_force_kN": float(np.max(P_w)) / 1e3,
        "min_wheel_force_kN": float(np.min(P_w)) / 1e3,
        "static_wheel_load_kN": P0 / 1e3,
        "wheel_load_reduction": float(np.max(wlr_w)),
        "max_slab_acc_mid_m_s2": metrics.max_abs(A_s[:, mid]),
        "slab_acc_rms_m_s2": float(np.std(A_s[:, mid])),
        "VLz_dB": vz.overall_db,
        "resonance_band_hz": peak(val),
        "resonance_band_force_hz": peak(F_band),
        "max_isolator_force_kN": float(np.max(F_iso[:, k_iso])) / 1e3,
        "max_support_force_total_kN": float(np.max(F_tot[:, 0])) / 1e3,
    })
    summary["units"] = dict(UNITS)
    summary.update({
        "bands_hz": bands.nominal.tolist(),
        "bands": {"nominal_hz": bands.nominal.tolist(), "centre_hz": bands.centre.tolist(),
                  "lower_hz": bands.lower.tolist(), "upper_hz": bands.upper.tolist(),
                  "n_bins": n_bins.tolist()},
        "VAL_dB": val.tolist(),
        "VLz_band_dB": _nan_if_empty(vz.band_db, n_bins).tolist(),
        "isolator_force_band_N": F_band.tolist(),
        "slab_support_force_band_N": F_tot_band.tolist(),
        "per_wheel": {"max_force_kN": (np.max(P_w, axis=0) / 1e3).tolist(),
                      "min_force_kN": (np.min(P_w, axis=0) / 1e3).tolist(),
                      "wheel_load_reduction": wlr_w.tolist()},
        "along_slab": {"x_m": meta["slab_points_m"],
                       "max_rail_mm": (metrics.max_abs(Z_r, axis=0) * 1e3).tolist(),
                       "max_slab_mm": (metrics.max_abs(Z_s, axis=0) * 1e3).tolist(),
                       "max_abs_acc_m_s2": metrics.max_abs(A_s, axis=0).tolist()},
        "observed": {"slab": meta["observed_slab"], "point_m": meta["slab_points_m"][mid],
                     "isolator_m": meta["isolator_positions_m"][k_iso],
                     "slab_start_m": o, "slab_length_m": L},
        "wheel_force_cutoff_hz": cfg.wheel_force_cutoff_hz,
    })
    summary["safety"] = metrics.safety_checks(summary["max_slab_slab_mm"],
                                              summary["max_rail_slab_mm"],
                                              summary["wheel_load_reduction"])
    return summary, meta


# ------------------------------------------------------------------------------ running
def log_stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def load_model(spec: ModelSpec, log=log_stderr) -> tuple[Model, float]:
    """Load (generating on a miss) the model of a spec, with a stage line; (model, seconds)."""
    log = log or (lambda msg: None)
    t0 = time.perf_counter()
    path = artefact_path("model", spec)
    existed = is_stored("model", spec)
    if not existed:
        log(f"[1/4] model: generating {path.name} (first use of this model spec) ...")
    model = Model.load(spec)
    dt = time.perf_counter() - t0
    lay = model.layout
    log(f"[1/4] model: {'loaded' if existed else 'generated'} {path.name} "
        f"({lay.n_rail_modes} rail modes, {lay.n_slabs} slabs, {lay.n_cars} car(s), "
        f"{model.n_x} states) in {dt:.1f} s")
    return model, dt


class interrupts_noted:
    """Whether Ctrl-C (SIGINT) came during the block. CasADi's integrators turn the
    KeyboardInterrupt into a failed step, which must end the command (exit 130), not pass for
    a failed integration. On the way out of the C code CasADi and SUNDIALS print their own
    failure lines ("rhs failed: KeyboardInterrupt", "At t = ..."): stderr is muted from the
    Ctrl-C to the end of the block, so that the command's one line "interrupted" stands alone.
    A no-op outside the main thread or where SIGINT is not Python's default handler (study
    workers ignore it)."""

    def __enter__(self):
        self.seen, self.old, self._stderr = False, None, None
        if threading.current_thread() is threading.main_thread() and \
                signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self.old = signal.signal(signal.SIGINT, self._note)
        return self

    def _note(self, signum, frame):
        if not self.seen:
            self.seen = True
            self._mute()
        signal.default_int_handler(signum, frame)

    def _mute(self) -> None:
        try:
            sys.stderr.flush()
            self._stderr = os.dup(2)
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 2)
            os.close(null)
        except (OSError, ValueError):          # no stderr to mute: nothing to hide either
            self._stderr = None

    def __exit__(self, *exc):
        if self._stderr is not None:
            os.dup2(self._stderr, 2)
            os.close(self._stderr)
        if self.old is not None:
            signal.signal(signal.SIGINT, self.old)
        return False


@single_blas_thread
def run_case(cfg: CaseConfig, model: Model | None = None, log=log_stderr) -> CaseResult:
    """Simulate one case end to end, logging one line per stage with its timing.

    Raises SpecError (wheels leave the rail), InputError (run too short for the analysis
    window), RunError (no usable static equilibrium: failed solve or snap-through). An
    integration failure does not raise: what was computed is kept and post-processed as far as
    it goes (summary["complete"] is False, summary["integrator"]["failure"] says why).
    """
    log = log or (lambda msg: None)
    check_run(cfg.spec, cfg.run)
    if model is None:
        model, t_load = load_model(cfg.spec, log)
    else:
        t_load = 0.0
    name = model.artefact.path.name if model.artefact.path else "model"
    lay = model.layout
    p, irr, (irr_x, irr_eta) = parameters(model, cfg)
    t1 = time.perf_counter()
    P0 = model.static_wheel_load(parameter_values(cfg))
    try:
        st = statics.solve(model, p, t0=0.0, P0=P0)
    except statics.StaticError as exc:
        raise RunError(f"case {cfg.case!r}: {exc}") from None
    t_static = time.perf_counter() - t1
    log(f"[2/4] static equilibrium: {st.iterations} Newton iteration(s), wheel loads "
        f"{st.wheel_forces.min() / 1e3:.2f}–{st.wheel_forces.max() / 1e3:.2f} kN, "
        f"residual {st.residual:.1e} in {t_static:.1f} s")
    opt = cfg.integrator
    log(f"[3/4] integration: {opt.method}, {cfg.run.duration:g} s simulated at "
        f"{cfg.run.speed * 3.6:g} km/h ...")
    with interrupts_noted() as ctrl_c:
        res = integrate.simulate(model, p, st.x, 0.0, cfg.run.duration, opt)
    if ctrl_c.seen:
        raise KeyboardInterrupt
    done = float(res.t[-1] - res.t[0]) if res.t.size else 0.0
    steps = res.stats.get("nsteps")
    rate = f"{res.wall / done:.2f} s per simulated second" if done > 0 else "nothing simulated"
    log(f"[3/4] integration: {done:g} of {cfg.run.duration:g} s in {res.wall:.1f} s ({rate}"
        + (f", {steps} steps" if steps else "") + ")")
    if res.failure:
        log(f"      integration FAILED: {res.failure}")
    t2 = time.perf_counter()
    summary, meta = post_process(model, cfg, res.t, res.outputs, p, complete=res.failure is None)
    t_post = time.perf_counter() - t2
    log(f"[4/4] post-processing: analysis window {summary['window_s'][0]:.3f}–"
        f"{summary['window_s'][1]:.3f} s in {t_post:.1f} s")
    meta["P0_N"] = P0
    summary.update({"case": cfg.case, "source": cfg.source, "isolator": cfg.isolator_values(),
                    "irregularity": irr,
                    "run": {"speed_kmh": cfg.run.speed * 3.6, "duration_s": cfg.run.duration,
                            "x_front0_m": meta["x_front0_m"]},
                    "static": {"iterations": st.iterations, "residual_m_s2": st.residual,
                               "min_eig_1_s2": st.min_eig,
                               "wheel_loads_kN": (st.wheel_forces / 1e3).tolist()},
                    "integrator": {"method": opt.method, "stats": res.stats,
                                   "failure": res.failure, "simulated_s": done},
                    "timing_s": {"model_load": t_load, "static": t_static,
                                 "integration": res.wall, "post_processing": t_post,
                                 "per_simulated_second": res.wall / done if done > 0 else None},
                    "model": {"artefact": name, "n_states": model.n_x,
                              "n_rail_modes": lay.n_rail_modes, "n_slabs": lay.n_slabs,
                              "n_cars": lay.n_cars},
                    "key": cfg.key()})
    arrays = {"x_w": wheel_positions(model, p, res.t), "irr_x": irr_x, "irr_eta": irr_eta}
    return CaseResult(config=cfg.to_dict(), t=res.t, outputs=res.outputs, summary=summary,
                      arrays=arrays, meta=meta)
