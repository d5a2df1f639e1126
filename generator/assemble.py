"""Assemble the vehicle–rail–slab–isolator model of a ModelSpec into CasADi functions.

Derive small, evaluate wide: the element laws (isolator Eq. 14, Hertz contact, the car's
Lagrange matrices) come from SymPy once and are applied elementwise or per car; the rail and
slab couplings are constant matrices built here with NumPy (Eqs. 9–16):

    q'' + 2 zeta_r w q' + w^2 q = -sum_i F_rs,i Y(x_i) + sum_j p_j Y(x_wj)        (Eq. 11)
    M_s T'' + C_n T' + K_n T     =  sum_i F_rs,i X(x_i) - sum_g F_sf,g X(x_g)     (Eq. 15)
    M u'' + C u' + K u           =  f_g - B p                                     (car)
    F_rs = K_f (Z_r - Z_s) + C_f (Z_r' - Z_s') at the fasteners                  (Eq. 10)
    p_j  = hertz(Z_wj - Z_r(x_wj) - eta(x_wj)),  x_wj = x_front0 + a_j + v t

Rail shapes are Y_k = c_r sin(k pi x / l_r), c_r = sqrt(2 / (m_r l_r)) (Eq. 12). With the
fastener matrix Phi = sin(k pi x_i / l_r) and the slab shapes at the fasteners S_f, the fastener
terms need only G0 = Phi^T Phi (diagonal for equally spaced fasteners), A = Phi^T S_f (rail ×
slab modes) and H = S_f^T S_f (block diagonal) — exact, and far cheaper than forming fastener
forces one by one. The products with A and A^T (and with G0 for an uneven layout) are evaluated
slab by slab (generator/fasteners.py) unless the spec asks for the dense matrices
(rail_products = "dense": the formulation before, kept for comparison).

Every shape, position, frequency and modal stiffness is evaluated by generator/beams.py (the
functions tests/test_beams.py checks against SymPy and mpmath); nothing here recomputes them.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np
import sympy as sp

from . import beams, contact, fasteners, qzs, rowwise, vehicle
from fstdyn.generated.spec import ModelSpec, check
from .symbolic import to_casadi

# Scalar runtime parameters: name -> (unit, meaning). Order is the order in the p vector.
SCALARS = {
    "E_r": ("Pa", "rail Young's modulus"), "I_r": ("m^4", "rail second moment of area"),
    "m_r": ("kg/m", "rail mass per length"), "zeta_r": ("-", "rail modal damping ratio"),
    "K_f": ("N/m", "fastener stiffness"), "C_f": ("N s/m", "fastener damping"),
    "E_s": ("Pa", "slab Young's modulus"), "rho_s": ("kg/m^3", "slab density"),
    "w_s": ("m", "slab width per rail (half slab)"), "t_s": ("m", "slab thickness"),
    "zeta_s": ("-", "slab bending modal damping ratio"),
    "Kv": ("N/m", "PSE stiffness per isolator"), "alpha": ("-", "NSE/PSE stiffness ratio nK_h/K_v"),
    "L": ("m", "NSE free length"), "l_hat": ("-", "NSE length ratio l/L"),
    "Cv": ("N s/m", "PSE damping per isolator"),
    "M_c": ("kg", "car body mass per rail"), "J_c": ("kg m^2", "car body pitch inertia per rail"),
    "M_t": ("kg", "bogie mass per rail"), "J_t": ("kg m^2", "bogie pitch inertia per rail"),
    "M_w": ("kg", "wheelset mass per rail"), "K_pz": ("N/m", "primary stiffness per wheel"),
    "C_pz": ("N s/m", "primary damping per wheel"), "K_sz": ("N/m", "secondary stiffness per bogie side"),
    "C_sz": ("N s/m", "secondary damping per bogie side"), "g": ("m/s^2", "gravity"),
    "contact": ("m/N^(2/3) or N/m", "Hertz constant G_H, or k_H for the linear law"),
    "v": ("m/s", "train speed"), "x_front0": ("m", "first wheel position at t = 0"),
}


@dataclass
class Layout:
    """Sizes and index ranges of a model's state and parameter vectors."""
    N: int          # rail modes
    S: int          # slabs
    Ms: int         # modes per slab (bounce, pitch, bending)
    Nc: int         # cars
    Nl: int         # constant moving loads
    n_coef: int     # irregularity B-spline coefficients

    @property
    def nT(self) -> int:
        return self.S * self.Ms

    @property
    def n_dof(self) -> int:
        return self.N + self.nT + 10 * self.Nc

    @property
    def n_wheels(self) -> int:
        return 4 * self.Nc


