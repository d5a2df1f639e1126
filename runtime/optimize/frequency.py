"""A frequency-domain design objective: the force the loaded track puts into the tunnel invert,
with its exact derivatives with respect to the isolator's design (docs/model.md, "Frequency
response"; the objective is its band energy).

J(theta) = 10 log10( int_{f_lo}^{f_hi} |H(f; theta)|^2 df / (1 N/N)^2 Hz ), H the force into the
invert through all isolators per newton of harmonic force on the rail above the observed slab,
at the loaded operating point (the train standing over the slab), over the 1/3-octave bands
5-80 Hz by default (the slab resonance and the isolation region above it). The bands tile the
range, so the energy sum over them is the one integral: a design that moves the resonance out
of one band into another gains nothing by it (the worst band would reward that; the sum does
not).

The derivative is exact, not a finite difference: theta = (Kv, alpha, l_hat) enters the
linearised system only through the isolators' stiffness K(z_g; theta) at their static
displacements z_g(theta). So dA and dC follow from dK_g = dK/dtheta + dK/dz dz_g/dtheta, the
static displacements' sensitivity from the implicit-function theorem on the static equilibrium,
dx/dtheta = -(dr/dx)^-1 dr/dtheta, and the response's from the modal form:
dH = dC X + Y^T dA X with X = (iw - A)^-1 B and Y^T = C (iw - A)^-1. The isolator law's
derivatives with respect to its parameters come from CasADi's differentiation of the generated
law. The frequency grid is held fixed while differentiating (it is the grid of the design at
which the objective is evaluated).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from fstdyn.runtime.core import frf, linear, metrics, statics
from fstdyn.runtime.core.model import Model, isolator_law

#: The design variables of the objective, in order (SI; L is held at its value).
DESIGN = ("Kv", "alpha", "l_hat")

#: The default band range of the objective, Hz (band centres).
BANDS_HZ = (5.0, 80.0)


@dataclass
class Evaluation:
    """The objective (dB re 1 (N/N)^2 Hz) and, when asked for, its gradient (dB per SI unit of
    each design variable), at one design."""
    theta: np.ndarray
    value_dB: float
    gradient: np.ndarray | None
    f_hz: np.ndarray


def _law_derivatives(z: np.ndarray, args: list[float]) -> tuple[np.ndarray, ...]:
    """At each isolator displacement z: K, dK/dz and the Jacobians dF/dtheta, dK/dtheta
    (theta = Kv, alpha, l_hat) of the generated law, by CasADi's differentiation."""
    law = isolator_law()
    x = ca.SX.sym("x")
    th = ca.SX.sym("theta", 3)
    Kv, alpha, L, l_hat = th[0], th[1], args[2], th[2]
    F = law.F(x, Kv, alpha, L, l_hat)
    K = law.K(x, Kv, alpha, L, l_hat)
    fn = ca.Function("law_derivatives", [x, th],
                     [K, law.dK(x, Kv, alpha, L, l_hat), ca.jacobian(F, th), ca.jacobian(K, th)])
    theta = [args[0], args[1], args[3]]
    out = [fn(float(zg), theta) for zg in z]
    return tuple(np.array([np.array(o[i]).ravel() for o in out]) for i in range(4))


