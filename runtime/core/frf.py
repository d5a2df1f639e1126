"""Frequency response of the linearised loaded track (docs/model.md, "Frequency response").

Two inputs about an operating point of core/linear.py: a harmonic force on the rail above the
observed slab's mid-point (N), and a harmonic roughness under one wheel (m), the wheel's mass
and the Hertz contact in the loop. Outputs: the rail's and the observed slab's displacement at
the slab's mid-point, the wheel-rail contact force of that wheel, and the force into the tunnel
invert through the observed slab's isolators and through all isolators. The reference track is
the same model with the slabs held to the invert (both on a rigid invert): its force into the
invert is the fastener forces' (of the observed slab's fasteners, and of all).

Every vector comes from the generated functions' exact derivatives: the state matrix from
the ode's, the rail-force input from the derivative of the rail displacement output with respect
to the rail modes (the mass-normalised modes make the two the same vector), the roughness input
from the DAE form's contact-force columns times the Hertz stiffness, the isolator forces
from the generated isolator law's stiffness at each isolator's static displacement.

The response H(f) = C (i 2 pi f I - A)^-1 B + D is evaluated in modal form, A = V diag(lambda)
V^-1, so that a fine grid costs little: the isolators' damping is light (zeta below 1 %), and
the grid is refined around every mode in the band (frequency_grid) so that each peak is
resolved. Band levels integrate |H|^2 over each 1/3-octave band on that grid.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from fstdyn.runtime.core import integrate, linear, metrics, statics
from fstdyn.runtime.core.model import Model, isolator_law

#: The inputs: name -> (unit, meaning).
INPUTS = {"force": ("N", "harmonic force on the rail above the observed slab's mid-point"),
          "roughness": ("m", "harmonic roughness under the wheel nearest that point"),
          "slab": ("N", "harmonic force on the observed slab at its mid-point (a check: the "
                        "reference track's slabs do not move, so it has no response)")}

#: The outputs: name -> (unit, meaning).
OUTPUTS = {
    "rail": ("m", "rail displacement above the observed slab's mid-point"),
    "slab": ("m", "observed slab's displacement at its mid-point"),
    "contact": ("N", "wheel-rail contact force of the excited wheel"),
    "invert_observed": ("N", "force into the invert through the observed slab's isolators "
                             "(reference track: its fasteners)"),
    "invert_all": ("N", "force into the invert through all isolators (reference: all fasteners)"),
}


@dataclass
class StateSpace:
    """xdot = A x + B u, y = C x + D u about an operating point (kept states of a
    Linearisation); inputs and outputs named as INPUTS and OUTPUTS."""
    lin: linear.Linearisation
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    reference: bool = False           # the slabs held to the invert
    _eigen: tuple | None = field(default=None, repr=False)
    _modal: tuple | None = field(default=None, repr=False)

    @property
    def A(self) -> np.ndarray:
        return self.lin.A

    def eigen(self) -> tuple[np.ndarray, np.ndarray]:
        """(lambda, V): the eigen-decomposition A = V diag(lambda) V^-1, computed once."""
        if self._eigen is None:
            self._eigen = np.linalg.eig(self.A)
        return self._eigen

    def modal(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lambda, C V, V^-1 B): the modal form, computed once."""
        if self._modal is None:
            lam, V = self.eigen()
            self._modal = (lam, self.C @ V, np.linalg.solve(V, self.B))
        return self._modal

    def response(self, f_hz, chunk: int = 2000) -> np.ndarray:
        """H(f), shape (len(f), n_outputs, n_inputs), complex, SI units (output per input)."""
        lam, CV, VB = self.modal()
        f = np.atleast_1d(np.asarray(f_hz, float))
        out = np.empty((f.size, len(self.outputs), len(self.inputs)), complex)
        for i in range(0, f.size, chunk):
            w = 2j * np.pi * f[i:i + chunk]
            R = 1.0 / (w[:, None] - lam[None, :])                       # (nf, n)
            out[i:i + chunk] = np.einsum("om,fm,mi->foi", CV, R, VB, optimize=True) + self.D
        return out

    def direct(self, f_hz: float) -> np.ndarray:
        """H at one frequency by a dense linear solve (a check of the modal form)."""
        n = self.A.shape[0]
        X = np.linalg.solve(2j * np.pi * f_hz * np.eye(n) - self.A, self.B)
        return self.C @ X + self.D


