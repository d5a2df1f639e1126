"""Zhai's explicit two-step method as compiled loops: many steps per call from Python.

The runtime's NumPy loop (runtime/core/integrate.py, `zhai_chunk`) costs about 21 µs per step
around the compiled right-hand side; this C function runs the same steps with the same
arithmetic, calling the library's `ode` for the accelerations, and returns up to `SAMPLES`
output states per call. It is compiled in a unit of its own without the fast-math flags of
the rest of the library and without contracting a*b + c into fused multiply-adds
(compile.EXACT_CFLAGS), so each operation rounds as NumPy's does: its states are bit-identical to
the NumPy loop's (tests/test_compiled.py).

One step k (0-based, from the chunk start t0), psi = phi = 1/2 except 0 on the first step of
a run (Euler-like start); a = the accelerations at the current state, a_old the previous:

    X <- X + V dt + (1/2 + psi) a dt^2 - psi a_old dt^2
    V <- V + (1 + phi) a dt - phi a_old dt
    a_old <- a;  a <- acc(t0 + (k + 1) dt, X, V)

written as NumPy evaluates it (left to right, ((0.5 + psi) * a) * dt * dt).

zhai_sens_steps runs the same steps on the dynamic design's sensitivity-augmented system
(runtime/optimize/dynamic.py): displacements [X; S_X,1..k], velocities [V; S_V,1..k] and
accelerations [a; S_a,1..k], with S_a,j = da/dx [S_X,j; S_V,j] + da/dp E_j from the library's
ode_jvp, one call per direction j (the first also gives a), as the NumPy loop around the same
function computes them.
"""
from __future__ import annotations

from string import Template

from .c_loops import HEADER, interface, work

NAME = "zhai_steps"
SENS_NAME = "zhai_sens_steps"
SAMPLES = 50            # output states per call: 25 ms at the default 2 kHz output
#: directions of zhai_sens_steps at most: the dynamic design's free variables (Kv, alpha, L,
#: l_hat)
SENS_DIRECTIONS = 4
INPUTS = ("x", "a", "a_old", "p", "t0", "k0", "dt", "every", "n_samples", "first")
SENS_INPUTS = ("x", "a", "a_old", "p", "fwd_p", "n_dir", "t0", "k0", "dt", "every", "n_samples",
               "first")
OUTPUTS = ("X", "a_end", "a_old_end")

_PRELUDE = r"""
/* fstdyn: Zhai's explicit method, ${samples} output states per call (generator/zhai.py) */
""" + HEADER + r"""#define ZS_ND ${nd}
#define ZS_NX ${nx}
#define ZS_NP ${np_}
#define ZS_S ${samples}
"""

_STEPS = r"""

CASADI_SYMBOL_EXPORT int ${name}(const casadi_real** arg, casadi_real** res, casadi_int* iw,
                                casadi_real* w, int mem) {
  casadi_int a_sz = 0, r_sz = 0, iw_sz = 0, w_sz = 0, i, k, s, j, every, n_samples, k0;
  casadi_real *x, *xdot, *a, *a_old, t0, dt, psi, phi;
  const casadi_real **oarg = arg + 10;
  casadi_real **ores = res + 3;
  if (ode_work(&a_sz, &r_sz, &iw_sz, &w_sz)) return 1;
  x = w + w_sz;
  xdot = x + ZS_NX;
  a = xdot + ZS_NX;
  a_old = a + ZS_ND;
  for (i = 0; i < ZS_NX; ++i) x[i] = arg[0] ? arg[0][i] : 0;
  for (i = 0; i < ZS_ND; ++i) a[i] = arg[1] ? arg[1][i] : 0;
  for (i = 0; i < ZS_ND; ++i) a_old[i] = arg[2] ? arg[2][i] : 0;
  t0 = arg[4] ? arg[4][0] : 0;
  k0 = (casadi_int)(arg[5] ? arg[5][0] : 0);
  dt = arg[6] ? arg[6][0] : 0;
  every = (casadi_int)(arg[7] ? arg[7][0] : 1);
  n_samples = (casadi_int)(arg[8] ? arg[8][0] : 0);
  if (n_samples > ZS_S || n_samples < 0 || every < 1) return 1;
  oarg[0] = &t0;        /* replaced by the step's time below */
  oarg[1] = x;
  oarg[2] = arg[3];
  ores[0] = xdot;
  for (s = 0; s < n_samples; ++s) {
    for (j = 0; j < every; ++j) {
      casadi_real t;
      casadi_real *X = x, *V = x + ZS_ND;
      k = k0 + s * every + j;
      psi = phi = (arg[9] && arg[9][0] != 0 && k == 0) ? 0.0 : 0.5;
      for (i = 0; i < ZS_ND; ++i) {
        X[i] = X[i] + V[i] * dt + (0.5 + psi) * a[i] * dt * dt - psi * a_old[i] * dt * dt;
        V[i] = V[i] + (1 + phi) * a[i] * dt - phi * a_old[i] * dt;
        a_old[i] = a[i];
      }
      t = t0 + (casadi_real)(k + 1) * dt;
      oarg[0] = &t;
      if (ode(oarg, ores, iw, w, 0)) return 1;
      for (i = 0; i < ZS_ND; ++i) a[i] = xdot[ZS_ND + i];
    }
    if (res[0]) for (i = 0; i < ZS_NX; ++i) res[0][s * ZS_NX + i] = x[i];
  }
  if (res[1]) for (i = 0; i < ZS_ND; ++i) res[1][i] = a[i];
  if (res[2]) for (i = 0; i < ZS_ND; ++i) res[2][i] = a_old[i];
  return 0;
}
"""

