"""Zhai's explicit two-step method as a compiled loop: many steps per call from Python.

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
"""
from __future__ import annotations

NAME = "zhai_steps"
SAMPLES = 50            # output states per call: 25 ms at the default 2 kHz output
INPUTS = ("x", "a", "a_old", "p", "t0", "k0", "dt", "every", "n_samples", "first")
OUTPUTS = ("X", "a_end", "a_old_end")

_C = r"""
/* fstdyn: Zhai's explicit method, {samples} output states per call (generator/zhai.py) */
#ifndef casadi_real
#define casadi_real double
#endif
#ifndef casadi_int
#define casadi_int long long int
#endif
#ifndef CASADI_SYMBOL_EXPORT
#define CASADI_SYMBOL_EXPORT
#endif
#define ZS_ND {nd}
#define ZS_NX {nx}
#define ZS_NP {np_}
#define ZS_S {samples}

int ode(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
int ode_work(casadi_int *sz_arg, casadi_int* sz_res, casadi_int *sz_iw, casadi_int *sz_w);

static const casadi_int zs_sp_nx[4] = {{ZS_NX, 1, 0, ZS_NX}};
static const casadi_int zs_sp_nd[4] = {{ZS_ND, 1, 0, ZS_ND}};
static const casadi_int zs_sp_np[4] = {{ZS_NP, 1, 0, ZS_NP}};
static const casadi_int zs_sp_1[4] = {{1, 1, 0, 1}};
static const casadi_int zs_sp_X[3 + ZS_S] = {{ZS_NX, ZS_S, 0{colind}}};

CASADI_SYMBOL_EXPORT casadi_int {name}_n_in(void) {{ return 10; }}
CASADI_SYMBOL_EXPORT casadi_int {name}_n_out(void) {{ return 3; }}

CASADI_SYMBOL_EXPORT const char* {name}_name_in(casadi_int i) {{
  static const char* names[10] = {{{names_in}}};
  return i >= 0 && i < 10 ? names[i] : 0;
}}

CASADI_SYMBOL_EXPORT const char* {name}_name_out(casadi_int i) {{
  static const char* names[3] = {{{names_out}}};
  return i >= 0 && i < 3 ? names[i] : 0;
}}

CASADI_SYMBOL_EXPORT const casadi_int* {name}_sparsity_in(casadi_int i) {{
  switch (i) {{
    case 0: return zs_sp_nx;
    case 1: case 2: return zs_sp_nd;
    case 3: return zs_sp_np;
    case 4: case 5: case 6: case 7: case 8: case 9: return zs_sp_1;
    default: return 0;
  }}
}}

CASADI_SYMBOL_EXPORT const casadi_int* {name}_sparsity_out(casadi_int i) {{
  switch (i) {{
    case 0: return zs_sp_X;
    case 1: case 2: return zs_sp_nd;
    default: return 0;
  }}
}}

/* work: ode's, then the state [X; V], its derivative and the two accelerations */
CASADI_SYMBOL_EXPORT int {name}_work(casadi_int *sz_arg, casadi_int* sz_res, casadi_int *sz_iw,
                                     casadi_int *sz_w) {{
  casadi_int a = 0, r = 0, iw = 0, w = 0;
  if (ode_work(&a, &r, &iw, &w)) return 1;
  if (sz_arg) *sz_arg = 10 + (a > 3 ? a : 3);
  if (sz_res) *sz_res = 3 + (r > 1 ? r : 1);
  if (sz_iw) *sz_iw = iw;
  if (sz_w) *sz_w = w + 2 * ZS_NX + 2 * ZS_ND;
  return 0;
}}

CASADI_SYMBOL_EXPORT int {name}(const casadi_real** arg, casadi_real** res, casadi_int* iw,
                                casadi_real* w, int mem) {{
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
  for (s = 0; s < n_samples; ++s) {{
    for (j = 0; j < every; ++j) {{
      casadi_real t;
      casadi_real *X = x, *V = x + ZS_ND;
      k = k0 + s * every + j;
      psi = phi = (arg[9] && arg[9][0] != 0 && k == 0) ? 0.0 : 0.5;
      for (i = 0; i < ZS_ND; ++i) {{
        X[i] = X[i] + V[i] * dt + (0.5 + psi) * a[i] * dt * dt - psi * a_old[i] * dt * dt;
        V[i] = V[i] + (1 + phi) * a[i] * dt - phi * a_old[i] * dt;
        a_old[i] = a[i];
      }}
      t = t0 + (casadi_real)(k + 1) * dt;
      oarg[0] = &t;
      if (ode(oarg, ores, iw, w, 0)) return 1;
      for (i = 0; i < ZS_ND; ++i) a[i] = xdot[ZS_ND + i];
    }}
    if (res[0]) for (i = 0; i < ZS_NX; ++i) res[0][s * ZS_NX + i] = x[i];
  }}
  if (res[1]) for (i = 0; i < ZS_ND; ++i) res[1][i] = a[i];
  if (res[2]) for (i = 0; i < ZS_ND; ++i) res[2][i] = a_old[i];
  return 0;
}}
"""


def c_source(n_dof: int, n_p: int, samples: int = SAMPLES) -> str:
    """The C unit of zhai_steps for a model of n_dof displacements and n_p parameters:
    inputs x (the state [X; V]), a, a_old, p, t0 (s, the chunk start), k0 (the first step's
    index in the chunk), dt (s), every (steps per output state), n_samples (<= samples),
    first (1 on a run's first chunk); outputs X (n_x × samples, the states after every
    `every` steps; columns past n_samples untouched), a_end and a_old_end."""
    colind = "".join(f", {(j + 1) * 2 * n_dof}" for j in range(samples))
    return _C.format(name=NAME, nd=n_dof, nx=2 * n_dof, np_=n_p, samples=samples, colind=colind,
                     names_in=", ".join(f'"{n}"' for n in INPUTS),
                     names_out=", ".join(f'"{n}"' for n in OUTPUTS))
