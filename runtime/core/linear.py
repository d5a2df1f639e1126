"""The coupled model linearised at a loaded static equilibrium: natural frequencies, damping
ratios and mode shapes (docs/model.md, "Natural frequencies under load").

The operating point is the train standing (speed zero, smooth rail) with its wheels at chosen
positions and its weight scaled by a load factor; the static equilibrium there comes from
core/statics.py, and the state matrix is the generated model's exact Jacobian d(xdot)/dx at it.
The QZS isolators enter with their stiffness K(z_g) at their static displacement, the wheels with
the Hertz stiffness at their static compression. A load factor of 0 is the empty track: the rail
and slabs at their no-vehicle equilibrium, the train off the track (track states only).

The modes are the eigenvalues lambda = -zeta omega_n +- i omega_n sqrt(1 - zeta^2) of that
matrix (omega_n = |lambda|, zeta = -Re(lambda) / |lambda|). Where a mode lives is measured by the
share of its kinetic energy in each coordinate, sum over coordinates of m_i |phi_i|^2 with m_i
the modal mass of coordinate i: 1 for the mass-normalised rail modes, the slab mass M_s for every
slab shape (each normalised to int X^2 = L_s), the car's masses and pitch inertias.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fstdyn.runtime.core import statics
from fstdyn.runtime.core.model import Model, isolator_law

#: The car's coordinates per car (docs/model.md, "Car") and the mass parameter of each.
CAR_MASSES = ("M_c", "J_c", "M_t", "J_t", "M_t", "J_t", "M_w", "M_w", "M_w", "M_w")
CAR_PARTS = ("body", "body", "bogie", "bogie", "bogie", "bogie", "wheel", "wheel", "wheel", "wheel")


def car_dofs(model: Model, part: str) -> np.ndarray:
    """Indices of every car's `part` coordinates ("body", "bogie" or "wheel", CAR_PARTS) among
    the model's displacements.

    >>> car_dofs(model, "wheel")          # the 4 wheelsets of each car       # doctest: +SKIP
    """
    u0 = model.dof_slices["u"].start
    return np.array([u0 + len(CAR_PARTS) * c + i for c in range(model.layout.n_cars)
                     for i, name in enumerate(CAR_PARTS) if name == part], int)


@dataclass
class OperatingPoint:
    """A loaded static equilibrium: state x (displacements, zero velocities), parameters p,
    the first wheel's position (m) and the load factor (static wheel load / nominal, -)."""
    x: np.ndarray
    p: np.ndarray
    x_front: float
    load_factor: float
    wheel_forces: np.ndarray = field(default_factory=lambda: np.zeros(0))   # N

    @property
    def empty(self) -> bool:
        """True for the empty track (load factor 0: no train on the track)."""
        return self.load_factor == 0


def bogie_over_slab(model: Model) -> float:
    """The first wheel's position (m) that centres the leading bogie of the first car on the
    observed slab's mid-point: its two wheelsets stand on that slab, the most loaded position."""
    lay = model.layout
    offsets = np.asarray(lay.wheel_offsets, float)
    centre = (lay.observed_slab + 0.5) * lay.slab_length
    return float(centre - (offsets[0] + offsets[1]) / 2) if offsets.size > 1 else centre


def standing_parameters(model: Model, values: dict, x_front: float, load_factor: float = 1.0
                        ) -> np.ndarray:
    """The p vector of the standing train: speed 0, smooth rail (no irregularity), first wheel at
    x_front (m), gravity scaled by load_factor (the car's masses unchanged, its weight scaled);
    a model's constant moving loads, unless given, are zero."""
    size = {n: b.stop - b.start for n, b in model.parameter_blocks.items()}
    vals = {"P_load": np.zeros(size["P_load"]), "x_load0": np.zeros(size["x_load0"]), **values,
            "v": 0.0, "x_front0": float(x_front), "eta_coef": np.zeros(size["eta_coef"]),
            "g": values["g"] * float(load_factor)}
    return model.parameters(vals)


def operating_point(model: Model, values: dict, x_front: float | None = None,
                    load_factor: float = 1.0) -> OperatingPoint:
    """The static equilibrium of the standing train (physical values `values`, SI, as
    Model.parameters takes them), its first wheel at x_front (m; default bogie_over_slab) and its
    static load scaled by load_factor (>= 0; 0 is the empty track). StaticError if unusable."""
    if not (np.isfinite(load_factor) and load_factor >= 0):
        raise ValueError(f"load factor must be >= 0, got {load_factor}")
    x_front = bogie_over_slab(model) if x_front is None else float(x_front)
    p = standing_parameters(model, values, x_front, load_factor)
    if load_factor == 0:
        return OperatingPoint(x=np.zeros(model.n_x), p=p, x_front=x_front, load_factor=0.0)
    P0 = model.static_wheel_load(values) * load_factor
    st = statics.solve(model, p, 0.0, P0=P0)
    return OperatingPoint(x=st.x, p=p, x_front=x_front, load_factor=float(load_factor),
                          wheel_forces=st.wheel_forces)