# ------------------------------------------------------------------------------ derivatives
def _jacobian_of(fn: ca.Function, names: list[str], t: float, x: np.ndarray, p: np.ndarray
                 ) -> dict[str, np.ndarray]:
    """d(output)/dx of the named outputs of a generated (t, x, p) function at x (exact AD)."""
    xs = ca.MX.sym("x", x.size)
    outs = fn(t, xs, p)
    outs = outs if isinstance(outs, (list, tuple)) else [outs]
    pick = [outs[fn.name_out().index(n)] for n in names]
    J = ca.Function("jac_outputs", [xs], [ca.jacobian(o, xs) for o in pick])
    vals = J(x)
    vals = vals if isinstance(vals, (list, tuple)) else [vals]
    return {n: np.array(v) for n, v in zip(names, vals)}


def excited_wheel(model: Model, op: linear.OperatingPoint) -> int:
    """The wheel nearest the observed slab's mid-point at the operating point (its index)."""
    lay = model.layout
    x_w = op.x_front + np.asarray(lay.wheel_offsets, float)
    return int(np.argmin(np.abs(x_w - (lay.observed_slab + 0.5) * lay.slab_length)))


def contact_input(model: Model, op: linear.OperatingPoint, wheel: int) -> tuple[np.ndarray, float]:
    """(d xdot / d z_j, k_H): the state-derivative change per newton of contact force at wheel j
    (rail pushed down, wheel up: the DAE form's contact forces are inputs) and the Hertz
    stiffness (N/m) at its static compression, dP_j/dZ_w,j: the DAE form's force columns
    (statics.force_columns) and the outputs' exact derivative."""
    iw = statics.wheel_dofs(model)[wheel]
    k_H = model.state_columns("outputs", 0.0, op.x, op.p, [iw])["P_w"][wheel, 0]
    B = statics.force_columns(model, 0.0, op.p)
    return np.concatenate([np.zeros(model.n_dof), B[:, wheel]]), float(k_H)


def isolator_rows(model: Model, op: linear.OperatingPoint) -> tuple[np.ndarray, np.ndarray]:
    """Rows (over the full state) of the force into the invert through the observed slab's
    isolators and through all isolators: sum_g K(z_g) z_g + C_v z_g', z = Sg T, K the generated
    law's stiffness at each isolator's static displacement."""
    b, lay = model.parameter_blocks, model.layout
    Sg = model.artefact.arrays["Sg"]
    z = statics.isolator_displacements(model, op.x[:model.n_dof])
    args = [op.p[b[name]][0] for name in ("Kv", "alpha", "L", "l_hat")]
    K = np.asarray(isolator_law().K(z.reshape(1, -1), *args), float).ravel()
    Cv = op.p[b["Cv"]][0]
    T = model.dof_slices["T"]
    n_iso = lay.isolators_per_slab
    obs = np.zeros(Sg.shape[0])
    obs[lay.observed_slab * n_iso:(lay.observed_slab + 1) * n_iso] = 1.0
    rows = []
    for w in (obs, np.ones(Sg.shape[0])):
        r = np.zeros(model.n_x)
        r[T] = (w * K) @ Sg
        r[model.n_dof + T.start:model.n_dof + T.stop] = (w * Cv) @ Sg
        rows.append(r)
    return rows[0], rows[1]


def fastener_rows(model: Model, op: linear.OperatingPoint) -> tuple[np.ndarray, np.ndarray]:
    """Rows of the force the rail's fasteners put into a slab held still (the reference track's
    force into the invert), through the observed slab's fasteners and all fasteners: M_s times
    the rail-mode columns of the slabs' bounce rows of the ode's Jacobian (the bounce shape is 1 at every
    fastener, and a fixed slab contributes no other term)."""
    n, lay, s = model.n_dof, model.layout, model.dof_slices
    M_s = linear.modal_masses(model, op.p)[s["T"].start]
    bounce = s["T"].start + lay.modes_per_slab * np.arange(lay.n_slabs)
    cols = np.concatenate([np.arange(s["q"].start, s["q"].stop),
                           n + np.arange(s["q"].start, s["q"].stop)])
    F = np.zeros((lay.n_slabs, model.n_x))
    F[:, cols] = M_s * model.ode_jacobian(0.0, op.x, op.p, cols)[n + bounce]
    return F[lay.observed_slab], F.sum(axis=0)


