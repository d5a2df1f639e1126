"""The rail–fastener products slab by slab: Phi^T kron(I_S, B) without forming it.

Phi[(s, j), k] = sin(k pi x_sj / l_r) is the rail's k-th sine at fastener j of slab s, at
x_sj = s L_s + x_j with the same local positions x_j (m) on every slab and l_r = S L_s. By the
addition theorem, with theta_k = k pi / S and phi_kj = k pi x_j / l_r,

    Phi[(s, j), k] = sin(s theta_k) cos(phi_kj) + cos(s theta_k) sin(phi_kj),

so for a local matrix B (n_f × c; the slab shapes at the fasteners, or the identity)

    (Phi^T kron(I_S, B))[k, (s, m)] = sin(s theta_k) CB[k, m] + cos(s theta_k) DB[k, m],
    CB = cos(phi) B,  DB = sin(phi) B   (N × c).

sin(s theta_k) and cos(s theta_k) repeat in k with period 2S, and k -> 2S - k only flips the
sine's sign: every rail mode k folds onto one of S + 1 residues r (0..S) with a sign sigma_k.
A product with the N × S c matrix then costs one short transform over the slabs,
Y[r] = sum_s V[s] e^(i pi s r / S) (its sine and cosine parts, r = 0..S, c columns), and one
sparse spread back onto the N modes (Q, 2c nonzeros per mode). The transform halves while S is
even (slabs split into even and odd ones, Y[r] = E[r] + e^(i pi r / S) O[r], the halves'
transforms E and O reflected beyond r = S / 2), down to a dense F2 = [sin; cos](s r pi / S0)
at the odd S0: 2 (S0 + 1) S c multiply-adds, plus 2 N c for the spread, instead of N S c.
Exact (identities of the sines), for any local positions x_j, so for uneven layouts too;
the products keep exact derivatives (they are linear CasADi graphs).

The spread is applied residue by residue (ResidueGroups): the modes of one residue read the
same 2c transform entries, so with the modes of residue r as the r-th row of an (S + 1) × n_g
grid, Q u is 2c elementwise products of the grid with a column of u repeated, and Q^T w 2c row
sums; then one gather puts the N modes in order (for Q^T: the grid is filled from w). Before,
Q was multiplied row by row (rowwise.py): a gather of 2c entries per mode, twice the work.

Used by generator/assemble.py for A = Phi^T S_f (c = modes per slab) and, when Phi^T Phi is not
diagonal (an uneven layout), for Phi itself (B = I).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .rowwise import as_call


@dataclass(frozen=True)
class SlabPeriodic:
    """Phi^T kron(I_S, B) in factored form: constant F2 and Q, and their transposes."""
    S: int                # slabs
    c: int                # columns of B (per slab)
    F2: np.ndarray        # folded_transform_matrix(S0), S0 = odd_part(S)
    Q: np.ndarray         # N × (2S + 2) c: sigma_k CB[k, m] and DB[k, m] at residue r_k

    @property
    def F2T(self) -> np.ndarray:
        """[F_A^T, F_B^T] of F2 = [F_A, F_B] (transform_transpose)."""
        n = self.F2.shape[1] // 2
        return np.hstack([self.F2[:, :n].T, self.F2[:, n:].T])

    def groups(self) -> "ResidueGroups":
        """Q by residue, for spread and spread_adjoint."""
        return ResidueGroups.of(self.Q, self.S, self.c)

    def dense(self) -> np.ndarray:
        """The N × S c matrix this represents (for checks)."""
        S, c, R = self.S, self.c, self.S + 1
        out = np.zeros((self.Q.shape[0], S * c))
        F2 = slab_transform_matrix(S)
        for m in range(c):
            out[:, m::c] = self.Q[:, m * 2 * R:(m + 1) * 2 * R] @ F2        # N × S
        return out


@dataclass(frozen=True)
class ResidueGroups:
    """Q (N × (2S + 2) c) by the residue its rows fold onto: the modes of residue r, in order, are
    row r of an R × n_g grid (R = S + 1, n_g the largest group; the grid is read column-major).
    Q's row k has 2c nonzeros, at the entries (m, r_k) of the sine rows and of the cosine rows
    of the transform (column m = 0..c-1). Block j of W (its columns j n_g .. (j + 1) n_g - 1)
    holds them on the grid: the sine entry of column m for j = m, the cosine one for j = c + m;
    0 where the grid is padding."""
    W: np.ndarray         # R × 2c n_g
    pos: np.ndarray       # N: mode k's place on the grid, i R + r_k (its i-th of residue r_k)
    fill: np.ndarray      # R n_g: the mode at each place of the grid, N for the padding
    S: int
    c: int

    @property
    def n_g(self) -> int:
        return self.W.shape[1] // (2 * self.c)

    @classmethod
    def of(cls, Q: np.ndarray, S: int, c: int) -> "ResidueGroups":
        N, R = Q.shape[0], S + 1
        rows = Q.reshape(N, c, 2, R)                       # [k, m, sine / cosine, r]
        r = fold(N, S)[0]
        counts = np.bincount(r, minlength=R)
        n_g = int(counts.max())
        i = np.zeros(N, dtype=int)
        seen = np.zeros(R, dtype=int)
        for k in range(N):
            i[k], seen[r[k]] = seen[r[k]], seen[r[k]] + 1
        pos = i * R + r
        fill = np.full(R * n_g, N)
        fill[pos] = np.arange(N)
        W = np.zeros((R, 2 * c * n_g))
        for half in range(2):
            for m in range(c):
                j = half * c + m
                W[r, j * n_g + i] = rows[np.arange(N), m, half, r]
        if not np.array_equal(np.count_nonzero(Q), np.count_nonzero(W)):
            raise AssertionError("Q has entries off its modes' residues (fold)")
        return cls(W=W, pos=pos, fill=fill, S=S, c=c)

    def blocks(self, W: ca.MX) -> list[ca.MX]:
        """The 2c blocks of W (an MX with W's shape), each R × n_g."""
        n = self.n_g
        return [W[:, j * n:(j + 1) * n] for j in range(2 * self.c)]


def spread(g: ResidueGroups, blocks: list[ca.MX], u: ca.MX) -> ca.MX:
    """Q u (N entries) for u = slab_transform(...) ((2S + 2) c entries); blocks = g.blocks(W)."""
    R, c, n = g.S + 1, g.c, g.n_g
    U = ca.reshape(u, 2 * R, c)
    Z = 0
    for j, B in enumerate(blocks):
        half, m = divmod(j, c)
        Z = Z + B * ca.repmat(U[half * R:(half + 1) * R, m], 1, n)
    return ca.vec(Z)[g.pos.tolist()]


def spread_adjoint(g: ResidueGroups, blocks: list[ca.MX], w: ca.MX) -> ca.MX:
    """Q^T w ((2S + 2) c entries, as slab_transform_adjoint takes them) for w of N entries."""
    R, c, n = g.S + 1, g.c, g.n_g
    grid = ca.reshape(ca.vertcat(w, ca.MX.zeros(1, 1))[g.fill.tolist()], R, n)
    sums = [ca.sum2(B * grid) for B in blocks]
    return ca.vec(ca.horzcat(*[ca.vertcat(sums[m], sums[c + m]) for m in range(c)]))


#: The slab transform halves only a length of at least this many slabs. Below it the dense
#: folded transform (S^2 c multiply-adds, in the vectorised dense kernel) is cheaper than the
#: halved one's gathers, transposes and twiddles: the right-hand side of 86 slabs and 860 modes
#: took 44-51 µs dense against 53-55 µs halved (16 until 2026-12-17). The halved graph's C also
#: made gcc 4x slower on small tracks (8 slabs: 35 s against 9 s for the whole library).
HALVE_FROM = 100


def odd_part(S: int, halve_from: int = HALVE_FROM) -> int:
    """The length of the dense transform at the bottom: S halved while it is even and at least
    `halve_from` (S without its factors of 2 when halve_from is 2)."""
    while S % 2 == 0 and S >= halve_from:
        S //= 2
    return S


def slab_transform_matrix(S: int) -> np.ndarray:
    """[sin; cos](s r pi / S), r = 0..S (rows), s = 0..S-1: (2S + 2) × S, exact zeros where the
    sine vanishes (r = 0 and r = S)."""
    ang = np.outer(np.arange(S + 1), np.arange(S)) * np.pi / S
    F2 = np.vstack([np.sin(ang), np.cos(ang)])
    F2[0] = 0.0
    F2[S] = 0.0                                                # sin(s pi) = 0, not 1e-16
    return F2


def _halves(S: int) -> tuple[np.ndarray, np.ndarray, int]:
    """The rows of the dense transform (sine rows r = 0..S, then cosine rows) that the folded
    product takes from the differences V[s] - V[S - s] (set A: sines of even r, cosines of odd
    r) and from the sums V[s] + V[S - s] (set B: the others), and the pair count h."""
    r = np.arange(S + 1)
    A = np.concatenate([r[r % 2 == 0], S + 1 + r[r % 2 == 1]])
    B = np.concatenate([r[r % 2 == 1], S + 1 + r[r % 2 == 0]])
    return A, B, (S - 1) // 2


def folded_transform_matrix(S: int) -> np.ndarray:
    """The dense transform folded over the slab pairs (s, S - s): [F_A, F_B], each (S + 1) ×
    (h + 1 + [S even]) for h = (S - 1) // 2 pairs: columns s = 1..h (on the differences for the
    rows A of _halves, on the sums for B), then s = 0 and, for even S, s = S / 2. Because
    sin(pi (S - s) r / S) = -(-1)^r sin(pi s r / S) and cos(pi (S - s) r / S) = (-1)^r
    cos(pi s r / S), half the multiply-adds of slab_transform_matrix give the same values."""
    F = slab_transform_matrix(S)
    A, B, h = _halves(S)
    cols = list(range(1, h + 1)) + [0] + ([S // 2] if S % 2 == 0 else [])
    return np.hstack([F[A][:, cols], F[B][:, cols]])


def fold(n_modes: int, S: int) -> tuple[np.ndarray, np.ndarray]:
    """(r_k, sigma_k) for k = 1..n_modes: sin(s k pi / S) = sigma_k sin(s r_k pi / S) and
    cos(s k pi / S) = cos(s r_k pi / S) for every integer s, with r_k in 0..S."""
    r = np.arange(1, n_modes + 1) % (2 * S)
    flip = r > S
    return np.where(flip, 2 * S - r, r), np.where(flip, -1.0, 1.0)


def slab_periodic(kpi: np.ndarray, S: int, L_s: float, x_local, B: np.ndarray) -> SlabPeriodic:
    """The factored form of Phi^T kron(I_S, B) for rail wavenumbers kpi = k pi / l_r (1/m),
    k = 1..N, S slabs of length L_s (m), local fastener positions x_local (m) and B (n_f × c)."""
    x_local = np.asarray(x_local, dtype=float)
    N, c = len(kpi), B.shape[1]
    phi = np.outer(kpi, x_local)                               # N × n_f
    CB, DB = np.cos(phi) @ B, np.sin(phi) @ B                  # N × c
    r, sigma = fold(N, S)
    F2 = folded_transform_matrix(odd_part(S))
    R = S + 1
    Q = np.zeros((N, 2 * R * c))
    rows = np.arange(N)
    for m in range(c):
        Q[rows, m * 2 * R + r] = sigma * CB[:, m]
        Q[rows, m * 2 * R + R + r] = DB[:, m]
    return SlabPeriodic(S=S, c=c, F2=F2, Q=Q)


def _twiddles(S: int, c: int) -> tuple[ca.DM, ca.DM]:
    """cos and sin(pi r / S), r = 0..S, repeated over c columns."""
    ang = np.pi * np.arange(S + 1) / S
    return ca.DM(np.tile(np.cos(ang)[:, None], (1, c))), ca.DM(np.tile(np.sin(ang)[:, None], (1, c)))


def _pairs(V: ca.MX, S: int) -> tuple[ca.MX, ca.MX]:
    """The folded product's inputs from V (S × c): [V[s] - V[S - s]; V[0]; (V[S/2])] and
    [V[s] + V[S - s]; V[0]; (V[S/2])], s = 1..h."""
    h = (S - 1) // 2
    single = [V[0:1, :]] + ([V[S // 2:S // 2 + 1, :]] if S % 2 == 0 else [])
    if h == 0:
        return ca.vertcat(*single), ca.vertcat(*single)
    lo, hi = V[1:h + 1, :], V[list(range(S - 1, S - h - 1, -1)), :]
    return ca.vertcat(lo - hi, *single), ca.vertcat(lo + hi, *single)


def _folded(F2: ca.MX, V: ca.MX, S: int) -> ca.MX:
    """The dense transform of V (S × c) through the folded matrix F2 = [F_A, F_B]."""
    A, B, _ = _halves(S)

    def build(F, X):
        n = F.size2() // 2
        XA, XB = _pairs(X, S)
        Y = ca.vertcat(ca.mtimes(F[:, :n], XA), ca.mtimes(F[:, n:], XB))
        return Y[np.argsort(np.concatenate([A, B])).tolist(), :]
    return as_call(f"slab_transform_{S}", build, F2, V)          # it gathers rows


def _folded_adjoint(F2T: ca.MX, U: ca.MX, S: int) -> ca.MX:
    """The adjoint of _folded: S × c from U ((2S + 2) × c), F2T = [F_A^T, F_B^T]."""
    A, B, h = _halves(S)

    def build(F, X):
        XA = ca.mtimes(F[:, :S + 1], X[A.tolist(), :])
        XB = ca.mtimes(F[:, S + 1:], X[B.tolist(), :])
        single = XA[h:, :] + XB[h:, :]                   # V[0] (and V[S/2])
        if h == 0:
            return single
        M, P = XA[:h, :], XB[:h, :]
        hi = (P - M)[list(range(h - 1, -1, -1)), :]       # V[S - h], ..., V[S - 1]
        return ca.vertcat(single[0:1, :], P + M, single[1:, :], hi)
    return as_call(f"slab_transform_adjoint_{S}", build, F2T, U)


def transform(F2: ca.MX, V: ca.MX, S: int, halve_from: int = HALVE_FROM) -> ca.MX:
    """[sin; cos] parts of Y[r] = sum_s V[s] e^(i pi s r / S), r = 0..S, for V (S × c):
    (2S + 2) × c. Even S of at least `halve_from`: from the transforms of the even and the odd
    slabs (half length); F2 is the folded dense transform of length odd_part(S, halve_from)
    (folded_transform_matrix)."""
    if S % 2 or S < halve_from:
        return _folded(F2, V, S)
    h, c = S // 2, V.size2()
    E = transform(F2, V[0::2, :], h, halve_from)
    O = transform(F2, V[1::2, :], h, halve_from)
    back = list(range(h - 1, -1, -1))                  # rows r > h from h - (r - h) = S - r
    def ext(X, sign):
        return ca.vertcat(X, sign * X[back, :])
    Es, Ec = ext(E[:h + 1, :], -1), ext(E[h + 1:, :], 1)
    Os, Oc = ext(O[:h + 1, :], -1), ext(O[h + 1:, :], 1)
    tc, ts = _twiddles(S, c)
    return ca.vertcat(Es + ts * Oc + tc * Os, Ec + tc * Oc - ts * Os)


def transform_transpose(F2T: ca.MX, U: ca.MX, S: int, halve_from: int = HALVE_FROM) -> ca.MX:
    """The adjoint of transform: for U ((2S + 2) × c, sine rows first), S × c."""
    if S % 2 or S < halve_from:
        return _folded_adjoint(F2T, U, S)
    h, c = S // 2, U.size2()
    Us, Uc = U[:S + 1, :], U[S + 1:, :]
    tc, ts = _twiddles(S, c)
    gOc, gOs = tc * Uc + ts * Us, tc * Us - ts * Uc
    fwd = list(range(S, h, -1))                        # rows S - j, j = 0..h-1
    zero = ca.MX(1, c)
    def ext_t(G, sign):
        return G[:h + 1, :] + sign * ca.vertcat(G[fwd, :], zero)
    Ve = transform_transpose(F2T, ca.vertcat(ext_t(Us, -1), ext_t(Uc, 1)), h, halve_from)
    Vo = transform_transpose(F2T, ca.vertcat(ext_t(gOs, -1), ext_t(gOc, 1)), h, halve_from)
    order = [s // 2 if s % 2 == 0 else h + s // 2 for s in range(S)]
    return ca.vertcat(Ve, Vo)[order, :]


def slab_transform(F2: ca.MX, v: ca.MX, S: int, c: int) -> ca.MX:
    """vec(transform) of v ordered slab by slab (index s c + m): the (2S + 2) c entries that Q
    spreads onto the rail modes (apply)."""
    return ca.vec(transform(F2, ca.reshape(v, c, S).T, S))


def slab_transform_adjoint(F2T: ca.MX, u: ca.MX, S: int, c: int) -> ca.MX:
    """The adjoint of slab_transform: S c entries ordered slab by slab for u = Q^T w."""
    return ca.vec(transform_transpose(F2T, ca.reshape(u, 2 * (S + 1), c), S).T)


def apply(F2: ca.MX, W: ca.MX, g: ResidueGroups, v: ca.MX) -> ca.MX:
    """(Phi^T kron(I_S, B)) v for v ordered slab by slab (index s c + m); N entries. W: g.W as
    an MX (a model input, bound when compiled)."""
    return spread(g, g.blocks(W), slab_transform(F2, v, g.S, g.c))


def apply_transpose(F2T: ca.MX, W: ca.MX, g: ResidueGroups, w: ca.MX) -> ca.MX:
    """(Phi^T kron(I_S, B))^T w for w of N entries; S c entries ordered slab by slab."""
    return slab_transform_adjoint(F2T, spread_adjoint(g, g.blocks(W), w), g.S, g.c)
