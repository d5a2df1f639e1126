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
F2 = [sin; cos](s r pi / S) ((2S + 2) × S, applied to c columns), and one sparse spread back
onto the N modes (Q, 2c nonzeros per mode): 2 (S + 1) S c + 2 N c multiply-adds instead of
N S c. Exact (an identity of the sines), for any local positions x_j, so for uneven layouts too;
the products keep exact derivatives (they are linear CasADi graphs).

Used by generator/assemble.py for A = Phi^T S_f (c = modes per slab) and, when Phi^T Phi is not
diagonal (an uneven layout), for Phi itself (B = I).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class SlabPeriodic:
    """Phi^T kron(I_S, B) in factored form: constant F2 and Q, and their transposes."""
    S: int                # slabs
    c: int                # columns of B (per slab)
    F2: np.ndarray        # [sin; cos](s r pi / S), r = 0..S, s = 0..S-1: (2S + 2) × S
    Q: np.ndarray         # N × (2S + 2) c: sigma_k CB[k, m] and DB[k, m] at residue r_k

    @property
    def F2T(self) -> np.ndarray:
        return np.ascontiguousarray(self.F2.T)

    @property
    def QT(self) -> np.ndarray:
        return np.ascontiguousarray(self.Q.T)

    def dense(self) -> np.ndarray:
        """The N × S c matrix this represents (for checks)."""
        S, c, R = self.S, self.c, self.S + 1
        out = np.zeros((self.Q.shape[0], S * c))
        for m in range(c):
            block = self.Q[:, m * 2 * R:(m + 1) * 2 * R] @ self.F2        # N × S
            out[:, m::c] = block
        return out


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
    ang = np.outer(np.arange(S + 1), np.arange(S)) * np.pi / S
    F2 = np.vstack([np.sin(ang), np.cos(ang)])
    F2[0] = 0.0                                                # sin(0) rows exactly
    F2[S] = 0.0                                                # sin(s pi) = 0, not 1e-16
    R = S + 1
    Q = np.zeros((N, 2 * R * c))
    rows = np.arange(N)
    for m in range(c):
        Q[rows, m * 2 * R + r] = sigma * CB[:, m]
        Q[rows, m * 2 * R + R + r] = DB[:, m]
    return SlabPeriodic(S=S, c=c, F2=F2, Q=Q)


def apply(F2: ca.MX, Q: ca.MX, v: ca.MX, S: int, c: int) -> ca.MX:
    """(Phi^T kron(I_S, B)) v for v ordered slab by slab (index s c + m); N entries."""
    Vt = ca.reshape(v, c, S).T                                  # S × c
    return ca.mtimes(Q, ca.vec(ca.mtimes(F2, Vt)))


def apply_transpose(F2T: ca.MX, QT: ca.MX, w: ca.MX, S: int, c: int) -> ca.MX:
    """(Phi^T kron(I_S, B))^T w for w of N entries; S c entries ordered slab by slab."""
    U = ca.reshape(ca.mtimes(QT, w), 2 * (S + 1), c)
    return ca.vec(ca.mtimes(F2T, U).T)