def irregularity_knots(spec: ModelSpec) -> np.ndarray:
    """Clamped cubic knot vector over the whole rail (m); n_coef = len(knots) - 4."""
    n = max(1, int(np.ceil(spec.rail_length / spec.irregularity.knot_spacing)))
    inner = np.linspace(0.0, spec.rail_length, n + 1)
    return np.concatenate([[0.0] * 3, inner, [spec.rail_length] * 3])


def layout(spec: ModelSpec) -> Layout:
    return Layout(N=spec.rail.n_modes, S=spec.slab.n_slabs, Ms=2 + spec.slab.n_bending,
                  Nc=spec.train.n_cars, Nl=spec.train.n_moving_loads,
                  n_coef=len(irregularity_knots(spec)) - 4)


def parameter_layout(spec: ModelSpec) -> list[tuple[str, int, str, str]]:
    """(name, size, unit, meaning) of each block of the parameter vector p, in order."""
    lay = layout(spec)
    blocks = [(n, 1, u, m) for n, (u, m) in SCALARS.items()]
    blocks += [("P_load", lay.Nl, "N", "constant moving loads (downward)"),
               ("x_load0", lay.Nl, "m", "moving load positions at t = 0"),
               ("eta_coef", lay.n_coef, "m", "irregularity B-spline coefficients (downward)")]
    return blocks


def state_names(spec: ModelSpec) -> list[tuple[str, str]]:
    """(name, unit) of each state: displacements, then velocities."""
    lay = layout(spec)
    slab_modes = ["bounce", "pitch"] + [f"bend{n}" for n in range(1, lay.Ms - 1)]
    d = [(f"q_{k}", "m kg^0.5") for k in range(1, lay.N + 1)]
    d += [(f"T_{s}_{m}", "m") for s in range(lay.S) for m in slab_modes]
    d += [(f"{n}_{c}", "rad" if n.startswith("beta") else "m")
          for c in range(lay.Nc) for n in vehicle.COORDINATE_NAMES]
    v = [(f"d{n}/dt", f"{u}/s") for n, u in d]
    return d + v


def _unpack(p: ca.MX, spec: ModelSpec) -> dict[str, ca.MX]:
    out, i = {}, 0
    for name, size, _, _ in parameter_layout(spec):
        out[name] = p[i:i + size]
        i += size
    return out


def parameter_size(spec: ModelSpec) -> int:
    return sum(size for _, size, _, _ in parameter_layout(spec))


#: The coupling |G_nm| / sqrt(G_nn G_mm) from which TrackMatrices.G0n keeps an entry of Phi^T Phi.
G0N_COUPLING = 0.3
#: Entries per row up to which Phi^T Phi is multiplied as the sparse matrix it is (uniform
#: fasteners: 1 up to n_f modes, at most 3 above) rather than as Phi^T (Phi w) slab by slab.
G0_SPARSE_PER_ROW = 4