def modal_masses(model: Model, p: np.ndarray) -> np.ndarray:
    """The mass (kg, or kg m^2 for a pitch) belonging to each displacement coordinate: 1 for the
    mass-normalised rail modes (q in m kg^0.5), M_s = rho_s w_s t_s L_s for every slab shape, and
    the car's masses and pitch inertias (all the generated model's mass matrix is diagonal)."""
    b, lay = model.parameter_blocks, model.layout
    m = np.ones(model.n_dof)
    M_s = p[b["rho_s"]][0] * p[b["w_s"]][0] * p[b["t_s"]][0] * lay.slab_length
    m[model.dof_slices["T"]] = M_s
    car = [p[b[name]][0] for name in CAR_MASSES]
    m[model.dof_slices["u"]] = np.tile(car, lay.n_cars)
    return m


def kept_dofs(model: Model, track_only: bool = False, slabs_fixed: bool = False) -> np.ndarray:
    """Indices of the displacement coordinates a linearisation keeps: all of them; the track's
    (rail and slabs) when track_only; without the slabs' when slabs_fixed (the reference track:
    the slabs held to the invert)."""
    s = model.dof_slices
    parts = [np.arange(s["q"].start, s["q"].stop)]
    if not slabs_fixed:
        parts.append(np.arange(s["T"].start, s["T"].stop))
    if not track_only:
        parts.append(np.arange(s["u"].start, s["u"].stop))
    return np.concatenate(parts)


@dataclass
class Linearisation:
    """xdot = A x of the kept states (displacements dofs, then their velocities) about an
    operating point; dofs indexes the model's displacement coordinates kept."""
    model: Model
    op: OperatingPoint
    A: np.ndarray
    dofs: np.ndarray
    mass: np.ndarray            # modal mass of each kept dof

    @property
    def states(self) -> np.ndarray:
        """Indices of the kept states in the model's full state vector."""
        return np.concatenate([self.dofs, self.dofs + self.model.n_dof])


def linearise(model: Model, op: OperatingPoint, slabs_fixed: bool = False) -> Linearisation:
    """The exact Jacobian of the generated ode at the operating point, restricted to the kept
    states (the empty track keeps the track only; slabs_fixed drops the slabs: the reference
    track on a rigid invert)."""
    dofs = kept_dofs(model, track_only=op.empty, slabs_fixed=slabs_fixed)
    st = np.concatenate([dofs, dofs + model.n_dof])
    return Linearisation(model=model, op=op, A=model.ode_jacobian(0.0, op.x, op.p, st)[st], dofs=dofs,
                         mass=modal_masses(model, op.p)[dofs])


@dataclass
class Modes:
    """The oscillating modes of a linearisation, by increasing frequency.

    f_hz: undamped natural frequency |lambda| / 2 pi (Hz); f_damped_hz: Im(lambda) / 2 pi;
    zeta: damping ratio (-); energy: (n_dofs, n_modes) kinetic-energy shares (columns sum to 1);
    shapes: (n_dofs, n_modes) displacement shapes, each scaled to unit largest entry of the
    observed slab's bounce or pitch (when it moves) so that their signs read as a shape."""
    lin: Linearisation
    f_hz: np.ndarray
    f_damped_hz: np.ndarray
    zeta: np.ndarray
    energy: np.ndarray
    shapes: np.ndarray
    overdamped: int = 0          # real eigenvalues (overdamped motions) left out

    def share(self, part: str) -> np.ndarray:
        """Kinetic-energy share per mode of 'rail', 'slabs', 'car', 'body', 'bogie', 'wheel',
        'observed' (the observed slab, all its shapes), 'observed_bounce', 'observed_pitch'."""
        return self.energy[self.rows(part)].sum(axis=0)

    def rows(self, part: str) -> np.ndarray:
        """Rows of the energy matrix (kept dofs) that make up `part` (see share)."""
        model, dofs = self.lin.model, self.lin.dofs
        s, lay = model.dof_slices, model.layout
        Ms = lay.modes_per_slab
        o = s["T"].start + lay.observed_slab * Ms
        if part in ("body", "bogie", "wheel"):
            wanted = car_dofs(model, part)
        else:
            wanted = {"rail": np.arange(s["q"].start, s["q"].stop),
                      "slabs": np.arange(s["T"].start, s["T"].stop),
                      "car": np.arange(s["u"].start, s["u"].stop),
                      "observed": np.arange(o, o + Ms),
                      "observed_bounce": np.array([o]), "observed_pitch": np.array([o + 1])}[part]
        return np.flatnonzero(np.isin(dofs, wanted))