class TransmittedForce:
    """The objective on one model at one operating point definition (values: the physical
    values, SI; load_factor and x_front as for core/linear.operating_point)."""

    def __init__(self, model: Model, values: dict, load_factor: float = 1.0,
                 x_front: float | None = None, bands_hz: tuple[float, float] = BANDS_HZ,
                 grid: tuple[int, int] = (60, 41)):
        self.model, self.values = model, dict(values)
        self.load_factor, self.x_front = load_factor, x_front
        self.bands = metrics.third_octave_bands(*bands_hz)
        self.f_hz: np.ndarray | None = None
        self.grid = grid                  # points per band, per resonance (frf.frequency_grid)

    def _values(self, theta) -> dict:
        return {**self.values, **dict(zip(DESIGN, (float(v) for v in theta)))}

    def evaluate(self, theta, gradient: bool = False, f_hz: np.ndarray | None = None) -> Evaluation:
        """J at theta = (Kv N/m, alpha -, l_hat -); the grid is f_hz, else the one made for the
        first design evaluated (kept, so that the objective is one smooth function)."""
        model = self.model
        op = self._operating_point(theta)
        ss = frf.state_space(model, op, inputs=("force",))
        if f_hz is None:
            if self.f_hz is None:
                self.f_hz = frf.frequency_grid([ss], self.bands.centre[0], self.bands.centre[-1],
                                                *self.grid)
            f_hz = self.f_hz
        w = _trapezoid_weights(f_hz)
        o = ss.outputs.index("invert_all")
        H = ss.response(f_hz)[:, o, 0]
        E = float(np.sum(w * np.abs(H) ** 2))
        value = 10 * np.log10(E)
        grad = self._gradient(ss, op, f_hz, w, H, E) if gradient else None
        return Evaluation(theta=np.asarray(theta, float), value_dB=value, gradient=grad, f_hz=f_hz)

    def _static_sensitivity(self, op: linear.OperatingPoint):
        """The isolators' static displacements z (m), their derivatives dz/dtheta and the
        law's derivatives there (implicit-function theorem on the static equilibrium)."""
        model = self.model
        n, b = model.n_dof, model.parameter_blocks
        Sg = model.artefact.arrays["Sg"]
        T = model.dof_slices["T"]
        M_s = linear.modal_masses(model, op.p)[T.start]
        z = statics.isolator_displacements(model, op.x[:n])
        args = [op.p[b[name]][0] for name in ("Kv", "alpha", "L", "l_hat")]
        _, dKdz, dFdth, dKdth = _law_derivatives(z, args)
        # r(d, theta) = accelerations = 0; the isolators enter the slab rows as -Sg^T F(z) / M_s
        J = model.ode_jacobian(0.0, op.x, op.p, np.arange(n))[n:]
        dr = np.zeros((n, len(DESIGN)))
        dr[T] = -Sg.T @ dFdth / M_s
        dd = -np.linalg.solve(J, dr)                              # d(displacements)/dtheta
        return z, Sg @ dd[T], dKdz[:, 0], dKdth

    def _operating_point(self, theta) -> linear.OperatingPoint:
        """The loaded static equilibrium at theta; the last one is kept, since a design run
        asks for the objective and the deflection at the same design."""
        key = tuple(float(v) for v in theta)
        if getattr(self, "_op", (None,))[0] != key:
            self._op = key, linear.operating_point(self.model, self._values(theta),
                                                   self.x_front, self.load_factor)
        return self._op[1]

    def deflection(self, theta) -> tuple[float, np.ndarray]:
        """The largest static isolator displacement at the loaded operating point (m) and its
        exact gradient in theta (m per SI unit): the screening's deflection constraint."""
        op = self._operating_point(theta)
        z, dz, _, _ = self._static_sensitivity(op)
        i = int(np.argmax(z))
        return float(z[i]), dz[i].copy()

    def _gradient(self, ss: frf.StateSpace, op: linear.OperatingPoint, f, w, H, E) -> np.ndarray:
        model = self.model
        n = model.n_dof
        Sg = model.artefact.arrays["Sg"]
        T = model.dof_slices["T"]
        M_s = linear.modal_masses(model, op.p)[T.start]
        _, dz, dKdz, dKdth = self._static_sensitivity(op)
        dK = dKdth + dKdz[:, None] * dz                           # (n_iso, 3)
        lam, CV, VB = ss.modal()
        V = ss.eigen()[1]
        kept = ss.lin.states
        pos = {s: i for i, s in enumerate(kept)}
        iT = np.array([pos[s] for s in range(T.start, T.stop)])
        ivT = np.array([pos[n + s] for s in range(T.start, T.stop)])
        o = ss.outputs.index("invert_all")
        R = 1.0 / (2j * np.pi * f[:, None] - lam[None, :])       # (nf, n)
        P = CV[o][None, :] * R                                    # Y^T V, per frequency
        Q = R * VB[:, 0][None, :]                                 # V^-1 X, per frequency
        grad = np.zeros(len(DESIGN))
        for j in range(len(DESIGN)):
            Kj = Sg.T @ (dK[:, j][:, None] * Sg)                  # d(Sg^T diag K Sg)
            dA = np.zeros_like(ss.A)
            dA[np.ix_(ivT, iT)] = -Kj / M_s
            G = np.linalg.solve(V, dA @ V)
            dCrow = np.zeros(ss.A.shape[0])
            dCrow[iT] = dK[:, j] @ Sg
            dH = np.einsum("fm,mk,fk->f", P, G, Q, optimize=True) + Q @ (dCrow @ V)
            grad[j] = 10 / np.log(10) * np.sum(w * 2 * np.real(np.conj(H) * dH)) / E
        return grad


def _trapezoid_weights(f: np.ndarray) -> np.ndarray:
    """Weights w with sum(w y) the trapezoid rule of y over the grid f."""
    d = np.diff(f)
    w = np.zeros_like(f)
    w[:-1] += d / 2
    w[1:] += d / 2
    return w