@dataclass
class TrackMatrices:
    """Constant matrices of the rail–fastener–slab–isolator coupling (dimensionless shapes).

    The rail–slab products use either the dense A = Phi^T S_f (rail_products = "dense") or
    its factored form slab by slab (generator/fasteners.py, the default). G0 = Phi^T Phi is
    sparse for equally spaced fasteners (diagonal up to n_f modes, the pairs of modes that alias
    at the fasteners above); for an uneven layout it is dense, the factored path computes G0 w as
    Phi^T (Phi w), and G0n (its strong entries) serves the Newton-matrix approximation."""
    kpi: np.ndarray          # k pi / l_r (1/m), k = 1..N
    G0: np.ndarray           # Phi^T Phi (N × N; for uniform fasteners diagonal, or the alias pairs above n_f)
    A: np.ndarray            # Phi^T S_f (N × nT, dense)
    H: np.ndarray            # S_f^T S_f (nT × nT, block diagonal)
    Sg: np.ndarray           # slab shapes at the isolators (S n_iso × nT, block diagonal)
    n_fasteners: int = 0     # along the whole rail
    factored: bool = False   # products through fA (and fPhi) instead of A (and G0)
    fA: fasteners.SlabPeriodic | None = None       # A = Phi^T S_f slab by slab
    fPhi: fasteners.SlabPeriodic | None = None     # Phi^T slab by slab (uneven layouts only)
    H_slab: np.ndarray | None = None                # one slab's block of H (Ms × Ms)
    Sg_slab: np.ndarray | None = None               # one slab's block of Sg (n_iso × Ms)

    @property
    def AT(self) -> np.ndarray:
        return np.ascontiguousarray(self.A.T)

    @property
    def G0_sparse(self) -> bool:
        """True if G0 = Phi^T Phi has at most G0_SPARSE_PER_ROW entries per row: always for
        uniform fasteners (diagonal up to n_f modes, the alias pairs above), when G0 w is a
        sparse product and serves the Newton-matrix approximation as it is."""
        return bool(np.count_nonzero(self.G0) <= G0_SPARSE_PER_ROW * len(self.kpi))

    @property
    def quasi_static_from(self) -> int:
        """Index of the first rail mode without inertia in the IDAS oracle: the first above the
        fastener count (N when there is none; generator/newton.py)."""
        return min(len(self.kpi), self.n_fasteners)

    @property
    def G0n(self) -> np.ndarray:
        """The rail block of the Newton-matrix approximation: G0 among the first-order modes
        (k >= quasi_static_from), whose velocities are algebraic and have no inertia to
        dominate the block, and elsewhere the entries that couple two modes strongly,
        |G_nm| >= G0N_COUPLING sqrt(G_nn G_mm). For uniform fasteners that is G0 itself
        (diagonal, plus the pairs of modes that alias at the fasteners above n_f, whose
        columns of Phi are equal up to sign); for an uneven layout, the first-order block and a
        few entries per row around the aliases. With the aliases dropped the modified Newton
        iteration does not contract."""
        d = np.sqrt(np.abs(np.diag(self.G0)))
        keep = np.abs(self.G0) >= G0N_COUPLING * np.outer(d, d)
        kc = self.quasi_static_from
        keep[kc:, kc:] = True
        np.fill_diagonal(keep, True)
        return np.where(keep, self.G0, 0.0)

    def constant_names(self) -> tuple[str, ...]:
        """The constant matrices the model's functions take (stored once, in npz)."""
        names = ["H", "Sg"]
        if self.factored:
            names += ["SgT", "F2", "F2T", "QA_grid"]
            names += ["G0"] if self.G0_sparse else ["QP_grid"]
        else:
            names += ["G0", "A", "AT"]
        if not self.G0_sparse:
            names.append("G0n")
        return tuple(names)

    @property
    def slab_blocks(self) -> dict[str, np.ndarray]:
        """The factored path's block-diagonal constants by their one slab's block: H, Sg and
        Sg^T are kron(I_S, B), whose product with v is B times v slab by slab (a small dense
        product, ModelGraph.times); the dense path keeps CasADi's sparse products."""
        if not self.factored:
            return {}
        return {"H": self.H_slab, "Sg": self.Sg_slab, "SgT": np.ascontiguousarray(self.Sg_slab.T)}

    def _matrices(self) -> dict[str, np.ndarray]:
        table = {"SgT": lambda: np.ascontiguousarray(self.Sg.T), "F2": lambda: self.fA.F2, "F2T": lambda: self.fA.F2T,
                 "QA_grid": lambda: self.grid_A.W, "QP_grid": lambda: self.grid_Phi.W}
        return {n: table[n]() if n in table else getattr(self, n) for n in self.constant_names()}

    @cached_property
    def grid_A(self) -> fasteners.ResidueGroups:
        """fA's spread by residue (fasteners.spread)."""
        return self.fA.groups()

    @cached_property
    def grid_Phi(self) -> fasteners.ResidueGroups:
        """fPhi's spread by residue (uneven layouts only)."""
        return self.fPhi.groups()

    @cached_property
    def row_wise(self) -> dict[str, rowwise.RowWise]:
        """The factored path's sparse constants, multiplied row by row (generator/rowwise.py);
        the dense path ("the formulation before") keeps CasADi's sparse products."""
        if not self.factored:
            return {}
        return {n: rowwise.RowWise.of(a) for n, a in self._matrices().items()
                if n not in self.slab_blocks and not n.endswith("_grid") and rowwise.worth_it(a)}

    def input_name(self, name: str) -> str:
        """The emitted functions' input for the matrix `name`: `<name>_slab` (its one slab's
        block) if it is one of slab_blocks, `<name>_rows` (its RowWise.coef) if one of
        row_wise, else `name`."""
        if name in self.slab_blocks:
            return f"{name}_slab"
        return f"{name}_rows" if name in self.row_wise else name

    def constants(self) -> dict[str, np.ndarray]:
        """The large matrices, passed to the emitted functions as inputs (stored once, in npz),
        by input_name: one slab's block of those in slab_blocks, the row-wise coefficients of
        those in row_wise."""
        blocks = self.slab_blocks
        return {self.input_name(n): blocks[n] if n in blocks else
                self.row_wise[n].coef if n in self.row_wise else a
                for n, a in self._matrices().items()}