def modes(lin: Linearisation) -> Modes:
    """The eigen-solution of the linearisation (dense, NumPy): every oscillating mode (one of
    each complex-conjugate pair), with its frequency, damping ratio, energy shares and shape."""
    lam, V = np.linalg.eig(lin.A)
    nd = lin.dofs.size
    osc = lam.imag > 1e-9 * np.maximum(np.abs(lam), 1.0)
    overdamped = int(np.sum(np.abs(lam.imag) <= 1e-9 * np.maximum(np.abs(lam), 1.0)))
    lam, phi = lam[osc], V[:nd, osc]
    order = np.argsort(np.abs(lam))
    lam, phi = lam[order], phi[:, order]
    E = lin.mass[:, None] * np.abs(phi) ** 2
    E /= E.sum(axis=0, keepdims=True)
    out = Modes(lin=lin, f_hz=np.abs(lam) / (2 * np.pi), f_damped_hz=lam.imag / (2 * np.pi),
                zeta=-lam.real / np.abs(lam), energy=E, shapes=phi, overdamped=overdamped)
    out.shapes = _real_shapes(out, phi)
    return out


def _real_shapes(m: Modes, phi: np.ndarray) -> np.ndarray:
    """Each complex shape rotated to its largest entry's phase and scaled to it (real part)."""
    ref = np.concatenate([m.rows("observed_bounce"), m.rows("observed_pitch")])
    pick = ref if ref.size else np.arange(phi.shape[0])
    k = pick[np.argmax(np.abs(phi[pick]) * np.sqrt(m.lin.mass[pick, None]), axis=0)]
    scale = phi[k, np.arange(phi.shape[1])]
    return (phi / np.where(scale == 0, 1, scale)).real


@dataclass
class SlabModes:
    """What a floating-slab designer reads off the modes at one operating point.

    observed: indices (into Modes) of the modes in which the observed slab holds the largest
    share of the kinetic energy, largest first; band_hz: (lowest, highest) frequency of the
    modes whose energy is mostly in the slabs (share >= slab_share), below f_max_hz; nearby:
    indices of car modes (car share >= 0.5) below f_max_hz."""
    modes: Modes
    observed: np.ndarray
    band_hz: tuple[float, float]
    band_count: int
    nearby: np.ndarray

    @property
    def fundamental(self) -> int:
        """The mode in which the observed slab's bounce participates most (its index)."""
        b = self.modes.share("observed_bounce")
        return int(np.argmax(b))


def slab_modes(m: Modes, f_max_hz: float = 40.0, n_observed: int = 6,
               slab_share: float = 0.5) -> SlabModes:
    """The observed slab's modes, the band of collective slab modes and the car's modes below
    f_max_hz (Hz)."""
    below = m.f_hz <= f_max_hz
    obs = m.share("observed") * below
    order = np.argsort(-obs)
    observed = order[:n_observed][obs[order[:n_observed]] > 0]
    slabby = below & (m.share("slabs") >= slab_share)
    band = (float(m.f_hz[slabby].min()), float(m.f_hz[slabby].max())) if slabby.any() else (np.nan, np.nan)
    car = np.flatnonzero(below & (m.share("car") >= 0.5)) if m.rows("car").size else np.zeros(0, int)
    return SlabModes(modes=m, observed=observed, band_hz=band, band_count=int(slabby.sum()),
                     nearby=car)


def shape_name(m: Modes, i: int) -> str:
    """'bounce' or 'pitch' (the observed slab's larger rigid share in mode i), or 'bending'."""
    b, p = m.share("observed_bounce")[i], m.share("observed_pitch")[i]
    rest = m.share("observed")[i] - b - p
    return max((b, "bounce"), (p, "pitch"), (rest, "bending"))[1]


def isolator_operating_stiffness(model: Model, op: OperatingPoint) -> np.ndarray:
    """K(z_g) (N/m) of the observed slab's isolators at their static displacements (the
    generated isolator law's stiffness)."""
    lay, b = model.layout, model.parameter_blocks
    n_iso = lay.isolators_per_slab
    z = statics.isolator_displacements(model, op.x[:model.n_dof])
    z = z[lay.observed_slab * n_iso:(lay.observed_slab + 1) * n_iso]
    args = [op.p[b[name]][0] for name in ("Kv", "alpha", "L", "l_hat")]
    return np.asarray(isolator_law().K(z.reshape(1, -1), *args), float).ravel()


def single_mass_frequency(model: Model, op: OperatingPoint) -> float:
    """The paper's single-mass estimate (Hz): the observed slab alone on its isolators at their
    operating stiffness, sqrt(sum_g K(z_g) / M_s) / 2 pi — rail, fasteners, neighbouring slabs and
    car left out (for a steel spring it is sqrt(K_v / m) / 2 pi with m = M_s / n_isolators)."""
    M_s = modal_masses(model, op.p)[model.dof_slices["T"].start]
    return float(np.sqrt(isolator_operating_stiffness(model, op).sum() / M_s) / (2 * np.pi))
