"""Time integration of a generated model: CVODES (ODE), IDAS (DAE) and Zhai's explicit method.

All three run the same generated functions. The run is split into chunks: each chunk is one
integrator call over a relative time grid (the chunk's start time is an extra parameter), so
the states stay in memory only for a chunk, progress is reported, and a failure keeps what the
earlier chunks computed.
"""
from __future__ import annotations

import hashlib
import re
import sys
import threading
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from fstdyn.runtime.core import linear
from fstdyn.runtime.core.buffers import BufferCall
from fstdyn.runtime.core.model import Model
from fstdyn.runtime.errors import InputError

METHODS = ("cvodes", "idas", "zhai")

# CVODES: BDF with functional iteration needs no Jacobian; its steps (about 7e-5 s on the
# default model) are limited by accuracy and, at more rail modes, by the iteration's convergence.
CVODES_DEFAULTS = {"nonlinear_solver_iteration": "functional"}
# IDAS: modified Newton with a direct sparse LU of the Newton-matrix approximation compiled with
# the model (generator/newton.py); the contact forces are left out of the error test (they follow
# from the states). Without a compiled library: Newton–GMRES with exact Jacobian–vector products.
# IDAS refactorises only when cj leaves 0.6–1.67 times its last value or an iteration fails
# (every 12–27 ms here); meanwhile the wheels move along the rail modes, so the matrix's contact
# rows and columns age, and the iteration's contraction grows by about 0.024 per ms (make bench,
# "newton_matrix_age"): most steps take two residuals, whichever the approximation (the exact
# matrix gave 1.92 per step at 860 modes). Forcing earlier refactorisations was measured and not
# kept (docs/integrators.md, "Why most steps take two residuals").
# No IDACalcIC: z0 (v_H and the contact forces of x0) is consistent by construction, and x0's
# derivative only seeds the first predictor (the corrector does not use it). From mid-run
# states of the 860-mode model the IC's Newton stopped with IDA_LINESEARCH_FAIL (the matrix
# leaves out the fastener coupling); chunks restarted without it agree with one chunk to
# within the tolerances (tests/test_integrators.py).
IDAS_DEFAULTS = {"newton_scheme": "direct", "linear_solver": "csparse", "suppress_algebraic": True,
                 "calc_ic": False}
IDAS_FALLBACK = {"newton_scheme": "gmres", "use_preconditioner": False, "calc_ic": True}
Z_ATOL = 1.0                     # N, contact forces (outside the error test by default)

# SUNDIALS return flags, in words (cvode.h / ida.h).
_FLAGS = {
    "TOO_MUCH_WORK": "too many internal steps before the next output time (raise max_num_steps)",
    "TOO_MUCH_ACC": "the requested accuracy cannot be met (loosen tolerances)",
    "ERR_FAILURE": "repeated error-test failures (solution not smooth, or tolerances too tight)",
    "CONV_FAILURE": "repeated Newton convergence failures (inconsistent state or bad Jacobian)",
    "LSETUP_FAIL": "the linear solver's setup (factorisation) failed",
    "LSOLVE_FAIL": "the linear solve failed",
    "RHSFUNC_FAIL": "the right-hand side failed (NaN or inf in the model)",
    "RES_FAIL": "the residual failed (NaN or inf in the model)",
    "REP_RES_ERR": "repeated recoverable residual errors",
    "FIRST_RHSFUNC_ERR": "the right-hand side failed at the first call",
}


class IntegrationError(RuntimeError):
    """An integration failed: carries the failure time, the last good state and the flag."""

    def __init__(self, message: str, t: float, x: np.ndarray, flag: str):
        super().__init__(message)
        self.t, self.x, self.flag = t, x, flag


@dataclass
class Options:
    """Integration settings. Tolerances apply to CVODES/IDAS; dt to Zhai's method."""
    method: str = "zhai"          # the fastest within the accuracy bounds (docs/integrators.md)
    rtol: float = 1e-4
    atol: float = 1e-7           # absolute tolerance: IDAS displacements in m (rail modes scaled
                                 # to m by c_r); CVODES every state as it is (m, rad, m kg^0.5)
    atol_v: float = 1e-6         # m/s, IDAS absolute tolerance on velocities (scaled like atol)
    max_order: int = 5           # IDAS BDF order limit
    dt_out: float = 5e-4         # s, output grid (2 kHz)
    chunk: float = 0.25          # s per integrator call (CVODES/IDAS restart at each)
    dt: float | None = None      # s, Zhai step (dt_out a multiple of it); None: zhai_dt's choice
    max_num_steps: int = 100000
    progress: bool = True
    solver_options: dict = field(default_factory=dict)   # passed on to CasADi's integrator

    def check(self) -> "Options":
        """The options themselves, or InputError naming the first one out of range."""
        if self.method not in METHODS:
            raise InputError("method", self.method, f"one of {', '.join(METHODS)}")
        units = {"rtol": "", "atol": "", "atol_v": " (m/s)", "dt_out": " (s)", "chunk": " (s)",
                 "dt": " (s)"}
        for name, unit in units.items():
            v = getattr(self, name)
            if name == "dt" and v is None:
                continue
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InputError(name, v, f"a positive number{unit}")
        if self.rtol >= 1:
            raise InputError("rtol", self.rtol, "0 < rtol < 1 (a relative tolerance; the default "
                             f"{Options().rtol:g})")
        if self.max_order not in (1, 2, 3, 4, 5):
            raise InputError("max_order", self.max_order, "1 to 5 (the BDF order)")
        if (self.method == "zhai" and self.dt is not None
                and abs(self.dt_out / self.dt - round(self.dt_out / self.dt)) > 1e-9):
            raise InputError("dt", self.dt, f"a whole fraction (s) of the output step dt_out = "
                             f"{self.dt_out:g} s (dt_out / dt a whole number); leave dt unset "
                             "for the model's stable step")
        return self