def _mv_t(MT, v):
    """M v computed as (v^T M^T)^T from M^T: CasADi's dense kernel then runs over contiguous
    columns (a plain M v is strided, and M^T v would first copy a transpose of M)."""
    return ca.mtimes(v.T, MT).T


def track_matrices(spec: ModelSpec) -> TrackMatrices:
    lay, sl = layout(spec), spec.slab
    xf_local = np.asarray(spec.fastener_local)
    kpi = beams.rail_wavenumbers(lay.N, spec.rail_length)
    Phi = beams.rail_sines(lay.N, spec.rail_length,
                           beams.track_fastener_positions(lay.S, sl.length, xf_local))
    G0 = Phi.T @ Phi
    G0[np.abs(G0) < 1e-12 * np.abs(G0).max()] = 0.0          # exact zeros of the discrete orthogonality
    Sf_block = beams.slab_shapes(sl.n_bending, sl.length, xf_local)
    Sf = np.kron(np.eye(lay.S), Sf_block)
    Sg_block = beams.slab_shapes(sl.n_bending, sl.length, np.asarray(sl.isolator_positions))
    H = Sf.T @ Sf
    H[np.abs(H) < 1e-14 * np.abs(H).max()] = 0.0
    H_slab = Sf_block.T @ Sf_block
    H_slab[np.abs(H_slab) < 1e-14 * np.abs(H).max()] = 0.0
    mats = TrackMatrices(kpi=kpi, G0=G0, A=Phi.T @ Sf, H=H, Sg=np.kron(np.eye(lay.S), Sg_block),
                         n_fasteners=Phi.shape[0], H_slab=H_slab, Sg_slab=Sg_block)
    if spec.rail_products == "factored":
        mats.factored = True
        mats.fA = fasteners.slab_periodic(kpi, lay.S, sl.length, xf_local, Sf_block)
        if not mats.G0_sparse:
            mats.fPhi = fasteners.slab_periodic(kpi, lay.S, sl.length, xf_local, np.eye(len(xf_local)))
    return mats