def state_space(model: Model, op: linear.OperatingPoint, reference: bool = False,
                inputs=("force", "roughness")) -> StateSpace:
    """The linear system about `op` with the named inputs and all OUTPUTS; reference=True holds
    the slabs to the invert (the reference track: rail and fasteners on a rigid invert)."""
    lin = linear.linearise(model, op, slabs_fixed=reference)
    st = lin.states
    lay = model.layout
    mid = lay.slab_points.index(min(lay.slab_points, key=lambda x: abs(x - lay.slab_length / 2)))
    J = _jacobian_of(model["outputs"], ["Z_r", "Z_s", "P_w"], 0.0, op.x, op.p)
    rail = J["Z_r"][mid]
    # the rail-force input: q_k'' gains c_r Y_k(x) per newton, the transpose of dZ_r(x)/dq
    b_force = np.zeros(model.n_x)
    q = model.dof_slices["q"]
    b_force[model.n_dof + q.start:model.n_dof + q.stop] = rail[q]
    # the slab-force input: T_n'' gains X_n(mid) / M_s per newton (observed slab's shapes)
    b_slab = np.zeros(model.n_x)
    if not reference:
        T = model.dof_slices["T"]
        M_s = linear.modal_masses(model, op.p)[T.start]
        b_slab[model.n_dof + T.start:model.n_dof + T.stop] = J["Z_s"][mid][T] / M_s
    B_cols = []
    wheel = excited_wheel(model, op) if lay.n_cars and not op.empty else None
    if wheel is None and "roughness" in inputs:
        raise ValueError("the roughness input needs a car standing on the track")
    if wheel is not None:
        b_z, k_H = contact_input(model, op, wheel)
    for name in inputs:
        if name == "force":
            B_cols.append(b_force)
        elif name == "roughness":
            B_cols.append(-k_H * b_z)                # eta enters as dz = Z_w - Z_r - eta
        elif name == "slab":
            B_cols.append(b_slab)
        else:
            raise ValueError(f"unknown input {name!r}: one of {', '.join(INPUTS)}")
    obs_iso, all_iso = (fastener_rows if reference else isolator_rows)(model, op)
    contact = J["P_w"][wheel] if wheel is not None else np.zeros(model.n_x)
    C_full = np.vstack([rail, np.zeros(model.n_x) if reference else J["Z_s"][mid], contact,
                        obs_iso, all_iso])
    D = np.zeros((len(OUTPUTS), len(inputs)))
    if "roughness" in inputs:
        D[list(OUTPUTS).index("contact"), list(inputs).index("roughness")] = -k_H
    return StateSpace(lin=lin, B=np.array(B_cols).T[st], C=C_full[:, st], D=D,
                      inputs=tuple(inputs), outputs=tuple(OUTPUTS), reference=reference)


# ------------------------------------------------------------------------------ grid and bands
def frequency_grid(systems, f_lo: float = 1.0, f_hi: float = 200.0, per_band: int = 60,
                   per_mode: int = 41, span: float = 12.0) -> np.ndarray:
    """Frequencies (Hz) over the 1/3-octave bands covering f_lo..f_hi: `per_band` points per band
    on a log scale, the band edges, and around every lightly damped mode of the systems in that
    range `per_mode` points over +-span half-power half-widths (f_d +- span sigma / 2 pi), so that
    every resonance peak is resolved whatever its damping (an undamped mode gets none: its peak
    is a pole)."""
    bands = metrics.third_octave_bands(f_lo, f_hi)
    lo, hi = bands.lower[0], bands.upper[-1]
    parts = [np.geomspace(lo, hi, per_band * len(bands) + 1), bands.edges]
    s = np.linspace(-1.0, 1.0, per_mode) ** 3 * span      # dense at the peak, sparser away
    for ss in systems:
        lam = ss.modal()[0]
        fd, sig = lam.imag / (2 * np.pi), -lam.real / (2 * np.pi)
        # an undamped mode (sig = 0, or round-off) would put every point on its pole
        keep = (fd > lo) & (fd < hi) & (sig > 1e-9 * fd) & (sig < 0.2 * fd)
        parts.append((fd[keep, None] + sig[keep, None] * s[None, :]).ravel())
    f = np.unique(np.concatenate(parts))
    return f[(f >= lo) & (f <= hi)]


