"""Dynamic track design with Ipopt: minimise the slab acceleration energy in chosen 1/3-octave
bands at the observed slab's mid-point, for one irregularity seed, subject to the safety
limits (max slab and rail displacement, wheel-load reduction). See :class:`DynamicProblem` and
:class:`DynamicEvaluator` for how the objective and the maxima are made smooth and how the
exact gradients are obtained (forward sensitivities).
"""
from __future__ import annotations

import pickle
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import casadi as ca
import numpy as np

from fstdyn.generated.spec import ModelSpec, RunSpec, validate_run
from fstdyn.runtime.case import config as case_config
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.core import integrate, irregularity, metrics, processes, statics
from fstdyn.runtime.core.buffers import BufferCall
from fstdyn.runtime.core.groups import KN_PER_MM, MM
from fstdyn.runtime.core.isolator import isolator_functions
from fstdyn.runtime.core.threads import single_blas_thread
from fstdyn.runtime.errors import InputError
from fstdyn.runtime.optimize.design import (
    NLP_SCALE,
    USER,
    VARIABLES,
    Design,
    OptimizeError,
    fmt_design,
    fmt_free,
    group_values,
    user_value,
)
from fstdyn.runtime.optimize.ipopt import IterationPrinter, ipopt_options, violation

# ============================================================================== dynamic design
A_REF = metrics.A_REF
#: objective signals: name -> (output, level reference, unit of the level)
QUANTITIES = {"slab_acceleration": ("A_s", A_REF, "dB re 1e-6 m/s^2"),
              "support_force": ("F_iso_total", 1.0, "dB re 1 N")}


#: The integrators the dynamic design's forward sensitivities run on (DynamicProblem.method).
METHODS = ("zhai", "cvodes")


class EvaluationError(RuntimeError):
    """A design the coupled simulation cannot evaluate (no usable static equilibrium, or the
    integrator failed); the optimiser sees NaN and cuts its step back."""


@dataclass
class DynamicProblem:
    """The dynamic design NLP on one model spec, run and irregularity sample (SI units).

    Objective: the slab acceleration energy at the observed slab's output point `point`
    (default: its mid-point) in the 1/3-octave `bands` (default 8, 10, 12.5 Hz), within the
    analysis window, as a level: J = 10 log10(sum_b a_rms,b^2 / a_ref^2) dB (the combined
    8–12.5 Hz VAL); with quantity = "support_force" the same for the observed slab's total
    supporting force (dB re 1 N). The band energy is a quadratic form of the sampled acceleration through the
    window's DFT rows of the bins in the bands (brick-wall bands, exactly as
    metrics.band_rms), a constant matrix product inside the CasADi graph: smooth.

    Constraints: KS aggregates (rho = `ks_rho`, on values normalised by their limit) of
    |slab displacement| and |rail displacement| over the observed slab's output points and the
    window's samples, and of the wheel-load reduction (P0 - P)/P0 over every wheel and sample:
    KS(v) = max(v) + ln(sum exp(rho (v - max v))) / rho, an upper bound of the sampled maximum
    by at most ln(n)/rho, each <= 1. Plus the static guard K(x_j) >= K_min over
    [-guard_limit, guard_limit] (no snap-through designs, exact, cheap).
    """
    design: Design
    spec: ModelSpec
    run: RunSpec
    overrides: dict = field(default_factory=dict)      # SI physical parameters (track.toml names)
    track_class: int = 5
    seed: int = irregularity.DEFAULT_SEED
    band_m: tuple = irregularity.DEFAULT_BAND
    psd_k: float = irregularity.DEFAULT_K
    window: tuple | None = None         # (t_start, t_end) s; None: the standard analysis window
    bands: tuple = metrics.REPORT_BANDS
    point: int | None = None            # index into slab_points; None: the mid-point
    quantity: str = "slab_acceleration"  # or "support_force" (observed slab's total force)
    slab_limit: float = 3.0 * MM
    rail_limit: float = 4.0 * MM
    wlr_limit: float = 0.65
    ks_rho: float = 1000.0
    K_min: float = 1.0 * KN_PER_MM
    guard_limit: float = 3.0 * MM
    guard_grid: int = 31
    method: str = "zhai"                # or "cvodes" (BDF, functional iteration, rtol/atol)
    dt: float | None = None             # Zhai's step (s); None: the model's stable step
    rtol: float = 1e-6                  # CVODES only
    atol: float = 1e-9                  # CVODES only
    dt_out: float = 5e-4
    max_iter: int = 40
    tol: float = 1e-5
    acceptable_tol: float = 1e-3
    ipopt_options: dict = field(default_factory=dict)

    def case_config(self, values: dict | None = None, name: str = "design") -> case_config.CaseConfig:
        v = values or self.design.values([self.design.start[n] for n in self.design.names])
        return case_config.CaseConfig(case=name, isolator=dict(v), overrides=dict(self.overrides),
                                     spec=self.spec, run=self.run, track_class=self.track_class,
                                     seed=self.seed, band=tuple(self.band_m), psd_k=self.psd_k)


@dataclass
class DynamicEval:
    """One evaluation: objective (dB), constraint values (normalised KS), and if asked their
    gradients with respect to the scaled design variables."""
    w: np.ndarray
    values: dict
    f: float
    g: np.ndarray                      # [slab, rail, wheel-load] KS / limit
    true_max: np.ndarray               # the sampled maxima / limit
    df: np.ndarray | None = None
    dg: np.ndarray | None = None       # (3, n_design)
    wall: float = 0.0
    static_iterations: int = 0
    nsteps: int = 0
    outputs: dict | None = None        # window outputs (nominal) when kept


