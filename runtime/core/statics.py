"""Static equilibrium of the loaded system: Newton with the generated exact Jacobian, then a
stability check.

The run starts here: the train at speed, at t = t0, every velocity zero. The solve goes in two
stages because Hertz contact has zero stiffness at zero compression: first with each wheel
force fixed at P0 (the DAE form, contact forces as inputs) and the wheels held, which leaves a
nonsingular system for track, bodies and bogies; then the wheels are placed at the Hertz
compression of P0 and the full contact law is solved from there.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fstdyn.runtime.core.model import Model, isolator_law


class StaticError(RuntimeError):
    """The loaded system has no usable static equilibrium (failed solve or unstable root)."""


@dataclass
class StaticState:
    x: np.ndarray              # full state (displacements, zero velocities)
    iterations: int
    residual: float            # max |generalised acceleration| at the root
    min_eig: float             # smallest real part of the stiffness spectrum M^-1 K (1/s^2)
    wheel_forces: np.ndarray   # N


def _newton(residual, jacobian, d0: np.ndarray, max_iter: int = 40):
    """Damped Newton: residual(d) -> r, jacobian(d) -> dr/dd (dense); converges on the step."""
    d = d0.copy()
    r = residual(d)
    for it in range(1, max_iter + 1):
        step = np.linalg.solve(jacobian(d), -r)
        lam = 1.0
        while True:                                   # halve the step until |r| decreases
            d_new = d + lam * step
            r_new = residual(d_new)
            if np.all(np.isfinite(r_new)) and np.linalg.norm(r_new) <= np.linalg.norm(r) or lam < 1e-3:
                break
            lam /= 2
        d, r = d_new, r_new
        if np.max(np.abs(lam * step)) <= 1e-13 + 1e-10 * np.max(np.abs(d)):
            return d, {"success": True, "iter_count": it}
    return d, {"success": False, "iter_count": max_iter, "return_status": "no convergence"}


def wheel_dofs(model: Model) -> np.ndarray:
    """Indices of the wheelset coordinates Zw in the displacement vector."""
    u0 = model.dof_slices["u"].start
    return np.array([u0 + 10 * c + 6 + j for c in range(model.layout.n_cars) for j in range(4)], int)


def stiffness(model: Model, t: float, x: np.ndarray, p: np.ndarray,
              z: np.ndarray | None = None, B: np.ndarray | None = None,
              columns: np.ndarray | None = None) -> np.ndarray:
    """da/dd (1/s^2 in mass-normalised rail modes, else of the coordinates' units): the
    accelerations' exact derivatives with respect to the displacements at the state x (n_dof ×
    n_dof, or n_dof × len(columns) for those displacements only). Those of the ode, or with the
    contact forces z (N) given, those of the DAE form, which holds the contact forces at z (B:
    force_columns at t, p, if the caller has them).

    From the directional derivatives (Model.ode_jacobian, Model.state_columns): for the DAE
    form the ode's minus the contact forces' share B dP/dd (B = da/dz, force_columns; dP/dd
    along the rail modes and wheels, the only coordinates the compressions move with).

    >>> K = stiffness(model, 0.0, state.x, p)        # doctest: +SKIP
    """
    n = model.n_dof
    cols = np.arange(n) if columns is None else np.asarray(columns, int)
    J = model.ode_jacobian(t, x, p, cols)[n:]
    if z is None:
        return J
    moved = np.isin(cols, np.concatenate([np.arange(n)[model.dof_slices["q"]], wheel_dofs(model)]))
    if not moved.any():
        return J
    dP = np.zeros((z.size, cols.size))
    dP[:, moved] = model.state_columns("outputs", t, x, p, cols[moved])["P_w"]
    return J - (force_columns(model, t, p) if B is None else B) @ dP


def force_columns(model: Model, t: float, p: np.ndarray) -> np.ndarray:
    """B = da/dz (n_dof × n_wheels, 1/kg in the cars' coordinates): the accelerations per
    newton of each contact force at time t (s), in the DAE form (its contact forces are inputs).

    The accelerations are linear in z and B depends on the wheels' positions only, so each
    column is the difference of the DAE's accelerations at rest with that wheel's force at the
    static wheel load and with none (exact to round-off).

    >>> B = force_columns(model, 0.0, p)        # doctest: +SKIP
    """
    n, x = model.n_dof, np.zeros(model.n_x)
    if not model.n_z:
        return np.zeros((n, 0))
    s = model.static_wheel_load()

    def acc(zz):
        return np.array(model["dae"](t, x, zz, p)[0]).ravel()[n:]
    a0 = acc(np.zeros(model.n_z))
    return np.column_stack([(acc(s * e) - a0) / s for e in np.eye(model.n_z)])


def _full(model: Model, d: np.ndarray) -> np.ndarray:
    return np.concatenate([d, np.zeros(model.n_dof)])


def _initial_guess(model: Model, p: np.ndarray, t0: float, P0: float) -> np.ndarray:
    """Track and cars under fixed wheel forces P0, wheels at the Hertz compression of P0.

    With the wheels held and their forces given, track, bodies and bogies form a nonsingular
    system (the DAE form takes the contact forces as inputs). Its only nonlinear elements are
    then the isolators, which act on the slab coordinates T: fasteners and suspensions are
    linear springs and dampers, so the other columns of its Jacobian stay as they are at the
    first iterate (tests/test_model_statics.py), and Newton recomputes only the slab columns."""
    n, nz = model.n_dof, model.n_z
    d = np.zeros(n)
    if not nz:
        return d
    iw = wheel_dofs(model)
    free = np.setdiff1d(np.arange(n), iw)
    z = np.full(nz, P0)
    delta0 = p[model.parameter_blocks["contact"]][0] * P0 ** (2 / 3)      # Hertz: dz = G p^(2/3)

    def res(df):
        d[free] = df
        return np.array(model["dae"](t0, _full(model, d), z, p)[0]).ravel()[n:][free]

    B = force_columns(model, t0, p)                 # the same at every iterate
    K, T = None, np.arange(n)[model.dof_slices["T"]]

    def jac(df):           # every column at the first iterate, then the slab columns
        nonlocal K
        d[free] = df
        if K is None:
            K = stiffness(model, t0, _full(model, d), p, z, B)
        else:
            K[:, T] = stiffness(model, t0, _full(model, d), p, z, B, columns=T)
        return K[np.ix_(free, free)]
    for _ in range(2):          # second pass: bodies and bogies consistent with the placed wheels
        d[free] = _newton(res, jac, d[free])[0]
        dz = _output(model, "dz", t0, _full(model, d), p)
        d[iw] = d[iw] - dz + delta0
    return d


def isolator_displacements(model: Model, d: np.ndarray) -> np.ndarray:
    """Slab displacement at every isolator (m), slab by slab."""
    return model.artefact.arrays["Sg"] @ d[model.dof_slices["T"]]


def _check_isolators(model: Model, p: np.ndarray, d: np.ndarray) -> None:
    """Refuse a design whose isolators have negative stiffness at their static operating point.

    The rail can hold such a slab in place, but the isolator itself is bistable (snap-through):
    Table 1 case 4 (l_hat = 0.3) has K(0) < 0 and stable rests near ±1.45 mm.
    """
    K = isolator_law().K
    b = model.parameter_blocks
    args = [p[b[n]][0] for n in ("Kv", "alpha", "L", "l_hat")]
    z = isolator_displacements(model, d)
    k = np.array(K(z.reshape(1, -1), *args)).ravel() if z.size else z
    if np.any(k <= 0):
        i = int(np.argmin(k))
        n_iso = model.layout.isolators_per_slab
        raise StaticError(
            f"isolator {i % n_iso + 1} of slab {i // n_iso} has stiffness {k[i] / 1e6:.2f} kN/mm "
            f"≤ 0 at its static displacement {z[i] * 1e3:.3f} mm: a bistable (snap-through) "
            f"isolator design, unusable (Kv = {args[0] / 1e6:g} kN/mm, alpha = {args[1]:g}, "
            f"L = {args[2] * 1e3:g} mm, l_hat = {args[3]:g})")


def _output(model: Model, name: str, t: float, x: np.ndarray, p: np.ndarray) -> np.ndarray:
    f = model["outputs"]
    return np.array(f(t, x, p)[f.name_out().index(name)]).ravel()


def solve(model: Model, p: np.ndarray, t0: float = 0.0, P0: float | None = None) -> StaticState:
    """Static equilibrium at time t0 (train positions x_w(t0)); raise StaticError if unusable."""
    n = model.n_dof
    nz = model.n_z
    if P0 is None:
        P0 = model.static_wheel_load()
    d0 = _initial_guess(model, p, t0, P0)

    def res(d):
        return np.array(model["ode"](t0, _full(model, d), p)).ravel()[n:]

    def jac(d):
        return stiffness(model, t0, _full(model, d), p)
    d, stats = _newton(res, jac, d0)
    x = np.concatenate([d, np.zeros(n)])
    res = float(np.max(np.abs(np.array(model["ode"](t0, x, p))[n:]))) if n else 0.0
    if not stats.get("success", False) or not np.isfinite(res):
        raise StaticError(f"static equilibrium not found at t = {t0} s: Newton stopped after "
                          f"{stats.get('iter_count', '?')} iterations ({stats.get('return_status', '?')}), "
                          f"residual {res:.3g}")
    eig = np.linalg.eigvals(-stiffness(model, t0, x, p))
    min_eig = float(np.min(eig.real))
    P_w, dz = _output(model, "P_w", t0, x, p), _output(model, "dz", t0, x, p)
    if nz and np.any(dz <= 0):
        raise StaticError(f"static equilibrium at t = {t0} s has wheels out of contact: "
                          f"{', '.join(str(j + 1) for j in np.flatnonzero(dz <= 0))}")
    _check_isolators(model, p, d)
    if min_eig <= 0:
        raise StaticError(
            f"the static equilibrium at t = {t0} s is unstable (smallest eigenvalue of the "
            f"stiffness spectrum {min_eig:.3g} 1/s^2 ≤ 0): an isolator with negative stiffness at its "
            f"operating point snaps through (bistable design); this design is unusable")
    return StaticState(x=x, iterations=int(stats.get("iter_count", 0)), residual=res,
                       min_eig=min_eig, wheel_forces=P_w)