def band_mean_square(f: np.ndarray, H2: np.ndarray, bands: metrics.Bands) -> np.ndarray:
    """Per band, the mean of |H|^2 over the band, (1/df) int |H|^2 df (trapezoid on the grid f,
    which holds the band edges); H2 is |H|^2 with frequency as its first axis."""
    out = np.empty((len(bands),) + H2.shape[1:])
    for k, (a, b) in enumerate(zip(bands.lower, bands.upper)):
        sel = (f >= a * (1 - 1e-12)) & (f <= b * (1 + 1e-12))
        out[k] = np.trapezoid(H2[sel], f[sel], axis=0) / (f[sel][-1] - f[sel][0])
    return out


def db(x, ref: float = 1.0) -> np.ndarray:
    """10 log10(x / ref^2) of a mean square x (dB); 0 where x is 0 would be -inf, kept."""
    with np.errstate(divide="ignore"):
        return 10 * np.log10(np.asarray(x, float) / ref ** 2)


# ------------------------------------------------------------------------------ time-domain check
def steady_state(ss: StateSpace, f_hz: float, amplitude: float, inp: str = "force") -> np.ndarray:
    """The linear steady state at t = 0 (kept states) under amplitude * sin(2 pi f t) of input
    `inp`: Im(X), X = (i w I - A)^-1 b amplitude."""
    n = ss.A.shape[0]
    b = ss.B[:, ss.inputs.index(inp)] * amplitude
    X = np.linalg.solve(2j * np.pi * f_hz * np.eye(n) - ss.A, b)
    return X.imag


def harmonic_run(model: Model, op: linear.OperatingPoint, b: np.ndarray, amplitude: float,
                 f_hz: float, duration: float, x0: np.ndarray | None = None, dt_out: float = 2.5e-4,
                 rtol: float = 1e-6, atol: float = 1e-10) -> tuple[np.ndarray, dict]:
    """The nonlinear model under the extra state derivative b * amplitude * sin(2 pi f t) (b over
    the full state: a harmonic force), from x0 (default the operating point), CVODES on the
    generated ode with its exact Jacobian; (t, outputs) every dt_out seconds.

    The tolerances hold the response amplitudes to 1e-4 dB of those at rtol 1e-8, atol 1e-12
    (case 4 reduced, 1 kN on the rail at 10 Hz: rail and invert force), in a fifth of the time.
    """
    x = ca.MX.sym("x", model.n_x)
    t = ca.MX.sym("t")
    rhs = model.fast("ode", derivatives=True)(t, x, op.p) + ca.DM(b) * (amplitude * ca.sin(2 * np.pi * f_hz * t))
    grid = np.arange(1, int(round(duration / dt_out)) + 1) * dt_out
    F = ca.integrator("harmonic", "cvodes", {"x": x, "t": t, "ode": rhs}, 0.0, grid,
                      {**integrate.CVODES_DEFAULTS, "reltol": rtol, "abstol": atol,
                       "max_num_steps": 10 ** 6})
    start = op.x if x0 is None else x0
    X = np.array(F(x0=start)["xf"])
    outs = integrate.Outputs(model, op.p)(grid, X)
    return grid, outs


def harmonic_amplitude(t: np.ndarray, y: np.ndarray, f_hz: float, periods: int) -> float:
    """Amplitude of the f_hz component of y over the last `periods` whole periods (least squares
    on 1, cos, sin)."""
    n = int(round(periods / f_hz / (t[1] - t[0])))
    tt, yy = t[-n:], y[-n:]
    w = 2 * np.pi * f_hz
    M = np.column_stack([np.ones_like(tt), np.cos(w * tt), np.sin(w * tt)])
    c = np.linalg.lstsq(M, yy, rcond=None)[0]
    return float(np.hypot(c[1], c[2]))