def _ks(v: ca.MX, rho: float) -> ca.MX:
    m = ca.mmax(v)
    return m + ca.log(ca.sum1(ca.exp(rho * (v - m)))) / rho


class SampleCall:
    """Call an outputs function (or its forward derivative) sample by sample through a
    zero-copy buffer: inputs t, x, p (and the seeds x_dot, p_dot), outputs stacked per sample."""

    def __init__(self, f: ca.Function, nx: int, npar: int, names=None, forward: bool = False):
        self.f = f
        self.forward = forward
        self.names = list(names or f.name_out())
        self.tin, self.x, self.p = np.zeros(1), np.zeros(nx), np.zeros(npar)
        self.sx, self.sp = np.zeros(nx), np.zeros(npar)
        ins = {"t": self.tin, "x": self.x, "p": self.p}
        if forward:
            ins.update({"fwd_x": self.sx, "fwd_p": self.sp})
        self.call = BufferCall(f, ins)
        self.res = self.call.res

    def __call__(self, t, X, p, S=None, dp=None) -> dict:
        self.p[:] = p
        if self.forward:
            self.sp[:] = dp
        out = [np.empty((r.size, len(t))) for r in self.res]
        for k in range(len(t)):
            self.tin[0] = t[k]
            self.x[:] = X[:, k]
            if self.forward:
                self.sx[:] = S[:, k]
            self.call()
            for o, r in zip(out, self.res):
                o[:, k] = r
        return dict(zip(self.names, out))