_SENS_SIZES = r"""
#define ZS_K ${directions}
#define ZS_NA (ZS_ND * (1 + ZS_K))       /* displacements of the augmented system, at most */
"""

_SENS_STEPS = r"""
/* the augmented accelerations [a; S_a,1..nk] of the state (X, V) at t, as the NumPy loop's
   DynamicEvaluator takes them: ode_jvp along [S_X,q; S_V,q] and the q-th parameter seed */
static int zss_accelerations(casadi_real t, const casadi_real *X, const casadi_real *V,
                             casadi_int nk, const casadi_real **oarg, casadi_real **ores,
                             const casadi_real *fwd_p, casadi_real *xin, casadi_real *seed,
                             casadi_real *a, casadi_int* iw, casadi_real* w) {
  casadi_int i, q;
  for (i = 0; i < ZS_ND; ++i) { xin[i] = X[i]; xin[ZS_ND + i] = V[i]; }
  oarg[0] = &t;
  oarg[1] = xin;
  oarg[3] = seed;
  for (q = 0; q < nk; ++q) {
    for (i = 0; i < ZS_ND; ++i) {
      seed[i] = X[ZS_ND * (1 + q) + i];
      seed[ZS_ND + i] = V[ZS_ND * (1 + q) + i];
    }
    oarg[4] = fwd_p ? fwd_p + q * ZS_NP : 0;
    if (ode_jvp(oarg, ores, iw, w, 0)) return 1;
    for (i = 0; i < ZS_ND; ++i) a[ZS_ND * (1 + q) + i] = ores[1][ZS_ND + i];
  }
  for (i = 0; i < ZS_ND; ++i) a[i] = ores[0][ZS_ND + i];
  return 0;
}

CASADI_SYMBOL_EXPORT int ${name}(const casadi_real** arg, casadi_real** res, casadi_int* iw,
                                casadi_real* w, int mem) {
  casadi_int a_sz = 0, r_sz = 0, iw_sz = 0, w_sz = 0, i, k, s, j, every, n_samples, k0, nk, na;
  casadi_real *x, *a, *a_old, *xin, *seed, t0, dt, psi, phi;
  const casadi_real **oarg = arg + 12;
  casadi_real **ores = res + 3;
  if (ode_jvp_work(&a_sz, &r_sz, &iw_sz, &w_sz)) return 1;
  nk = (casadi_int)(arg[5] ? arg[5][0] : 0);
  if (nk < 1 || nk > ZS_K) return 1;
  na = ZS_ND * (1 + nk);
  x = w + w_sz;
  a = x + 2 * ZS_NA;
  a_old = a + ZS_NA;
  xin = a_old + ZS_NA;
  seed = xin + ZS_NX;
  ores[0] = seed + ZS_NX;
  ores[1] = ores[0] + ZS_NX;
  for (i = 0; i < 2 * na; ++i) x[i] = arg[0] ? arg[0][i] : 0;
  for (i = 0; i < na; ++i) a[i] = arg[1] ? arg[1][i] : 0;
  for (i = 0; i < na; ++i) a_old[i] = arg[2] ? arg[2][i] : 0;
  t0 = arg[6] ? arg[6][0] : 0;
  k0 = (casadi_int)(arg[7] ? arg[7][0] : 0);
  dt = arg[8] ? arg[8][0] : 0;
  every = (casadi_int)(arg[9] ? arg[9][0] : 1);
  n_samples = (casadi_int)(arg[10] ? arg[10][0] : 0);
  if (n_samples > ZS_S || n_samples < 0 || every < 1) return 1;
  oarg[2] = arg[3];
  for (s = 0; s < n_samples; ++s) {
    for (j = 0; j < every; ++j) {
      casadi_real *X = x, *V = x + na;
      k = k0 + s * every + j;
      psi = phi = (arg[11] && arg[11][0] != 0 && k == 0) ? 0.0 : 0.5;
      for (i = 0; i < na; ++i) {
        X[i] = X[i] + V[i] * dt + (0.5 + psi) * a[i] * dt * dt - psi * a_old[i] * dt * dt;
        V[i] = V[i] + (1 + phi) * a[i] * dt - phi * a_old[i] * dt;
        a_old[i] = a[i];
      }
      if (zss_accelerations(t0 + (casadi_real)(k + 1) * dt, X, V, nk, oarg, ores, arg[4], xin,
                            seed, a, iw, w)) return 1;
    }
    if (res[0]) for (i = 0; i < 2 * na; ++i) res[0][s * 2 * ZS_NA + i] = x[i];
  }
  if (res[1]) for (i = 0; i < na; ++i) res[1][i] = a[i];
  if (res[2]) for (i = 0; i < na; ++i) res[2][i] = a_old[i];
  return 0;
}
"""