def multiple_angle_sines(theta: ca.MX, n: int) -> tuple[ca.MX, ca.MX]:
    """(sin(k theta), cos(k theta)) for k = 1..n as two columns, theta in rad.

    By the addition theorem in blocks of b = ceil(sqrt(n)): k = i b + j gives
    sin(k theta) = sin(i b theta) cos(j theta) + cos(i b theta) sin(j theta), so 2 (b + n / b)
    sines and cosines (84 at n = 430) instead of 2n; each value is a sum of two products of
    correctly rounded ones, within a few units of round-off of sin(k theta) itself."""
    b = max(1, int(np.ceil(np.sqrt(n))))
    nb = -(-(n + 1) // b)                                   # blocks covering k = 0..n
    j = ca.DM(np.arange(b)) * theta                         # b × 1: j theta, j = 0..b-1
    i = ca.DM(np.arange(nb) * b).T * theta                  # 1 × nb: i b theta
    sj, cj, si, ci = ca.sin(j), ca.cos(j), ca.sin(i), ca.cos(i)
    sin_k = ca.vec(ca.mtimes(cj, si) + ca.mtimes(sj, ci))   # b × nb: k = i b + j, j fastest
    cos_k = ca.vec(ca.mtimes(cj, ci) - ca.mtimes(sj, si))
    return sin_k[1:n + 1], cos_k[1:n + 1]


def rail_sincos(x: ca.MX, kpi: np.ndarray, spec: ModelSpec) -> tuple[ca.MX, ca.MX]:
    """(sin, cos)(k pi x / l_r), k = 1..N, at a rail position x (m): blocked multiple-angle sines
    (multiple_angle_sines), or 2N sines and cosines for rail_products = "dense"."""
    if spec.rail_products == "dense":
        kx = x * ca.DM(kpi)
        return ca.sin(kx), ca.cos(kx)
    return multiple_angle_sines(x * np.pi / spec.rail_length, len(kpi))


def _symbol_like(name: str, a: np.ndarray) -> ca.MX:
    """An MX input with the nonzero pattern of `a`, so products with it stay sparse; a matrix
    that is mostly nonzero gets a dense pattern, so CasADi uses its dense product kernel."""
    sp = ca.sparsify(ca.DM(a)).sparsity()
    return ca.MX.sym(name, *a.shape) if sp.nnz() > 0.5 * a.size else ca.MX.sym(name, sp)


def _elementwise(expr: sp.Expr, symbols: list[sp.Symbol]):
    """A SymPy scalar law as a callable on CasADi vectors (elementwise)."""
    return to_casadi(symbols, expr)


def _car_matrices(P: dict[str, ca.MX], spec: ModelSpec):
    """The car's M (diagonal), C, K, f_g, B as CasADi expressions of the parameters."""
    car = vehicle.derive_car()
    syms = [car.params[n] for n in vehicle.PARAMETER_NAMES]
    t = spec.train
    vals = {"l_c": t.bogie_spacing / 2, "l_t": t.wheelbase / 2}
    args = [vals[n] if n in vals else P[n] for n in vehicle.PARAMETER_NAMES]

    def mat(m: sp.ImmutableMatrix):
        f = to_casadi(syms, list(m))
        entries = f(*args)
        return ca.vertcat(*[ca.horzcat(*entries[r * m.cols:(r + 1) * m.cols]) for r in range(m.rows)])

    M = car.M
    if any(M[i, j] != 0 for i in range(M.rows) for j in range(M.cols) if i != j):
        raise AssertionError("the car's mass matrix is expected diagonal")
    M_diag = mat(sp.ImmutableMatrix([M[i, i] for i in range(M.rows)]))
    return M_diag, mat(car.C), mat(car.K), mat(car.f_g), ca.DM(np.array(car.B.tolist(), float))


class ModelGraph:
    """The symbolic model: states x, algebraic contact forces z, parameters p, time t."""

    def __init__(self, spec: ModelSpec):
        self.spec = check(spec)
        self.lay = lay = layout(spec)
        self.mats = mats = track_matrices(spec)
        self.consts = {n: _symbol_like(n, a) for n, a in mats.constants().items()}
        self.C = type("Consts", (), self.consts)
        self.knots = irregularity_knots(spec)
        self.t = ca.MX.sym("t")
        self.x = ca.MX.sym("x", 2 * lay.n_dof)
        self.z = ca.MX.sym("z", lay.n_wheels)
        self.p = ca.MX.sym("p", parameter_size(spec))
        P = self.P = _unpack(self.p, spec)
        nd = lay.n_dof
        d, v = self.x[:nd], self.x[nd:]
        self.q, self.T, self.u = d[:lay.N], d[lay.N:lay.N + lay.nT], d[lay.N + lay.nT:]
        self.qd, self.Td, self.ud = v[:lay.N], v[lay.N:lay.N + lay.nT], v[lay.N + lay.nT:]
        sl = spec.slab
        self.c_r = ca.sqrt(2.0 / (P["m_r"] * spec.rail_length))
        self.I_s = P["w_s"] * P["t_s"] ** 3 / 12
        self.M_s = P["rho_s"] * P["w_s"] * P["t_s"] * sl.length
        self.omega2_r = beams.rail_omega2(lay.N, P["E_r"], P["I_r"], P["m_r"], spec.rail_length)
        self.K_n = ca.repmat(beams.slab_modal_stiffness(sl.n_bending, P["E_s"], self.I_s, sl.length),
                             lay.S, 1)
        # sqrt(K_n M_s) for modal damping, with the square root of the rigid modes' zero taken
        # numerically: a symbolic sqrt(0) has an infinite derivative and poisons AD with NaN.
        bend4 = np.tile(beams.slab_bend4(sl.n_bending), lay.S)
        self.sqrt_KM_s = ca.sqrt(P["E_s"] * self.I_s / sl.length ** 3 * self.M_s) * ca.DM(np.sqrt(bend4))
        a = np.asarray(spec.wheel_offsets()) if lay.Nc else np.zeros(0)
        self.x_w = P["x_front0"] + ca.DM(a) + P["v"] * self.t
        self.x_load = P["x_load0"] + P["v"] * self.t
        self.x_ref = P["x_front0"] + P["v"] * self.t                   # first wheel (m)
        self.sin_ref, self.cos_ref = rail_sincos(self.x_ref, mats.kpi, spec)
        ang = np.outer(mats.kpi, a)
        self.CS_w = ca.DM(np.vstack([np.cos(ang), np.sin(ang)]))      # 2N × n_w, constant
        if not mats.factored:                                          # the N × n_w sines
            self.WT = (ca.repmat(self.sin_ref, 1, len(a)) * ca.DM(np.cos(ang))
                       + ca.repmat(self.cos_ref, 1, len(a)) * ca.DM(np.sin(ang)))
        self.W_load = ca.sin(ca.mtimes(self.x_load, ca.DM(mats.kpi).T))

    # The wheels' rail sines sin(k pi (x_ref + a_j) / l_r) by the addition theorem: from the 2N
    # sines and cosines of the first wheel's position (sin_ref, cos_ref) and the constant
    # cos, sin(k pi a_j / l_r) of the offsets a_j (CS_w), never formed as an N × n_w matrix.
    # (rail_products = "dense": through the N × n_w matrix WT, as before.)
    def rail_at_wheels(self, w: ca.MX) -> ca.MX:
        """sum_k w_k sin(k pi x_wj / l_r) at each wheel j (n_w) for rail-mode values w (N)."""
        if not self.mats.factored:
            return _mv_t(self.WT, w)
        return _mv_t(self.CS_w, ca.vertcat(w * self.sin_ref, w * self.cos_ref))

    def wheels_on_rail(self, f: ca.MX) -> ca.MX:
        """sum_j f_j sin(k pi x_wj / l_r) for each rail mode k (N) of wheel values f (n_w)."""
        if not self.mats.factored:
            return ca.mtimes(self.WT, f)
        y = ca.mtimes(self.CS_w, f)
        N = self.lay.N
        return self.sin_ref * y[:N] + self.cos_ref * y[N:]

    # --- element pieces ---------------------------------------------------------------
    def eta(self) -> ca.MX:
        """Irregularity under each wheel (m, downward), cubic B-spline in x_w."""
        knots = [self.knots.tolist()]
        return ca.vertcat(*[ca.bspline(self.x_w[j], self.P["eta_coef"], knots, [3], 1, {})
                            for j in range(self.lay.n_wheels)])

    def compression(self) -> ca.MX:
        """dz = Z_w − Z_r(x_w) − eta(x_w) (m), positive when the wheel presses on the rail."""
        Zw = ca.reshape(self.u, 10, self.lay.Nc)[6:, :]
        Zr = self.c_r * self.rail_at_wheels(self.q)
        return ca.vec(Zw) - Zr - self.eta()

    def contact_force(self) -> ca.MX:
        law, const = contact.LAWS[self.spec.contact]
        f = _elementwise(law(), [contact.dz, const])
        return f(self.compression(), self.P["contact"])

    def isolator_force(self, slab: int | None = None) -> ca.MX:
        """Eq. 14 at every isolator (N, upward on the slab), or at those of one slab."""
        f = _elementwise(qzs.isolator_force(), [qzs.x, qzs.xdot, qzs.Kv, qzs.alpha, qzs.L, qzs.l_hat, qzs.Cv])
        if slab is None:
            z, zd = self.times("Sg", self.T), self.times("Sg", self.Td)
        else:
            sel, Sg = self.slab_modes(slab), ca.DM(self.mats.Sg_slab)
            z, zd = ca.mtimes(Sg, self.T[sel]), ca.mtimes(Sg, self.Td[sel])
        P = self.P
        return f(z, zd, P["Kv"], P["alpha"], P["L"], P["l_hat"], P["Cv"])

    def times(self, name: str, v: ca.MX) -> ca.MX:
        """The constant matrix `name` (TrackMatrices.constant_names) times v: one slab's block
        times v slab by slab if it is one of TrackMatrices.slab_blocks, row by row if one of
        TrackMatrices.row_wise, else CasADi's product."""
        mats = self.mats
        if name in mats.slab_blocks:
            B = self.consts[mats.input_name(name)]
            return ca.vec(ca.mtimes(B, ca.reshape(v, B.size2(), self.lay.S)))
        if name in mats.row_wise:
            return rowwise.matvec(self.consts[mats.input_name(name)], mats.row_wise[name], v,
                                  f"{name}_rows")
        return ca.mtimes(self.consts[name], v)

    def accelerations(self, p_w: ca.MX, coupled: bool = True) -> ca.MX:
        """Generalised accelerations of rail, slabs and cars for wheel forces p_w (N).

        coupled=False drops the rail–slab fastener coupling (the dense A blocks): what is left
        has a block-diagonal Jacobian, the Newton-matrix approximation of generator/newton.py."""
        P, lay = self.P, self.lay
        q, qd, T, Td = self.q, self.qd, self.T, self.Td
        rail_mix = P["K_f"] * q + P["C_f"] * qd                  # rail side of Eq. 10
        slab_mix = P["K_f"] * T + P["C_f"] * Td                  # slab side of Eq. 10
        w_r = ca.sqrt(P["E_r"] * P["I_r"] / P["m_r"]) * ca.DM(self.mats.kpi ** 2)
        rail_from_slab = self._rail_from_slab(slab_mix) if coupled else 0
        slab_from_rail = self.c_r * self._slab_from_rail(rail_mix) if coupled else 0
        qdd = (-self.c_r * (self.c_r * self._rail_from_rail(rail_mix, coupled) - rail_from_slab)
               - self.omega2_r * q - 2 * P["zeta_r"] * w_r * qd
               + self.c_r * self.wheels_on_rail(p_w))
        if lay.Nl:
            qdd += self.c_r * ca.mtimes(self.W_load.T, P["P_load"])
        F_iso = self.isolator_force()
        Tdd = (slab_from_rail - self.times("H", slab_mix)
               - self.K_n * T - 2 * P["zeta_s"] * self.sqrt_KM_s * Td
               - self._slab_from_isolators(F_iso)) / self.M_s
        parts = [qdd, Tdd]
        if lay.Nc:
            M_d, C, K, f_g, B = _car_matrices(P, self.spec)
            U = ca.reshape(self.u, 10, lay.Nc)
            Ud = ca.reshape(self.ud, 10, lay.Nc)
            Pw = ca.reshape(p_w, 4, lay.Nc)
            rhs = ca.repmat(f_g, 1, lay.Nc) - ca.mtimes(B, Pw) - ca.mtimes(C, Ud) - ca.mtimes(K, U)
            parts.append(ca.vec(rhs / ca.repmat(M_d, 1, lay.Nc)))
        return ca.vertcat(*parts)

    def slab_modes(self, slab: int) -> slice:
        """The modal coordinates of slab `slab` within the slab modes T."""
        return slice(slab * self.lay.Ms, (slab + 1) * self.lay.Ms)

    def slab_accelerations(self, slab: int) -> ca.MX:
        """The modal accelerations of one slab (its rows of `accelerations`), from that slab's
        columns of A = Phi^T S_f and its own blocks of H and Sg: the slab's accelerations do not
        depend on the wheels, and the rest of the track is not needed for them."""
        P, mats = self.P, self.mats
        sel = self.slab_modes(slab)
        T, Td = self.T[sel], self.Td[sel]
        rail_mix = P["K_f"] * self.q + P["C_f"] * self.qd
        slab_mix = P["K_f"] * T + P["C_f"] * Td
        from_rail = self.c_r * _mv_t(ca.DM(np.ascontiguousarray(mats.A[:, sel])), rail_mix)
        return (from_rail - ca.mtimes(ca.DM(mats.H_slab), slab_mix)
                - self.K_n[sel] * T - 2 * P["zeta_s"] * self.sqrt_KM_s[sel] * Td
                - ca.mtimes(ca.DM(mats.Sg_slab).T, self.isolator_force(slab))) / self.M_s

    def _slab_from_isolators(self, F_iso: ca.MX) -> ca.MX:
        """Sg^T F_iso (nT): the isolator forces on the slab modes."""
        if "SgT" in self.mats.constant_names():
            return self.times("SgT", F_iso)
        return ca.mtimes(self.C.Sg.T, F_iso)

    # --- the rail–fastener products (dense or factored, spec.rail_products) -----------
    def _rail_from_slab(self, v: ca.MX) -> ca.MX:
        """A v = Phi^T S_f v (N) for slab-mode values v (nT)."""
        if not self.mats.factored:
            return _mv_t(self.C.AT, v)
        return fasteners.apply(self.C.F2, self.C.QA_grid, self.mats.grid_A, v)

    def _slab_from_rail(self, w: ca.MX) -> ca.MX:
        """A^T w = S_f^T Phi w (nT) for rail-mode values w (N)."""
        if not self.mats.factored:
            return _mv_t(self.C.A, w)
        return fasteners.apply_transpose(self.C.F2T, self.C.QA_grid, self.mats.grid_A, w)

    def _rail_from_rail(self, w: ca.MX, coupled: bool = True) -> ca.MX:
        """G0 w = Phi^T Phi w (N); its strong entries G0n only for coupled=False (the
        Newton-matrix approximation, sparse for an uneven layout too)."""
        if self.mats.G0_sparse:
            return self.times("G0", w)
        if not coupled:
            return self.times("G0n", w)
        if not self.mats.factored:
            return ca.mtimes(self.C.G0, w)
        g, W = self.mats.grid_Phi, self.C.QP_grid
        return fasteners.apply(self.C.F2, W, g, fasteners.apply_transpose(self.C.F2T, W, g, w))

    # --- model functions ---------------------------------------------------------------
    def ode(self) -> ca.MX:
        nd = self.lay.n_dof
        return ca.vertcat(self.x[nd:], self.accelerations(self.contact_force()))

    def dae(self) -> tuple[ca.MX, ca.MX]:
        """Semi-explicit DAE: contact forces z are algebraic states, 0 = z − law(dz(x))."""
        nd = self.lay.n_dof
        return ca.vertcat(self.x[nd:], self.accelerations(self.z)), self.z - self.contact_force()

    def outputs(self) -> dict[str, ca.MX]:
        """Responses at the observed slab (m, m/s^2, N) and the wheel–rail forces."""
        spec, lay, P = self.spec, self.lay, self.P
        o, sl = spec.observed_slab, spec.slab
        pts = np.asarray(spec.output.slab_points)
        Phi_o = beams.slab_shapes(sl.n_bending, sl.length, pts)
        sel = self.slab_modes(o)
        x_pts = o * sl.length + pts
        Y_pts = ca.DM(beams.rail_sines(lay.N, spec.rail_length, x_pts))
        F_iso = self.isolator_force(o)
        return {"Z_r": self.c_r * ca.mtimes(Y_pts, self.q),
                "Z_s": ca.mtimes(ca.DM(Phi_o), self.T[sel]),
                "A_s": ca.mtimes(ca.DM(Phi_o), self.slab_accelerations(o)),
                "P_w": self.contact_force(),
                "dz": self.compression(),
                "F_iso": F_iso,
                "F_iso_total": ca.sum1(F_iso)}

    def functions(self) -> dict[str, ca.Function]:
        """The emitted functions; each takes the constant matrices as trailing inputs. No
        Jacobians: the runtime takes exact derivatives from the compiled directional derivatives
        (generator/emit.py), which build faster and load in no time."""
        t, x, z, p = self.t, self.x, self.z, self.p
        cs, cn = list(self.consts.values()), list(self.consts)
        rhs = self.ode()
        ode_alg = self.dae()
        out = self.outputs()

        def fn(name, ins, in_names, outs, out_names):
            return ca.Function(name, ins + cs, outs, in_names + cn, out_names)

        return {
            "ode": fn("ode", [t, x, p], ["t", "x", "p"], [rhs], ["xdot"]),
            "dae": fn("dae", [t, x, z, p], ["t", "x", "z", "p"], list(ode_alg), ["ode", "alg"]),
            "outputs": fn("outputs", [t, x, p], ["t", "x", "p"], list(out.values()), list(out)),
        }