@dataclass
class Result:
    """Outputs on the uniform grid t, integrator statistics, and the final state."""
    t: np.ndarray
    outputs: dict[str, np.ndarray]          # name -> (len(t), size)
    x_end: np.ndarray
    stats: dict = field(default_factory=dict)
    wall: float = 0.0
    failure: str | None = None


def _progress(done: float, total: float, t0: float, enabled: bool) -> None:
    if not enabled:
        return
    frac = min(done / total, 1.0)
    el = time.perf_counter() - t0
    eta = el / frac * (1 - frac) if frac > 0 else float("nan")
    bar = "#" * int(30 * frac)
    sys.stderr.write(f"\r  [{bar:<30s}] {100 * frac:5.1f} %  t = {done:6.3f} s  "
                     f"elapsed {el:6.1f} s  left {eta:6.1f} s")
    if frac >= 1.0:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _flag_words(msg: str) -> str:
    for key, words in _FLAGS.items():
        if key in msg:
            return f"{key}: {words}"
    m = re.search(r"(CV|IDA)_[A-Z_]+", msg)
    return m.group(0) if m else msg.strip().splitlines()[-1][:200]


class Outputs:
    """The (compiled) outputs function called through zero-copy buffers: many states per call
    through the library's outputs_columns (generator/c_loops.py) where it has one, else one
    state at a time (CasADi's map copies the parameter vector for every column: ~10× slower
    here). Either way each state's outputs come from the same compiled `outputs`."""

    def __init__(self, model: Model, p: np.ndarray):
        self.t, self.x, self.p = np.zeros(1), np.zeros(model.n_x), np.array(p, float)
        self.call = BufferCall(model.fast("outputs"), [self.t, self.x, self.p])
        self.names, self.res = self.call.names_out, self.call.res
        try:
            f = model.compiled("outputs_columns")
        except LookupError:                       # no compiled library, or one without it
            self.columns = None
        else:
            self.columns = BufferCall(f, {"p": self.p})
            self.n_columns = f.size2_in(f.index_in("X"))
            edges = np.cumsum([0] + [r.size for r in self.res])
            self.rows = list(zip(edges[:-1], edges[1:]))

    def __call__(self, t: np.ndarray, X: np.ndarray, lay: "IdasLayout | None" = None,
                 vH: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Outputs at times t of the states X (n_x, len(t)); or, with `lay`, of the IDAS
        oracle's states X and first-order velocities vH, joined one column at a time (joining
        whole chunks first copies n_x × n_out numbers: 6 % of IDAS's time at 860 modes)."""
        out = [np.empty((len(t), r.size)) for r in self.res]
        if lay is None and self.columns is not None:
            self._by_columns(t, X, out)
            return dict(zip(self.names, out))
        for k in range(len(t)):
            self.t[0] = t[k]
            if lay is None:
                self.x[:] = X[:, k]
            else:
                lay.fill(self.x, X[:, k], vH[:, k])
            self.call()
            for o, r in zip(out, self.res):
                o[k] = r
        return dict(zip(self.names, out))

    def _by_columns(self, t: np.ndarray, X: np.ndarray, out: list[np.ndarray]) -> None:
        arg, S = self.columns.args, self.n_columns
        Xin = arg["X"].reshape(-1, S, order="F")
        Y = self.columns.res[0].reshape(-1, S, order="F")
        for s0 in range(0, len(t), S):
            k = min(S, len(t) - s0)
            arg["t"][:k] = t[s0:s0 + k]
            Xin[:, :k] = X[:, s0:s0 + k]
            arg["n"][0] = k
            self.columns()
            for o, (a, b) in zip(out, self.rows):
                o[s0:s0 + k] = Y[a:b, :k].T


def sundials_integrator(model: Model, p: np.ndarray, opt: Options, n_out: int):
    """One integrator over a chunk's relative grid; its parameters are (p, chunk start)."""
    tau = ca.MX.sym("tau")
    t_c = ca.MX.sym("t_chunk")
    x = ca.MX.sym("x", model.n_x)
    P = ca.MX.sym("p", model.n_p)
    grid = np.arange(1, n_out + 1) * opt.dt_out
    common = {"reltol": opt.rtol, "abstol": opt.atol, "max_num_steps": opt.max_num_steps,
              **opt.solver_options}
    if opt.method == "cvodes":
        dae = {"x": x, "t": tau, "p": ca.vertcat(P, t_c), "ode": model.fast("ode", derivatives=True)(t_c + tau, x, P)}
        return ca.integrator("cvodes_chunk", "cvodes", dae, 0.0, grid, {**CVODES_DEFAULTS, **common})
    oracle = model.idas_oracle()
    if oracle is not None:
        common.pop("abstol")
        return ca.integrator("idas_chunk", "idas", oracle, 0.0, grid,
                             {**IDAS_DEFAULTS, "abstolv": idas_abstol(model, p, opt),
                              "max_order": opt.max_order, **common})
    z = ca.MX.sym("z", model.n_z)
    ode, alg = model.fast("dae")(t_c + tau, x, z, P)
    dae = {"x": x, "z": z, "t": tau, "p": ca.vertcat(P, t_c), "ode": ode, "alg": alg}
    return ca.integrator("idas_chunk", "idas", dae, 0.0, grid,
                         {**IDAS_FALLBACK, **common})


def idas_abstol(model: Model, p: np.ndarray, opt: Options) -> list[float]:
    """Per-component absolute tolerances in physical units: atol (m) on displacements, atol_v
    (m/s) on velocities, with the mass-normalised rail modes scaled by 1/c_r, so that a rail
    mode's tolerance is atol metres of rail deflection (not atol m kg^0.5: 88× tighter).
    In the oracle's layout (IdasLayout): first-order rail velocities sit in z, before the forces."""
    s = 1.0 / model.dof_scale(p)
    full = np.concatenate([opt.atol * s, opt.atol_v * s])
    lay = IdasLayout(model)
    xr, vH = lay.split(full)
    return np.concatenate([xr, vH, np.full(model.n_z, Z_ATOL)]).tolist()


class IdasLayout:
    """The IDAS oracle's states: rail modes from index kc on are first-order (generator/newton.py),
    so their velocities v_H move from x to z = [v_H; contact forces]."""

    def __init__(self, model: Model):
        nd, N = model.n_dof, model.layout.n_rail_modes
        kc = model.layout.idas_quasi_static_from
        self.h0, self.h1 = nd + kc, nd + N          # v_H is contiguous: rail modes kc..N-1
        self.H = np.arange(self.h0, self.h1)        # positions of v_H in the full state

    @property
    def identity(self) -> bool:
        """True if no rail mode is first-order: the oracle's states are the model's."""
        return self.h0 == self.h1

    def split(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Full states (n_x, ...) -> (oracle x, v_H)."""
        return np.concatenate([X[:self.h0], X[self.h1:]], axis=0), X[self.h0:self.h1]

    def start(self, evaluate: "Outputs", x: np.ndarray, t: float, p: np.ndarray) -> dict:
        """The integrator's arguments from full state x at time t: oracle x0, z0 = [v_H; wheel
        forces of x], p_ext = [p; t]."""
        xr, vH = self.split(x)
        P_w = evaluate(np.array([t]), x.reshape(-1, 1))["P_w"].ravel()
        return {"x0": xr, "z0": np.concatenate([vH, P_w]), "p": np.concatenate([p, [t]])}

    def fill(self, x: np.ndarray, xr: np.ndarray, vH: np.ndarray) -> None:
        """Write one full state x from the oracle's state xr and v_H, in place (slices: this
        runs once per output point)."""
        h0, h1 = self.h0, self.h1
        x[:h0], x[h0:h1], x[h1:] = xr[:h0], vH, xr[h0:]

    def join(self, Xr: np.ndarray, vH: np.ndarray) -> np.ndarray:
        """(oracle x, v_H) -> full states."""
        return np.concatenate([Xr[:self.h0], vH, Xr[self.h0:]], axis=0)


#: CasADi's statistics that count over the integrator's life (its function calls and their
#: timers), not over the last call as SUNDIALS' step counts do.
CUMULATIVE_STATS = ("n_call_", "t_wall_", "t_proc_")


class Buffered:
    """An integrator called through zero-copy buffers: converting its output DM (n_x × n_out,
    17.8 M numbers on the default run) to NumPy would take about 1.5 s."""

    def __init__(self, F: ca.Function):
        self.F = F
        self.call = BufferCall(F)
        self._counted: dict[str, float] = {}

    def __call__(self, args: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, dict]:
        """xf and zf as (n, n_out), and the statistics; raises RuntimeError on failure. xf and zf
        are views of the output buffers, valid until the next call (copying them costs 3 % of
        IDAS's time at 860 modes)."""
        for a in self.call.args.values():
            a[:] = 0.0
        for k, v in args.items():
            self.call.args[k][:] = v
        self.call()
        xf = self.call.out("xf").reshape(self.F.size1_out("xf"), -1, order="F")
        zf = self.call.out("zf")
        zf = zf.reshape(self.F.size1_out("zf"), -1, order="F") if zf.size else np.zeros((0, xf.shape[1]))
        return xf, zf, self._this_call(self.call.stats())

    def _this_call(self, stats: dict) -> dict:
        """The statistics of this call: the cumulative ones less what earlier calls counted."""
        out = dict(stats)
        for k, v in stats.items():
            if k.startswith(CUMULATIVE_STATS) and isinstance(v, (int, float)):
                out[k] = v - self._counted.get(k, 0)
                self._counted[k] = v
        return out


def _add_stats(total: dict, s: dict) -> None:
    for k, v in s.items():
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            total[k] = total.get(k, 0) + v


def zhai_chunk(acc, x: np.ndarray, a_prev, t0: float, n_steps: int, dt: float, every: int,
               first: bool):
    """Zhai's explicit two-step method (psi = phi = 1/2; the first step is Euler-like), in
    NumPy: n_steps of dt seconds from state x at t0 (s); (final state, a, a_old, the states
    after every `every` steps as columns). The reference of the compiled ZhaiLoop, and its
    stand-in when the library has none. a_prev: the accelerations (a, a_old) the previous chunk
    ended with, so that chunks continue the two-step recursion as one run; None at the start
    of a run (a from the state, a_old = a)."""
    nd = len(x) // 2
    X, V = x[:nd].copy(), x[nd:].copy()
    out = []
    a, a_old = _chunk_accelerations(acc, x, t0, a_prev)
    for k in range(n_steps):
        psi = phi = 0.0 if (first and k == 0) else 0.5
        X = X + V * dt + (0.5 + psi) * a * dt * dt - psi * a_old * dt * dt
        V = V + (1 + phi) * a * dt - phi * a_old * dt
        a_old, a = a, acc(t0 + (k + 1) * dt, X, V)
        if (k + 1) % every == 0:
            out.append(np.concatenate([X, V]))
    return np.concatenate([X, V]), a, a_old, np.array(out).T


def _chunk_accelerations(acc, x: np.ndarray, t0: float, a_prev) -> tuple:
    """(a, a_old) at a chunk's start: the previous chunk's, or at a run's start a = a_old = the
    accelerations of state x at t0."""
    if a_prev is not None:
        return a_prev
    nd = len(x) // 2
    a = acc(t0, x[:nd], x[nd:])
    return a, a


class ZhaiLoop:
    """Zhai's steps in the compiled library (generator/zhai.py): zhai_chunk's states, bit for
    bit, without the Python step loop (about 21 µs a step around the right-hand side).

    >>> loop = ZhaiLoop.of(model, p)       # None without a compiled zhai_steps
    """

    def __init__(self, f: ca.Function, p: np.ndarray, fixed: dict | None = None):
        self.call = BufferCall(f, {"p": np.array(p, float), **(fixed or {})})
        self.samples = f.size2_out(0)
        self.n_x = f.size1_out(0)

    @classmethod
    def of(cls, model: Model, p: np.ndarray) -> "ZhaiLoop | None":
        try:
            return cls(model.compiled("zhai_steps"), p)
        except LookupError:
            return None

    @classmethod
    def sensitivities(cls, model: Model, p: np.ndarray, E: np.ndarray) -> "ZhaiLoop | None":
        """The loop of zhai_sens_steps on the system augmented by the sensitivities along the
        parameter directions E (n_p × k; runtime/optimize/dynamic.py); None without it or for
        more directions than it takes."""
        try:
            f = model.compiled("zhai_sens_steps")
        except LookupError:
            return None
        k_max = f.size2_in(f.index_in("fwd_p"))
        if not 1 <= E.shape[1] <= k_max:
            return None
        fwd_p = np.zeros((model.n_p, k_max))
        fwd_p[:, :E.shape[1]] = E
        return cls(f, p, {"fwd_p": fwd_p.ravel(order="F"), "n_dir": np.array([float(E.shape[1])])})

    def __call__(self, acc, x: np.ndarray, a_prev, t0: float, n_steps: int, dt: float,
                 every: int, first: bool, stop=None):
        """As zhai_chunk (same arguments and results); n_steps a multiple of every. None if
        stop() (asked between calls of the library's loop) turned true."""
        arg, res = self.call.args, self.call.res
        n, nd = len(x), len(x) // 2
        arg["x"][:n] = x
        arg["a"][:nd], arg["a_old"][:nd] = _chunk_accelerations(acc, x, t0, a_prev)
        arg["t0"][0], arg["dt"][0], arg["every"][0] = t0, dt, every
        arg["first"][0] = 1.0 if first else 0.0
        n_out = n_steps // every
        out = np.empty((n, n_out), order="F")           # columns contiguous, as the outputs read them
        X = res[0].reshape(self.n_x, self.samples, order="F")
        for s0 in range(0, n_out, self.samples):
            k = min(self.samples, n_out - s0)
            arg["k0"][0], arg["n_samples"][0] = s0 * every, k
            self.call()
            out[:, s0:s0 + k] = X[:n, :k]
            arg["x"][:n] = X[:n, k - 1]
            arg["a"][:], arg["a_old"][:] = res[1], res[2]
            if stop is not None and stop():
                return None
        return out[:, -1].copy(), res[1][:nd].copy(), res[2][:nd].copy(), out


#: Zhai's dt stays within this fraction of the stability limit of the model linearised at its
#: static state (zhai_dt): the Hertz springs stiffen as (P / P0)^(1/3) under the dynamic wheel
#: loads, by 6 % in frequency at 1.4 times the static load, and the rest is margin.
ZHAI_SAFETY = 0.85


def zhai_limit(zeta) -> np.ndarray:
    """The largest omega dt (-) at which Zhai's method (psi = phi = 1/2) stays stable on
    x'' + 2 zeta omega x' + omega^2 x = 0: 2 undamped, 1.81 at zeta = 0.05, falling with damping.
    The bisection is on the spectral radius of the step's 3 × 3 amplification matrix in
    (x, v, a_old) (rounded down to 1e-6)."""
    zeta = np.atleast_1d(np.asarray(zeta, float))
    lo, hi = np.zeros_like(zeta), np.full_like(zeta, 2.0 + 1e-9)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        ok = _zhai_radius(mid, zeta) <= 1.0 + 1e-12
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    return np.floor(lo * 1e6) / 1e6


def _zhai_radius(W: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """Spectral radius of one Zhai step (dt = 1, omega = W) on the damped oscillator."""
    k, c = -W * W, -2 * zeta * W                         # a = k x + c v
    G = np.zeros(W.shape + (3, 3))
    # columns: the step applied to the unit states x, v, a_old (psi = phi = 1/2)
    G[..., 0, 0], G[..., 1, 0], G[..., 2, 0] = 1 + k, 1.5 * k, k
    G[..., 0, 1], G[..., 1, 1], G[..., 2, 1] = 1 + c, 1 + 1.5 * c, c
    G[..., 0, 2], G[..., 1, 2], G[..., 2, 2] = -0.5, -0.5, 0.0
    return np.max(np.abs(np.linalg.eigvals(G)), axis=-1)


#: eigenvalue_limit bisects these highest modes first; their limit bounds which others can matter.
ZHAI_LIMIT_FIRST = 16
#: zhai_limit's smallest value on 0 <= zeta <= 1 (it falls with zeta; tests/test_integrators.py):
#: no mode of frequency omega has a limit below ZHAI_LIMIT_MIN / omega.
ZHAI_LIMIT_MIN = float(zhai_limit(1.0)[0])


def zhai_block(model: Model, p: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """The exact Jacobian of the right-hand side at x0 restricted to the rail modes and the
    wheel coordinates (their states and velocities): the modes that set Zhai's stable step."""
    s, nd = model.dof_slices, model.n_dof
    dofs = np.concatenate([np.arange(s["q"].start, s["q"].stop), linear.car_dofs(model, "wheel")])
    keep = np.concatenate([dofs, dofs + nd])
    return model.ode_jacobian(0.0, x0, p, keep)[keep]


#: zhai_block's four quarters are rounded to this power of two below each quarter's largest
#: entry (2**-20, about 1e-6) before their eigenvalues are found: blocks that differ by round-off
#: (the static states of other seeds or isolators, whose wheel loads are the same) are then one
#: block, whose limit a process finds once (block_limit). The limit moves by less than 1e-6
#: of itself (1.5e-10 on the default model, 7e-8 on the reduced one; tests/test_integrators.py).
BLOCK_BITS = 20
#: block_limit's memory: quantised block's digest -> limit (s), the newest last
_LIMITS: dict[str, float] = {}
_LIMITS_KEPT = 16
_LIMITS_LOCK = threading.Lock()


def quantised(J: np.ndarray) -> np.ndarray:
    """J with each of its four quarters (displacements and velocities, rows and columns) rounded
    to a multiple of 2**-BLOCK_BITS times the quarter's largest entry, rounded up to a power of
    two (so that the rounding is exact)."""
    n = J.shape[0] // 2
    out = np.empty_like(J)
    for rows in (slice(0, n), slice(n, None)):
        for cols in (slice(0, n), slice(n, None)):
            q = J[rows, cols]
            top = float(np.max(np.abs(q))) if q.size else 0.0
            if top == 0.0 or not np.isfinite(top):
                out[rows, cols] = q
                continue
            step = 2.0 ** (np.ceil(np.log2(top)) - BLOCK_BITS)
            out[rows, cols] = np.round(q / step) * step
    return out


def block_key(J: np.ndarray) -> tuple[np.ndarray, str]:
    """(quantised(J), its digest): what block_limit remembers a limit by."""
    Jq = quantised(J)
    return Jq, hashlib.sha1(np.ascontiguousarray(Jq).tobytes()).hexdigest()


def block_limit(J: np.ndarray, key: tuple[np.ndarray, str] | None = None) -> float:
    """eigenvalue_limit of the quantised block J (s), remembered per process: the runs of a
    study or a design find it once. `key`: block_key(J), if already at hand. Thread-safe
    (ZhaiStep calls it from a thread)."""
    Jq, digest = key or block_key(J)
    limit = _LIMITS.get(digest)
    if limit is None:
        limit = eigenvalue_limit(np.linalg.eigvals(Jq))
        with _LIMITS_LOCK:
            _LIMITS[digest] = limit
            while len(_LIMITS) > _LIMITS_KEPT:
                del _LIMITS[next(iter(_LIMITS))]
    return limit


def forget_stability_limits() -> None:
    """Forget the limits block_limit remembers (the next run finds its own again)."""
    _LIMITS.clear()


def eigenvalue_limit(lam: np.ndarray) -> float:
    """min over the eigenvalues lambda of zhai_limit(zeta) / omega (s), each taken as a mode of
    omega = |lambda|, zeta = -Re(lambda) / |lambda| (1 if real). A conjugate pair is one mode,
    and zhai_limit is evaluated only where ZHAI_LIMIT_MIN / omega does not already exceed the
    limit of the highest modes (or the mode grows, zeta < 0): the same minimum, in a fraction of
    the bisections."""
    lam = np.asarray(lam)
    lam = lam[(lam.imag >= 0) & (np.abs(lam) > 0)]
    omega = np.abs(lam)
    zeta = np.where(np.abs(lam.imag) > 0, -lam.real / omega, 1.0)
    top = np.argsort(-omega)[:ZHAI_LIMIT_FIRST]
    best = float(np.min(zhai_limit(zeta[top]) / omega[top]))
    rest = np.setdiff1d(np.flatnonzero((ZHAI_LIMIT_MIN / omega < best) | (zeta < 0)), top)
    if rest.size:
        best = min(best, float(np.min(zhai_limit(zeta[rest]) / omega[rest])))
    return best


def diagonal_limit(J: np.ndarray) -> float:
    """eigenvalue_limit of the block's diagonal: each rail mode and wheel on its own springs and
    dampers (s). A prediction of zhai_stability_limit, exact when the coupling moves no mode
    that sets it."""
    n = J.shape[0] // 2
    k, c = -np.diag(J[n:, :n]), -np.diag(J[n:, n:])       # x'' + c x' + k x = 0 per coordinate
    root = np.sqrt((c * c - 4 * k).astype(complex))
    return eigenvalue_limit(np.concatenate([(-c + root) / 2, (-c - root) / 2]))


def zhai_stability_limit(model: Model, p: np.ndarray, x0: np.ndarray) -> float:
    """The largest stable step of Zhai's method (s) on the model linearised at x0: min over its
    modes of zhai_limit(zeta) / omega.

    The limit is set by the highest rail modes on their fasteners and the wheels on their
    Hertz springs, so the modes are the eigenvalues of zhai_block (eigenvalue_limit).

    >>> zhai_stability_limit(model, p, x0)        # 1.24e-4 s on the default model
    """
    return block_limit(zhai_block(model, p, x0))


def zhai_step_for(limit: float, dt_out: float = 5e-4, safety: float = ZHAI_SAFETY) -> float:
    """The largest dt_out / k (k = 1, 2, ...) within `safety` of a stability limit (s)."""
    return dt_out / int(np.ceil(dt_out / (safety * limit) * (1 - 1e-12)))


def zhai_dt(model: Model, p: np.ndarray, x0: np.ndarray, dt_out: float = 5e-4,
            safety: float = ZHAI_SAFETY) -> float:
    """Zhai's step for a run (s): the largest dt_out / k (k = 1, 2, ...) within `safety` of
    zhai_stability_limit.

    >>> dt = zhai_dt(model, p, x0)          # 1e-4 s on the default model
    """
    return zhai_step_for(zhai_stability_limit(model, p, x0), dt_out, safety)


class ZhaiStep:
    """zhai_dt's step, found beside the run's first steps (or known at once).

    The eigenvalues behind zhai_dt take about 0.35 s on the default model, as long as 0.9 s of
    the run. A process remembers them per block (block_limit): a later run on the same block
    (another seed or isolator of a study, another design) knows its step at once. Otherwise
    they are computed in a thread (NumPy's eigenvalue routine releases the GIL) while the run
    starts with the step diagonal_limit predicts; once they are known the run goes on if the
    step is the same, and starts again from t0 with zhai_dt's step if not. Either way the
    results are those of zhai_dt's step, bit for bit.

    >>> step = ZhaiStep(model, p, x0)      # step.guess: 1e-4 s on the default model
    >>> step.result()                      # zhai_dt's step (s), waiting for it
    """

    def __init__(self, model: Model, p: np.ndarray, x0: np.ndarray, dt_out: float = 5e-4):
        J = zhai_block(model, p, x0)
        key = block_key(J)
        self.limit: float | None = _LIMITS.get(key[1])    # zhai_stability_limit (s), if known
        self._error: BaseException | None = None
        self._thread = None
        if self.limit is not None:
            self.guess = self._dt = zhai_step_for(self.limit, dt_out)
            return
        self.guess = zhai_step_for(diagonal_limit(J), dt_out)
        self._dt: float | None = None
        self._thread = threading.Thread(target=self._settle, args=(J, key, dt_out), daemon=True)
        self._thread.start()

    def _settle(self, J: np.ndarray, key: tuple[np.ndarray, str], dt_out: float) -> None:
        try:
            self.limit = block_limit(J, key)
            self._dt = zhai_step_for(self.limit, dt_out)
        except BaseException as exc:      # re-raised in the caller's thread by result()
            self._error = exc

    def ready(self) -> bool:
        return self._thread is None or not self._thread.is_alive()

    def result(self) -> float:
        """zhai_dt's step (s), once its eigenvalues are known (waits for them)."""
        if self._thread is not None:
            self._thread.join()
        if self._error is not None:
            raise self._error
        return self._dt


def zhai_accelerations(model: Model, p: np.ndarray):
    """Accelerations from the generated ODE with p fixed, called through a zero-copy buffer."""
    nd = model.n_dof
    t = ca.MX.sym("t")
    x = ca.MX.sym("x", model.n_x)
    f = ca.Function("acc", [t, x], [model.fast("ode")(t, x, ca.DM(p))[nd:]])
    tin = np.zeros(1)
    xin = np.zeros(model.n_x)
    call = BufferCall(f, [tin, xin])
    aout = call.res[0]

    def acc(t_: float, X: np.ndarray, V: np.ndarray) -> np.ndarray:
        tin[0] = t_
        xin[:nd], xin[nd:] = X, V
        call()
        return aout.copy()
    acc.keep = call                # keep the function and buffer alive
    return acc


def zhai_sensitivity_accelerations(model: Model, p: np.ndarray, E: np.ndarray):
    """acc(t, X, V) of the system augmented by the sensitivities along the parameter
    directions E (n_p × k): displacements [X; S_X,1..k], velocities [V; S_V,1..k], accelerations
    [a; S_a,1..k] with S_a,j = da/dx [S_X,j; S_V,j] + da/dp E_j, one compiled ode_jvp call per
    direction (the first also gives a). Zhai's steps on it give the exact derivatives of Zhai's
    solution (the dynamic design's gradients); what zhai_sens_steps computes in the library.

    >>> acc = zhai_sensitivity_accelerations(model, p, E)   # doctest: +SKIP
    """
    nd, k, f = model.n_dof, E.shape[1], model.jvp("ode")
    tin, xin, pin = np.zeros(1), np.zeros(2 * nd), np.array(p, float)
    calls = [BufferCall(f, {"t": tin, "x": xin, "p": pin, "fwd_p": np.array(E[:, j], float)})
             for j in range(k)]

    def acc(t_: float, X: np.ndarray, V: np.ndarray) -> np.ndarray:
        tin[0] = t_
        xin[:nd], xin[nd:] = X[:nd], V[:nd]
        a = np.empty(nd * (1 + k))
        for j, c in enumerate(calls, 1):
            seed = c.args["fwd_x"]
            seed[:nd], seed[nd:] = X[nd * j:nd * (j + 1)], V[nd * j:nd * (j + 1)]
            c()
            a[nd * j:nd * (j + 1)] = c.res[1][nd:]
        a[:nd] = calls[0].res[0][nd:]
        return a
    acc.keep = calls               # keep the functions and buffers alive
    return acc


def _diverged(model: Model, p: np.ndarray, x0: np.ndarray, opt: Options) -> str:
    """Why Zhai's method diverged, in words: its step against the stable step of the whole
    model linearised at the start (every mode, not only the rail modes and wheels that set the
    model's own step; computed now, only when a run has diverged)."""
    limit = eigenvalue_limit(np.linalg.eigvals(model.ode_jacobian(0.0, x0, p)))
    own = zhai_step_for(limit, opt.dt_out)
    dt, whose = (opt.dt, f"dt = {opt.dt:.4g} s") if opt.dt else \
        (zhai_dt(model, p, x0, opt.dt_out), "the model's own step")
    if dt > limit:
        what = (f"{whose} is above the stable step {limit:.4g} s of the whole model linearised "
                f"at the start")
        if not opt.dt:
            what += " (the own step follows its rail modes and wheels; another part is stiffer)"
        return (f"DIVERGED: {what}; set dt to {own:.4g} s (--dt, [integrator] dt) or use an "
                f"implicit method (--method idas)")
    return (f"DIVERGED (non-finite state) although {whose} ({dt:.4g} s) is below the stable step "
            f"{limit:.4g} s of the model linearised at the start (a nonlinearity grew); reduce "
            f"dt or use an implicit method (--method idas)")


def simulate(model: Model, p: np.ndarray, x0: np.ndarray, t0: float, duration: float,
             opt: Options | None = None) -> Result:
    """Integrate from state x0 at t0 over `duration` seconds; outputs every dt_out."""
    opt = (opt or Options()).check()
    n_total = int(round(duration / opt.dt_out))
    n_chunk = max(1, int(round(opt.chunk / opt.dt_out)))
    evaluate = Outputs(model, p)
    T, outs = [np.array([t0])], [evaluate(np.array([t0]), x0.reshape(-1, 1))]
    stats: dict = {}
    wall0 = time.perf_counter()
    failure = None
    x, done = x0.copy(), 0
    F_cache: dict[int, ca.Function] = {}
    a_state = None                   # Zhai: (a, a_old) at the end of the last chunk
    step = None                      # Zhai: zhai_dt's step while it is being found (ZhaiStep)
    if opt.method == "zhai":
        F_cache["acc"] = zhai_accelerations(model, p)
        F_cache["zhai"] = ZhaiLoop.of(model, p) or zhai_chunk
        if opt.dt:
            stats["dt"] = opt.dt
        else:
            step = ZhaiStep(model, p, x0, opt.dt_out)
            stats["dt"] = step.guess

    def wrong_step() -> bool:        # the run's step is known now, and is not the one it took
        return step is not None and step.ready() and step.result() != stats["dt"]
    stop = {"stop": wrong_step} if isinstance(F_cache.get("zhai"), ZhaiLoop) else {}
    # the compiled IDAS oracle has its own state layout (first-order rail modes' velocities in z)
    lay = IdasLayout(model) if opt.method == "idas" and model.idas_oracle() is not None else None
    while True:
        if step is not None and (step.ready() or done >= n_total or failure is not None):
            dt, step = step.result(), None
            if dt != stats["dt"]:    # the prediction was wrong: start again with zhai_dt's step
                stats = {"dt": dt, "restarts": 1}
                T, outs, x, done, a_state, failure = T[:1], outs[:1], x0.copy(), 0, None, None
        if done >= n_total or failure is not None:
            break
        n = min(n_chunk, n_total - done)
        tc = t0 + done * opt.dt_out
        vH = None
        try:
            if opt.method == "zhai":
                dt = stats["dt"]
                every = int(round(opt.dt_out / dt))
                chunk = F_cache["zhai"](F_cache["acc"], x, a_state, tc, n * every, dt, every,
                                        first=(done == 0), **stop)
                if chunk is None:    # stopped by wrong_step
                    continue
                x_new, a, a_old, Xc = chunk
                if not np.all(np.isfinite(x_new)):
                    raise IntegrationError("Zhai's method diverged", tc, x,
                                           _diverged(model, p, x0, opt))
                a_state = (a, a_old)
                stats["nsteps"] = stats.get("nsteps", 0) + n * every      # SUNDIALS' names:
                stats["nfevals"] = stats.get("nfevals", 0) + n * every    # one RHS per step
            else:
                if n not in F_cache:
                    ts = time.perf_counter()
                    F_cache[n] = Buffered(sundials_integrator(model, p, opt, n))
                    stats["setup_s"] = stats.get("setup_s", 0.0) + time.perf_counter() - ts
                F = F_cache[n]
                if lay is not None:
                    args = lay.start(evaluate, x, tc, p)
                else:
                    args = {"x0": x, "p": np.concatenate([p, [tc]])}
                    if opt.method == "idas":
                        args["z0"] = evaluate(np.array([tc]), x.reshape(-1, 1))["P_w"].ravel()
                Xc, Zc, s_chunk = F(args)
                vH = Zc[:Zc.shape[0] - model.n_z] if lay is not None else None
                _add_stats(stats, s_chunk)
                x_new = Xc[:, -1].copy() if lay is None else lay.join(Xc[:, -1:], vH[:, -1:]).ravel()
        except RuntimeError as exc:
            words = exc.flag if isinstance(exc, IntegrationError) else _flag_words(str(exc))
            failure = (f"{opt.method} failed in the chunk starting at t = {tc:.4f} s: {words}; "
                       f"results up to t = {tc:.4f} s are kept")
            continue
        tg = tc + np.arange(1, n + 1) * opt.dt_out
        T.append(tg)
        outs.append(evaluate(tg, Xc, None if lay is None or lay.identity else lay, vH))
        x, done = x_new, done + n
        _progress(done * opt.dt_out, n_total * opt.dt_out, wall0, opt.progress)
    outputs = {k: np.vstack([o[k] for o in outs]) for k in outs[0]}
    return Result(t=np.concatenate(T), outputs=outputs, x_end=x, stats=stats,
                  wall=time.perf_counter() - wall0, failure=failure)