class DynamicEvaluator:
    """Simulates a design and differentiates the result exactly (forward sensitivities).

    Per design w (scaled free variables): p(w); the static equilibrium by statics.solve
    (Newton, snap-through refused) and its sensitivity from the implicit function theorem,
    dz0/dw = -(da/dz)^-1 da/dp E (exact Jacobian, and the model's forward-mode derivative
    fwd1_ode); then the sensitivity-augmented system

        x' = f(t, x, p),   S_j' = (df/dx) S_j + (df/dp) E_j,   S_j(0) = dx0/dw_j

    integrated by Zhai's method (method = "zhai", the default) or by CVODES. Zhai's steps are
    linear in the accelerations, so the same steps on the augmented second-order system
    (displacements [X; S_X,j], velocities [V; S_V,j], accelerations [a; S_a,j]) give the exact
    derivatives of Zhai's solution itself: the gradient is that of the objective Ipopt sees,
    to round-off. The accelerations' derivatives come from the model's compiled ode_jvp (the
    ode and its derivative along the states and the isolator parameters in one call), and the
    steps run in the library's compiled loop zhai_sens_steps (integrate.ZhaiLoop.sensitivities;
    the NumPy loop without it, to the same bits). CVODES
    runs BDF with functional iteration on the same augmented ODE (no Jacobian formed, the
    error test on x and S alike), its right-hand side the compiled ode and fwd1_ode.
    Outputs and their sensitivities on the window from the outputs function and its forward
    derivative; objective and constraints by a CasADi function of the window's outputs (DFT
    band energy, KS maxima) and its exact Jacobian (reverse mode), chained to dY/dw.
    """

    def __init__(self, prob: DynamicProblem, model=None, log: Callable[[str], None] | None = None):
        self.prob = prob
        self.log = log or (lambda m: None)
        if prob.quantity not in QUANTITIES:
            raise InputError("objective quantity", prob.quantity, " or ".join(QUANTITIES))
        if prob.window is None:
            case_run.check_run(prob.spec, prob.run)      # the run covers the analysis window
        else:
            validate_run(prob.spec, prob.run)              # the wheels stay on the rail
        if model is None:
            model, _ = case_run.load_model(prob.spec, self.log)
        self.model = m = model
        self.names = prob.design.names
        if not self.names:
            raise InputError("design", "no free variable", "at least one of Kv, alpha, L, l_hat "
                             "with bounds")
        cfg = prob.case_config()
        self.p_base, self.irregularity, _ = case_run.parameters(m, cfg)
        self.P0 = m.static_wheel_load(case_run.parameter_values(cfg))
        blocks = m.parameter_blocks
        self.E = np.zeros((m.n_p, len(self.names)))
        for j, n in enumerate(self.names):
            self.E[blocks[n].start, j] = NLP_SCALE[n]
        n_out = int(round(prob.run.duration / prob.dt_out))
        self.t = np.arange(n_out + 1) * prob.dt_out
        self._window()
        self._phi = self._objective_function()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # CVODES differentiates the ode through CasADi: the library with fwd1_ode
            self._ode = m.fast("ode", derivatives=prob.method == "cvodes")
            self._out = m.fast("outputs")
        self.compiled = isinstance(self._ode, ca.Function) and self._ode.is_a("External")
        self._ode_fwd = self._forward(self._ode, "ode") if prob.method == "cvodes" else None
        self._integ: dict[bool, ca.Function] = {}
        self._zhai: dict = {}
        self._cache: dict[bytes, DynamicEval] = {}
        self.n_sim = {"nominal": 0, "sensitivity": 0}
        self.sim_wall = {"nominal": 0.0, "sensitivity": 0.0}
        self.interrupted = False                # a Ctrl-C during solve_dynamic's Ipopt run
        self.ctrl_c = None                      # its case_run.interrupts_noted, while it runs

    # --- set-up --------------------------------------------------------------------------
    def _forward(self, fn: ca.Function, name: str) -> ca.Function:
        """fn's exact forward derivative. For a compiled (External) function the library's
        fwd1_<name>, loaded so that CasADi can build (never evaluate) the Jacobian objects an
        integrator creates at init."""
        if fn.is_a("External"):
            lib = str(self.model.library_of(f"fwd1_{name}"))
            return ca.external(f"fwd1_{name}", lib, {"enable_fd": True})
        return fn.forward(1)

    def _window(self) -> None:
        m, prob = self.model, self.prob
        lay = m.layout
        pts = [float(x) for x in lay.slab_points]
        Ls = float(lay.slab_length)
        self.point = (pts.index(min(pts, key=lambda x: abs(x - Ls / 2))) if prob.point is None
                      else int(prob.point))
        if not 0 <= self.point < len(pts):
            raise InputError("objective point", prob.point, f"an index 0..{len(pts) - 1} into "
                             f"the slab output points {pts}")
        if prob.window is None:
            xw = case_run.wheel_positions(m, self.p_base, self.t)
            o = lay.observed_slab * Ls
            win = metrics.analysis_window(self.t, xw[:, 0], xw[:, -1], o, o + Ls, Ls)
            i0, i1 = win.start, win.stop
            self.window_note = ("standard analysis window" + (" (cut at t = 0: the train starts "
                                "inside it)" if i0 == 0 else ""))
        else:
            a, b = prob.window
            if not (0 <= a < b <= self.t[-1] + 1e-12):
                raise InputError("window", list(prob.window), f"0 <= start < end <= duration "
                                 f"{self.t[-1]:g} s")
            i0 = int(np.searchsorted(self.t, a - 1e-12))
            i1 = int(np.searchsorted(self.t, b + 1e-12))
            self.window_note = "custom window"
        self.win = slice(i0, i1)
        self.n_win = i1 - i0
        if self.n_win < 16:
            raise InputError("window", [self.t[i0], self.t[min(i1, len(self.t) - 1)]],
                             "at least 16 output samples")

    def band_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
        """(C, S, c): DFT rows (cos, sin) of the window's bins inside the objective bands and
        their one-sided weights c_k / N^2, so that the band mean square is
        sum_k c_k/N^2 ((C a)_k^2 + (S a)_k^2), exactly metrics.band_rms(...)^2 summed."""
        N = self.n_win
        fs = 1.0 / self.prob.dt_out
        b = metrics.third_octave_bands(min(self.prob.bands), max(self.prob.bands))
        f = np.fft.rfftfreq(N, 1.0 / fs)
        ks, per_band = [], []
        for fb in self.prob.bands:
            j = b.index(fb)
            sel = np.flatnonzero((f >= b.lower[j]) & (f < b.upper[j]))
            per_band.append((float(fb), int(sel.size)))
            ks.extend(sel.tolist())
        ks = np.array(sorted(set(ks)), int)
        if ks.size == 0:
            raise InputError("window", self.n_win * self.prob.dt_out, "long enough for the "
                             f"objective bands {list(self.prob.bands)} Hz to hold FFT bins")
        n = np.arange(N)
        ang = 2 * np.pi * np.outer(ks, n) / N
        c = np.where((ks == 0) | ((N % 2 == 0) & (ks == N // 2)), 1.0, 2.0) / N ** 2
        return np.cos(ang), np.sin(ang), c, per_band

    def _objective_function(self) -> ca.Function:
        prob, lay = self.prob, self.model.layout
        n_pts, n_w, N = len(lay.slab_points), lay.n_wheels, self.n_win
        C, S, c, self.bins_per_band = self.band_matrices()
        a = ca.MX.sym("a", 1, N)
        Zs = ca.MX.sym("Z_s", n_pts, N)
        Zr = ca.MX.sym("Z_r", n_pts, N)
        Pw = ca.MX.sym("P_w", n_w, N)
        ms = ca.mtimes(ca.DM(C), a.T) ** 2 + ca.mtimes(ca.DM(S), a.T) ** 2
        energy = ca.dot(ca.DM(c), ms)
        ref = A_REF if prob.quantity == "slab_acceleration" else 1.0
        J = 10.0 * ca.log10(energy / ref ** 2)
        rho = prob.ks_rho
        vs = ca.vertcat(ca.vec(Zs), -ca.vec(Zs)) / prob.slab_limit
        vr = ca.vertcat(ca.vec(Zr), -ca.vec(Zr)) / prob.rail_limit
        vw = ca.vec((self.P0 - Pw) / self.P0) / prob.wlr_limit
        out = ca.vertcat(J, _ks(vs, rho), _ks(vr, rho), _ks(vw, rho))
        true = ca.vertcat(ca.mmax(vs), ca.mmax(vr), ca.mmax(vw))
        ins = [a, Zs, Zr, Pw]
        jac = [ca.jacobian(out, v) for v in ins]
        return ca.Function("phi", ins, [out, true, *jac], ["a", "Z_s", "Z_r", "P_w"],
                           ["out", "true_max", "d_a", "d_Z_s", "d_Z_r", "d_P_w"])

    def _integrator(self, sens: bool) -> ca.Function:
        if sens in self._integ:
            return self._integ[sens]
        m, prob = self.model, self.prob
        nx, nd = m.n_x, len(self.names)
        t = ca.MX.sym("t")
        P = ca.MX.sym("p", m.n_p)
        grid = self.t[1:]
        if not sens:
            x = ca.MX.sym("x", nx)
            dae = {"x": x, "t": t, "p": P, "ode": self._ode(t, x, P)}
        else:
            X = ca.MX.sym("X", nx * (1 + nd))
            x = X[:nx]
            fx = self._ode(t, x, P)
            cols = [self._ode_fwd(t, x, P, fx, 0, X[nx * (1 + j): nx * (2 + j)], ca.DM(self.E[:, j]))
                    for j in range(nd)]
            dae = {"x": X, "t": t, "p": P, "ode": ca.vertcat(fx, *cols)}
        opts = {"reltol": prob.rtol, "abstol": prob.atol, "max_num_steps": 10 ** 7,
                "nonlinear_solver_iteration": "functional"}
        self._integ[sens] = ca.integrator("opt_sens" if sens else "opt_nom", "cvodes", dae, 0.0,
                                          grid, opts)
        return self._integ[sens]

    def zhai_step(self, x0: np.ndarray, p: np.ndarray) -> float:
        """Zhai's step (s): the problem's dt, or the model's stable step at the first design
        evaluated (integrate.zhai_dt: set by the rail and wheel modes, which the isolator
        design does not move)."""
        if "dt" not in self._zhai:
            self._zhai["dt"] = self.prob.dt or integrate.zhai_dt(self.model, p, x0, self.prob.dt_out)
            self.log(f"dynamic design: Zhai's method at dt = {self._zhai['dt']:.4g} s"
                     + ("" if self.prob.dt else " (the model's stable step)")
                     + '; [integrator] rtol and atol apply to method = "cvodes" only')
        return self._zhai["dt"]

    def _zhai_states(self, x0: np.ndarray, p: np.ndarray, S0: np.ndarray | None = None):
        """(states at the output times self.t[1:] as columns, laid out as the CVODES
        integrator's [x; S_1; ...; S_k] if S0 (dx0/dw, n_x × k) is given; Zhai steps)."""
        m, nd = self.model, self.model.n_dof
        dt = self.zhai_step(x0, p)
        every = int(round(self.prob.dt_out / dt))
        n_steps = (len(self.t) - 1) * every
        if S0 is None:
            loop = integrate.ZhaiLoop.of(m, p) or integrate.zhai_chunk
            X = loop(integrate.zhai_accelerations(m, p), x0, None, 0.0, n_steps, dt, every, True)[3]
        else:
            k = S0.shape[1]
            xa = np.concatenate([x0[:nd], S0[:nd].T.ravel(), x0[nd:], S0[nd:].T.ravel()])
            loop = integrate.ZhaiLoop.sensitivities(m, p, self.E) or integrate.zhai_chunk
            acc = integrate.zhai_sensitivity_accelerations(m, p, self.E)
            Xa = loop(acc, xa, None, 0.0, n_steps, dt, every, True)[3]
            # rows [X; S_X,1..k; V; S_V,1..k] -> [X; V; S_X,1; S_V,1; ...]
            X = Xa.reshape(2, 1 + k, nd, -1).transpose(1, 0, 2, 3).reshape(2 * nd * (1 + k), -1)
        if not np.all(np.isfinite(X)):
            raise EvaluationError(f"Zhai's method diverged at dt = {dt:.4g} s (non-finite state)")
        return X, n_steps

    # --- evaluation ------------------------------------------------------------------------
    def p_of(self, w) -> np.ndarray:
        p = self.p_base.copy()
        vals = self.prob.design.unscaled(w)
        for n in VARIABLES:
            p[self.model.parameter_blocks[n].start] = vals[n]
        return p

    def static(self, p: np.ndarray):
        try:
            return statics.solve(self.model, p, t0=0.0, P0=self.P0)
        except statics.StaticError as exc:
            raise EvaluationError(str(exc)) from None

    def static_sensitivity(self, x0: np.ndarray, p: np.ndarray) -> np.ndarray:
        """dx0/dw (n_x × n_design): velocities 0, displacements by the implicit function theorem."""
        m = self.model
        nd, nx = m.n_dof, m.n_x
        Jz = m.ode_jacobian(0.0, x0, p, np.arange(nd))[nd:]
        jvp = m.jvp("ode")
        S0 = np.zeros((nx, len(self.names)))
        for j in range(len(self.names)):
            ap = np.array(jvp(0.0, x0, p, np.zeros(nx), self.E[:, j])[1]).ravel()[nd:]
            S0[:nd, j] = -np.linalg.solve(Jz, ap)
        return S0

    def _outputs(self, X: np.ndarray, p: np.ndarray) -> dict:
        """The outputs at the window's samples (columns of X): the compiled function called
        through a zero-copy buffer, sample by sample (a CasADi map copies p per column)."""
        if not hasattr(self, "_out_buf"):
            self._out_buf = SampleCall(self._out, self.model.n_x, self.model.n_p)
        return self._out_buf(self.t[self.win], X, p)

    def _outputs_fwd(self, X: np.ndarray, S: np.ndarray, p: np.ndarray, j: int) -> dict:
        """Forward derivatives of the outputs along (S, E_j) at the window's samples: the
        outputs_jvp (Model.jvp: outputs, then fwd_<output>)."""
        if not hasattr(self, "_fwd_buf"):
            self._fwd_buf = SampleCall(self.model.jvp("outputs"), self.model.n_x, self.model.n_p,
                                       forward=True)
        Y = self._fwd_buf(self.t[self.win], X, p, S, self.E[:, j])
        return {n[len("fwd_"):]: v for n, v in Y.items() if n.startswith("fwd_")}

    def _signal(self, Y: dict) -> np.ndarray:
        """The objective's signal (1 × samples): slab acceleration at the point, or the
        observed slab's total supporting force."""
        if self.prob.quantity == "slab_acceleration":
            return Y["A_s"][self.point:self.point + 1, :]
        return Y["F_iso_total"][0:1, :]

    def evaluate(self, w, sens: bool = False, keep_outputs: bool = False) -> DynamicEval:
        """Objective and constraints at w (and their gradients if sens); cached."""
        w = np.asarray(w, float).ravel()
        key = w.tobytes()
        hit = self._cache.get(key)
        if hit is not None and (hit.df is not None or not sens) and (hit.outputs is not None
                                                                     or not keep_outputs):
            return hit
        t0 = time.perf_counter()
        m = self.model
        nx, nd = m.n_x, len(self.names)
        p = self.p_of(w)
        st = self.static(p)
        kind = "sensitivity" if sens else "nominal"
        S0 = self.static_sensitivity(st.x, p) if sens else None
        try:
            if self.prob.method == "zhai":
                xf, nsteps = self._zhai_states(st.x, p, S0)
            else:
                F = self._integrator(sens)
                res = F(x0=np.concatenate([st.x, S0.T.ravel()]) if sens else st.x, p=p)
                xf, nsteps = np.array(res["xf"]), int(F.stats().get("nsteps", 0))
        except RuntimeError as exc:
            raise EvaluationError(f"integration failed: {str(exc).splitlines()[-1][:200]}") from None
        self.n_sim[kind] += 1
        Xall = np.hstack([np.concatenate([st.x, S0.T.ravel()] if sens else [st.x])[:, None], xf])
        Xw = Xall[:, self.win]
        Y = self._outputs(Xw[:nx], p)
        args = [self._signal(Y), Y["Z_s"], Y["Z_r"], Y["P_w"]]
        ph = self._phi(*args)
        out = np.array(ph[0]).ravel()
        true = np.array(ph[1]).ravel()
        ev = DynamicEval(w=w, values=self.prob.design.unscaled(w), f=float(out[0]), g=out[1:],
                         true_max=true, static_iterations=st.iterations, nsteps=nsteps)
        if sens:
            jac = [np.array(J) for J in ph[2:]]        # (4, size of each input), column-major vec
            D = np.zeros((4, nd))
            for j in range(nd):
                dY = self._outputs_fwd(Xw[:nx], Xw[nx * (1 + j): nx * (2 + j)], p, j)
                seeds = [self._signal(dY), dY["Z_s"], dY["Z_r"], dY["P_w"]]
                D[:, j] = sum(Jk @ s.ravel(order="F") for Jk, s in zip(jac, seeds))
            ev.df, ev.dg = D[0], D[1:]
        if keep_outputs:
            ev.outputs = {k: v for k, v in Y.items()}
        ev.wall = time.perf_counter() - t0
        self.sim_wall[kind] += ev.wall
        if len(self._cache) > 64:
            self._cache.clear()
        self._cache[key] = ev
        return ev

    def finite_differences(self, w, h: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
        """Central differences of whole simulations (static solve + integration): (df, dg)."""
        w = np.asarray(w, float).ravel()
        nd = w.size
        df, dg = np.zeros(nd), np.zeros((3, nd))
        for j in range(nd):
            e = np.zeros(nd)
            e[j] = h
            a, b = self.evaluate(w + e), self.evaluate(w - e)
            df[j] = (a.f - b.f) / (2 * h)
            dg[:, j] = (a.g - b.g) / (2 * h)
        return df, dg


def sensitivity_check(ev: DynamicEvaluator, w=None, h: float = 1e-4) -> dict:
    """Forward sensitivities against central finite differences of whole simulations.

    Relative error per function (objective, then each constraint): max_j |S_j - FD_j| /
    max_j |FD_j| (the row's scale, so that a near-zero entry is not divided by itself)."""
    prob = ev.prob
    w = prob.design.scaled(prob.design.values([prob.design.start[n] for n in prob.design.names])) \
        if w is None else np.asarray(w, float)
    t0 = time.perf_counter()
    s = ev.evaluate(w, sens=True)
    t_sens = time.perf_counter() - t0
    t0 = time.perf_counter()
    df, dg = ev.finite_differences(w, h)
    t_fd = time.perf_counter() - t0
    A = np.vstack([s.df, s.dg])
    B = np.vstack([df, dg])
    scale = np.max(np.abs(B), axis=1)
    rel = np.max(np.abs(A - B), axis=1) / np.where(scale > 0, scale, 1.0)
    return {"w": w.tolist(), "names": list(ev.names), "h": h,
            "functions": ["objective", "slab", "rail", "wheel_load"],
            "sensitivity": A.tolist(), "finite_difference": B.tolist(),
            "relative_error": rel.tolist(), "max_relative_error": float(np.max(rel)),
            "wall_sensitivity_s": t_sens, "wall_fd_s": t_fd,
            "values": {"f": s.f, "g": s.g.tolist()}}


# ------------------------------------------------------------------------------ dynamic NLP
def _interrupted(ev: DynamicEvaluator) -> bool:
    """Whether a Ctrl-C came during the solve: the callbacks then return NaN at once and the
    iteration hook stops Ipopt (a KeyboardInterrupt inside a CasADi callback would only fail
    that evaluation, and Ipopt would go on)."""
    return ev.interrupted or bool(getattr(ev.ctrl_c, "seen", False))


class _SimCallback(ca.Callback):
    """[J, g_slab, g_rail, g_wheel](w) from the evaluator; NaN where it cannot evaluate."""

    def __init__(self, ev: DynamicEvaluator, failures: list):
        ca.Callback.__init__(self)
        self.ev, self.failures = ev, failures
        self.nd = len(ev.names)
        self._jac = None
        self.construct("dynamic_design", {"enable_fd": False})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.nd)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(4)

    def eval(self, arg):
        w = np.array(arg[0]).ravel()
        try:
            if not _interrupted(self.ev):
                e = self.ev.evaluate(w)
                return [np.concatenate([[e.f], e.g])]
        except EvaluationError as exc:
            self.failures.append({"w": w.tolist(), "error": str(exc)})
        except KeyboardInterrupt:
            self.ev.interrupted = True
        return [np.full(4, np.nan)]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac = _SimJacobian(self.ev, self.failures, name, opts)
        return self._jac


class _SimJacobian(ca.Callback):
    def __init__(self, ev: DynamicEvaluator, failures: list, name: str, opts: dict):
        ca.Callback.__init__(self)
        self.ev, self.failures = ev, failures
        self.nd = len(ev.names)
        self.construct(name, opts)

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.nd) if i == 0 else ca.Sparsity.dense(4)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(4, self.nd)

    def eval(self, arg):
        w = np.array(arg[0]).ravel()
        try:
            if not _interrupted(self.ev):
                e = self.ev.evaluate(w, sens=True)
                return [np.vstack([e.df[None, :], e.dg])]
        except EvaluationError as exc:
            self.failures.append({"w": w.tolist(), "error": str(exc), "sensitivity": True})
        except KeyboardInterrupt:
            self.ev.interrupted = True
        return [np.full((4, self.nd), np.nan)]


@dataclass
class DynamicResult:
    problem: DynamicProblem
    optimum: dict                   # values (SI), user values, f, g, true maxima, KS margins
    start: dict
    ipopt: dict
    history: list[dict]
    evaluations: dict
    failures: list
    model: dict
    window: dict
    full_model: dict | None = None  # re-simulation with the full default model
    folder: Path | None = None      # where its files were written, and their names
    files: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """Ipopt converged, the optimum is feasible by its sampled (true) maxima and, when
        the full model re-simulated it, safe there."""
        ok = self.success and bool(self.optimum.get("feasible_true"))
        if self.full_model:
            ok = ok and bool(self.full_model["runs"]["optimum"]["safe"])
        return ok

    @property
    def success(self) -> bool:
        return bool(self.ipopt.get("success"))

    def to_dict(self) -> dict:
        pr = self.problem
        return metrics.jsonable({
            "kind": "dynamic", "success": self.success,
            "problem": {"design": pr.design.to_dict(), "spec": pr.spec.structural(),
                        "run": asdict(pr.run), "seed": pr.seed, "track_class": pr.track_class,
                        "bands_hz": list(pr.bands), "window": pr.window,
                        "limits": {"slab_m": pr.slab_limit, "rail_m": pr.rail_limit,
                                   "wheel_load_reduction": pr.wlr_limit},
                        "ks_rho": pr.ks_rho, "K_min_N_m": pr.K_min, "method": pr.method,
                        "dt_s": pr.dt, "rtol": pr.rtol, "atol": pr.atol, "dt_out": pr.dt_out,
                        "overrides": pr.overrides},
            "optimum": self.optimum, "start": self.start, "ipopt": self.ipopt,
            "history": self.history, "evaluations": self.evaluations,
            "failures": self.failures, "model": self.model, "window": self.window,
            "full_model": self.full_model})


def static_guard(design: Design, w: ca.MX, K_min: float, limit: float, n: int):
    """K(x_j) - K_min >= 0 (kN/mm) on a grid over [-limit, limit], as MX of the scaled w."""
    if not any(nm in design.names for nm in ("alpha", "l_hat", "L", "Kv")):
        return None
    _, Kg, _ = isolator_functions()
    v = dict(design.fixed)
    for i, nm in enumerate(design.names):
        v[nm] = w[i] * NLP_SCALE[nm]
    args = [v[nm] for nm in VARIABLES]
    xs = np.linspace(-limit, limit, n | 1)
    return ca.vertcat(*[(Kg(float(x), *args) - K_min) / KN_PER_MM for x in xs])


def describe_evaluation(ev: DynamicEvaluator, e: DynamicEval) -> dict:
    pr = ev.prob
    lim = np.array([pr.slab_limit / MM, pr.rail_limit / MM, pr.wlr_limit])
    return {"values": e.values,
            "values_user": {USER[n][0]: user_value(n, e.values[n]) for n in VARIABLES},
            "objective_dB": e.f,
            "ks": {"slab_mm": e.g[0] * lim[0], "rail_mm": e.g[1] * lim[1],
                   "wheel_load_reduction": e.g[2] * lim[2]},
            "true_max": {"slab_mm": e.true_max[0] * lim[0], "rail_mm": e.true_max[1] * lim[1],
                         "wheel_load_reduction": e.true_max[2] * lim[2]},
            "ks_minus_true_relative": ((e.g - e.true_max) / e.true_max).tolist(),
            "feasible_ks": bool(np.all(e.g <= 1 + 1e-6)),
            "feasible_true": bool(np.all(e.true_max <= 1 + 1e-6))}


@single_blas_thread
def solve_dynamic(prob: DynamicProblem, progress: Callable[[str], None] | None = None,
                  log: Callable[[str], None] | None = None, model=None,
                  evaluator: DynamicEvaluator | None = None) -> DynamicResult:
    """Ipopt on the dynamic design NLP: exact gradients of objective and constraints (forward
    sensitivities), limited-memory BFGS Hessian. One progress line per Ipopt iteration."""
    ev = evaluator or DynamicEvaluator(prob, model=model, log=log)
    dsn = prob.design
    nd = len(dsn.names)
    w = ca.MX.sym("w", nd)
    failures: list = []
    sim = _SimCallback(ev, failures)
    out = sim(w)
    guard = static_guard(dsn, w, prob.K_min, prob.guard_limit, prob.guard_grid)
    g = ca.vertcat(out[1:], guard) if guard is not None else out[1:]
    ng = g.numel()
    lbg = np.concatenate([np.full(3, -np.inf), np.zeros(ng - 3)])
    ubg = np.concatenate([np.ones(3), np.full(ng - 3, np.inf)])
    lbx, ubx = dsn.bounds_scaled()
    w0 = dsn.scaled(dsn.values([dsn.start[n] for n in dsn.names]))
    history: list[dict] = []
    t_start = time.perf_counter()

    def report(k, x, f, gv):
        vv = dsn.unscaled(x)
        viol = violation(gv, lbg, ubg)
        rec = {"iter": k, "objective_dB": f, "g": gv[:3].tolist(), "violation": viol,
               "design": {USER[n][0]: user_value(n, vv[n]) for n in dsn.names},
               "elapsed_s": time.perf_counter() - t_start,
               "simulations": dict(ev.n_sim)}
        history.append(rec)
        if progress:
            d = fmt_free(dsn.names, vv)
            progress(f"iter {k:3d}  J {f:9.4f} dB  slab {gv[0] * prob.slab_limit / MM:6.3f} mm  "
                     f"rail {gv[1] * prob.rail_limit / MM:6.3f} mm  wlr "
                     f"{gv[2] * prob.wlr_limit:5.3f}  viol {viol:8.2e}  {d}  "
                     f"[{rec['elapsed_s']:.0f} s, {ev.n_sim['nominal']}+{ev.n_sim['sensitivity']} sims]")
    ev.interrupted, ev.ctrl_c = False, case_run.interrupts_noted()
    cb = IterationPrinter("dynamic_iter", nd, ng, 0, report, stop=lambda: _interrupted(ev))
    extra = {"hessian_approximation": "limited-memory", "acceptable_tol": prob.acceptable_tol,
             "acceptable_iter": 3, "mu_strategy": "adaptive", **prob.ipopt_options}
    solver = ca.nlpsol("dynamic_design", "ipopt", {"x": w, "f": out[0], "g": g},
                       ipopt_options(prob.max_iter, prob.tol, extra, callback=cb))
    if log:
        log(f"dynamic design: {nd} variables ({', '.join(dsn.names)}), {ng} constraints "
            f"(3 safety KS, {ng - 3} static guard), model {ev.model.n_x} states, window "
            f"{ev.n_win} samples ({ev.window_note})")
    try:
        e0 = ev.evaluate(w0)
    except EvaluationError as exc:
        raise OptimizeError(f"the start design ({fmt_design(dsn.unscaled(w0))}) cannot be "
                            f"evaluated: {exc}") from None
    start = describe_evaluation(ev, e0)
    t0 = time.perf_counter()
    with ev.ctrl_c:
        sol = solver(x0=w0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    if _interrupted(ev):
        raise KeyboardInterrupt
    wall = time.perf_counter() - t0
    st = solver.stats()
    x = np.array(sol["x"]).ravel()
    try:
        e = ev.evaluate(x, keep_outputs=True)
    except EvaluationError as exc:
        raise OptimizeError(f"Ipopt stopped ({st.get('return_status')}) at a design that cannot "
                            f"be evaluated ({fmt_design(dsn.unscaled(x))}): {exc}") from None
    opt = describe_evaluation(ev, e)
    # the objective recomputed with metrics.band_rms (the reporting code) on the same samples
    fs = 1.0 / prob.dt_out
    a = ev._signal(e.outputs)[0]
    ref = QUANTITIES[prob.quantity][1]
    bands = metrics.third_octave_bands(min(prob.bands), max(prob.bands))
    rms = metrics.band_rms(a, fs, bands)
    sel = [bands.index(b) for b in prob.bands]
    opt["objective_check_dB"] = float(10 * np.log10(np.sum(rms[sel] ** 2) / ref ** 2))
    opt["band_levels_dB"] = {str(b): float(metrics.val_db(rms[j], ref)) for b, j in zip(prob.bands, sel)}
    ipopt = {"return_status": st.get("return_status"), "success": bool(st.get("success")),
             "iter_count": int(st.get("iter_count", 0)), "wall_s": wall,
             "wall_min": wall / 60.0, "objective_dB": float(sol["f"])}
    evals = {"simulations": dict(ev.n_sim), "simulation_wall_s": dict(ev.sim_wall),
             "n_failures": len(failures), "method": prob.method,
             "zhai_dt_s": ev._zhai.get("dt") if prob.method == "zhai" else None}
    mdl = {"artefact": ev.model.artefact.path.name if ev.model.artefact.path else None,
           "n_states": ev.model.n_x, "n_rail_modes": ev.model.layout.n_rail_modes,
           "n_slabs": ev.model.layout.n_slabs, "n_cars": ev.model.layout.n_cars,
           "compiled": ev.compiled}
    win = {"t_start_s": float(ev.t[ev.win][0]), "t_end_s": float(ev.t[ev.win][-1]),
           "samples": ev.n_win, "note": ev.window_note, "point_index": ev.point,
           "point_m": float(ev.model.layout.slab_points[ev.point]),
           "bins_per_band": ev.bins_per_band}
    return DynamicResult(problem=prob, optimum=opt, start=start, ipopt=ipopt, history=history,
                         evaluations=evals, failures=failures, model=mdl, window=win)


def _full_model_run(pr: DynamicProblem, spec: ModelSpec, opt, name: str, vals: dict, log) -> dict:
    """One design of full_model_check on the full model: its safety, maxima and band levels."""
    model, _ = case_run.load_model(spec, None)                 # loaded by the parent already
    cfg = case_config.CaseConfig(case=name, isolator=dict(vals), overrides=dict(pr.overrides),
                                 spec=spec, track_class=pr.track_class, seed=pr.seed,
                                 band=tuple(pr.band_m), psd_k=pr.psd_k, integrator=opt)
    r = case_run.run_case(cfg, model=model, log=log)
    s = r.summary
    nominal = np.asarray(s["bands_hz"], float)
    val = np.asarray(s["VAL_dB"], float)
    sel = [int(np.argmin(np.abs(nominal - b))) for b in pr.bands]
    comb = 10 * np.log10(np.sum(10 ** (val[sel] / 10)))
    return {"values": vals, "complete": r.complete, "safety": s.get("safety"),
            "max_slab_mm": s.get("max_slab_slab_mm"), "max_rail_mm": s.get("max_rail_slab_mm"),
            "wheel_load_reduction": s.get("wheel_load_reduction"),
            "VAL_bands_dB": {str(b): float(val[j]) for b, j in zip(pr.bands, sel)},
            "VAL_combined_dB": float(comb), "bands_hz": s["bands_hz"], "VAL_dB": s["VAL_dB"],
            "isolator_force_band_N": s.get("isolator_force_band_N"),
            "slab_support_force_band_N": s.get("slab_support_force_band_N"),
            "max_isolator_force_kN": s.get("max_isolator_force_kN"),
            "resonance_band_hz": s.get("resonance_band_hz"),
            "integration_s": s.get("timing_s", {}).get("integration")}


class FullModelCheck:
    """The full-model check of a dynamic design: the optimum and the reference `cases`
    re-simulated with the full default model (case_run.run_case) on the problem's irregularity
    sample; safety checks, VAL per band and the combined level of the objective bands (from the
    reported band levels), beside each case.

    The cases do not depend on the optimum: used as a context manager around the
    optimisation, the check starts them at once in a forked worker (when there is a core
    besides the optimisation's, and `log` can reach a forked process), and :meth:`finish`
    then simulates the optimum and collects them. Leaving the block early stops the worker.
    Runs that :meth:`finish` starts go side by side, one per usable core, in forked processes
    that share the loaded model.

    >>> with FullModelCheck(prob, ("case1", "case4"), log=print) as check:  # doctest: +SKIP
    ...     res = solve_dynamic(prob)
    ...     check.finish(res)
    """

    def __init__(self, prob: DynamicProblem, cases=("case1", "case4"),
                 spec: ModelSpec | None = None, log: Callable[[str], None] | None = None,
                 integrator=None):
        self.prob, self.cases, self.log = prob, tuple(cases), log
        self.spec = spec or ModelSpec()
        self.opt = integrator or integrate.Options(progress=False)
        try:
            pickle.dumps(log)
            self.workers = processes.usable_cores()
        except Exception:                                      # e.g. a lambda
            self.workers = 1
        self._background: processes.Background | None = None
        self._loaded = False

    def _job(self, name: str, vals: dict):
        return (_full_model_run, (self.prob, self.spec, self.opt, name, vals,
                                  case_run.CaseLog(name, self.log) if self.log else None), {})

    def _load(self) -> None:
        """The default model, and the deferred library its integrator needs, loaded once here
        for every run (the forked runs share them)."""
        if self._loaded:
            return
        self._loaded = True
        model, _ = case_run.load_model(self.spec, self.log)
        if self.opt.method != "zhai":
            try:
                model.library_of("fwd1_ode")
            except LookupError:
                pass                                           # the runs fall back, and say so

    def start(self) -> "FullModelCheck":
        """Load the default model and start the cases in the background (if there is a core
        for them)."""
        self._load()
        if self.cases and self.workers >= 2 and processes.can_fork():
            if self.log:
                self.log(f"full-model check: simulating {', '.join(self.cases)} with the "
                         "default model beside the optimisation ...")
            self._background = processes.Background(
                [self._job(c, group_values(c)) for c in self.cases], self.workers - 1)
        return self

    def finish(self, res: DynamicResult) -> dict:
        """Simulate the optimum (and the cases, if not started), collect the cases: the
        check's record, also set as res.full_model."""
        if self.log:
            todo = ["the optimum", *(() if self._background else self.cases)]
            self.log(f"full-model check: simulating {', '.join(todo)} with the default model ...")
        if self._background is None:
            self._load()
            designs = [("optimum", res.optimum["values"])] + [(c, group_values(c)) for c in self.cases]
            runs = processes.forked_map([self._job(n, v) for n, v in designs], self.workers)
        else:
            fn, args, _ = self._job("optimum", res.optimum["values"])
            runs = [fn(*args), *self._background.results()]
            self._background = None
        out = {"spec": "default" if self.spec == ModelSpec() else self.spec.structural(),
               "runs": dict(zip(("optimum", *self.cases), runs))}
        o = out["runs"]["optimum"]
        o["safe"] = bool(o["complete"] and all(c["ok"] for c in o["safety"]))
        for c in self.cases:
            o[f"VAL_combined_below_{c}"] = bool(o["VAL_combined_dB"] < out["runs"][c]["VAL_combined_dB"])
            o[f"VAL_combined_change_vs_{c}_dB"] = o["VAL_combined_dB"] - out["runs"][c]["VAL_combined_dB"]
        res.full_model = metrics.jsonable(out)
        return res.full_model

    def stop(self) -> None:
        """Stop the background runs (the optimisation failed or was interrupted)."""
        if self._background is not None:
            self._background.stop()
            self._background = None

    def __enter__(self) -> "FullModelCheck":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def full_model_check(res: DynamicResult, cases=("case1", "case4"), spec: ModelSpec | None = None,
                     log: Callable[[str], None] | None = None, integrator=None) -> dict:
    """FullModelCheck(res.problem, ...) after the optimisation: the optimum and `cases`
    re-simulated with the full default model, side by side, one per usable core; the record,
    also set as res.full_model.

    >>> full_model_check(res, ("case1", "case4"))      # doctest: +SKIP
    """
    return FullModelCheck(res.problem, cases, spec, log, integrator).finish(res)