def c_source(n_dof: int, n_p: int, samples: int = SAMPLES) -> str:
    """The C unit of zhai_steps for a model of n_dof displacements and n_p parameters:
    inputs x (the state [X; V]), a, a_old, p, t0 (s, the chunk start), k0 (the first step's
    index in the chunk), dt (s), every (steps per output state), n_samples (<= samples),
    first (1 on a run's first chunk); outputs X (n_x × samples, the states after every
    `every` steps; columns past n_samples untouched), a_end and a_old_end."""
    nx = 2 * n_dof
    shapes = dict(zip(INPUTS, [(nx, 1), (n_dof, 1), (n_dof, 1), (n_p, 1), *[(1, 1)] * 6]))
    outs = dict(zip(OUTPUTS, [(nx, samples), (n_dof, 1), (n_dof, 1)]))
    sub = dict(name=NAME, nd=n_dof, nx=nx, np_=n_p, samples=samples)
    return (Template(_PRELUDE).substitute(sub) + interface(NAME, shapes, outs)
            + work(NAME, "ode", len(INPUTS), len(OUTPUTS), 3, 1,
                    "the state [X; V], its derivative and the two accelerations",
                    "2 * ZS_NX + 2 * ZS_ND")
            + Template(_STEPS).substitute(sub))


def sens_c_source(n_dof: int, n_p: int, samples: int = SAMPLES,
                  directions: int = SENS_DIRECTIONS) -> str:
    """The C unit of zhai_sens_steps: zhai_steps' inputs and outputs for the augmented system of
    k = n_dir <= `directions` sensitivity directions, with the parameter seeds fwd_p (n_p ×
    directions, column j the derivative of p along design variable j). The state x holds
    [X; S_X,1..k; V; S_V,1..k] (2 n_dof (1 + k) entries, the rest of its
    2 n_dof (1 + directions) ignored); a and a_old [a; S_a,1..k]; each column of X the same
    layout."""
    na = n_dof * (1 + directions)
    shapes = dict(zip(SENS_INPUTS, [(2 * na, 1), (na, 1), (na, 1), (n_p, 1), (n_p, directions),
                                    *[(1, 1)] * 7]))
    outs = dict(zip(OUTPUTS, [(2 * na, samples), (na, 1), (na, 1)]))
    sub = dict(name=SENS_NAME, nd=n_dof, nx=2 * n_dof, np_=n_p, samples=samples,
               directions=directions)
    return (Template(_PRELUDE).substitute(sub) + Template(_SENS_SIZES).substitute(sub)
            + interface(SENS_NAME, shapes, outs)
            + work(SENS_NAME, "ode_jvp", len(SENS_INPUTS), len(OUTPUTS), 5, 2,
                    "the augmented state, the two augmented accelerations, and ode_jvp's state, "
                    "seed and two results", "4 * ZS_NA + 4 * ZS_NX")
            + Template(_SENS_STEPS).substitute(sub))
