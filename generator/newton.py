"""The model in the signature of CasADi's integrators, with a sparse Newton-matrix Jacobian.

SUNDIALS' BDF methods solve a linear system with the Newton matrix cj*I - J at every
iteration. The exact J of this model is dense: every rail mode couples to every slab mode
through the fasteners (A = Phi^T S_f) and, in ODE form, to every other rail mode through the
contact. Factorising it costs about 1 s on the default model.

In DAE form (contact forces p_w algebraic) and without the rail–slab fastener coupling, J is
sparse: the rail block G0 = Phi^T Phi is diagonal for equally spaced fasteners up to n_f modes,
couples the pairs of modes that alias at the fasteners above n_f, and for an uneven layout is
kept where it couples two modes strongly (TrackMatrices.G0n), 5×5 blocks per slab, 10×10 per car, and
16 dense contact rows and columns. A sparse LU of it is cheap. The dropped coupling
is weak at BDF step sizes: scaled by the Newton matrix's diagonal, the fastener block is
K_f |A| / (cj^2 sqrt(m_q M_s)) ~ 3e-3 at h = 1e-4 s, and the modified Newton iteration takes
1.65 residuals per step on the default run (make bench). Only the iteration matrix is
approximate: the residual, and so the solution to the tolerances, is exact.

Rail modes above the fastener count alias at the fasteners and are hardly damped; as
second-order states their eigenvalues sit near the imaginary axis, where BDF3–5 are unstable
(IDAS then cut its step to 2.5e-5 s at 860 modes). In the IDAS oracle they are first-order:
inertia dropped, fastener damping kept (quasi_static_from, idas_functions).

CasADi takes the Jacobian of an external function from the symbol jac_<name> in the same
library, so the compiled library carries `dae_idas` and `jac_dae_idas` (generator/compile.py).
The runtime loads it with enable_forward=False: otherwise CasADi takes only the pattern of
jac_dae_idas and recomputes the values by forward colouring, which on this pattern is wrong.
The library also carries the two functions IDAS itself calls, daeF and jacF, which CasADi then
takes as they are (_integrator_functions), and a cache of the wheels' sines (WHEEL_SINCOS_CACHE,
a patch of the generated C).
"""
from __future__ import annotations

import re

import casadi as ca

from fstdyn.generated.store import bind_constants

from .assemble import ModelGraph, rail_sincos
from .compile import CPatch

DYN_IN = ("t", "x", "z", "p", "u")          # casadi.dyn_in()
DYN_OUT = ("ode", "alg", "quad", "zero")    # casadi.dyn_out()
WITH_SPARSITY = ("daeF",)                   # compiled with their Jacobian sparsity
WHEEL_SINCOS = "wheel_sincos"


def _bound(graph: ModelGraph, fn: ca.Function, args: list) -> list:
    """Call fn (inputs ..., constant matrices) inlined, with the constants fixed on the patterns
    fn was built on (as the compiled ode and dae): a dense DM would be embedded whole in the C
    code and projected at every call (7 % of a residual; 11.6 MB of code instead of 5.0 MB for
    the oracle and its Jacobian at 860 modes)."""
    return bind_constants(fn, graph.mats.constants(), plain=True).call(args, True, False)


def quasi_static_from(graph: ModelGraph) -> int:
    """Index of the first rail mode IDAS treats without inertia: the first above the fastener
    count (N when there is none). Those modes alias at the fasteners (half-wavelength below the
    fastener spacing; 1.46 kHz and up with the default rail) and are hardly damped: as second-
    order states their eigenvalues lie near the imaginary axis, where BDF3–5 are unstable."""
    return graph.mats.quasi_static_from


def wheel_sincos(graph: ModelGraph) -> ca.Function:
    """[sin(k pi x_ref / l_r); cos(k pi x_ref / l_r)], k = 1..N, of the first wheel's position
    x_ref (m): the 2N libm calls are 10 % of IDAS's time at 860 modes. They depend on time only,
    and IDAS evaluates the residual (and the Newton matrix) about twice per step at the same
    time, so the compiled library caches the last value (WHEEL_SINCOS_CACHE)."""
    xr = ca.MX.sym("x_ref")
    sin_k, cos_k = rail_sincos(xr, graph.mats.kpi, graph.spec)
    return ca.Function(WHEEL_SINCOS, [xr], [ca.vertcat(sin_k, cos_k)], ["x_ref"], ["sc"])


def idas_functions(graph: ModelGraph) -> dict[str, ca.Function]:
    """dae_idas(t, x, z, p_ext, u) -> (ode, alg, quad, zero) and its Jacobian jac_dae_idas.

    Time is relative to a chunk start t_c, which is the last entry of p_ext = [p; t_c]: one
    integrator then serves every chunk of a run (runtime/integrate.py).

    Rail modes k >= kc = quasi_static_from(graph) are first-order: their inertia is dropped and
    their fastener damping kept, so their velocities v_H are algebraic (0 = a_H) and their
    displacements stay differential (q_H' = v_H). Layout: x = the model's states without v_H,
    z = [v_H; contact forces] (the dense contact rows and columns last, so that the sparse LU's
    natural order fills in little). With kc = N (the default track) this is the model's DAE."""
    g = graph
    nd, N, nw = g.lay.n_dof, g.lay.N, g.lay.n_wheels
    kc = quasi_static_from(g)
    nH = N - kc
    cs = list(g.consts.values())
    ode, alg = g.dae()
    acc_approx = g.accelerations(g.z, coupled=False)
    # the wheels' sines and cosines as an input, computed by the cached WHEEL_SINCOS
    sc = ca.MX.sym("sc", 2 * N)
    ode, alg, acc_approx = ca.graph_substitute([ode, alg, acc_approx], [g.sin_ref, g.cos_ref],
                                               [sc[:N], sc[N:]])
    f_full = ca.Function("f", [g.t, g.x, g.z, g.p, sc] + cs, [ode, alg, acc_approx],
                         ["t", "x", "z", "p", "sc", *g.consts], ["ode", "alg", "acc_approx"])
    x_ref = ca.Function("x_ref", [g.t, g.p], [g.x_ref])

    tau, u = ca.MX.sym("t"), ca.MX.sym("u", 0)
    x, z = ca.MX.sym("x", g.x.numel() - nH), ca.MX.sym("z", nw + nH)
    p_ext = ca.MX.sym("p", g.p.numel() + 1)
    x_full = ca.vertcat(x[:nd + kc], z[:nH], x[nd + kc:])
    t_abs, p = p_ext[-1] + tau, p_ext[:-1]
    sincos = wheel_sincos(g)(x_ref.call([t_abs, p], True, False)[0])   # a call, not inlined
    O, A, Acc = _bound(g, f_full, [t_abs, x_full, z[nH:], p, sincos])
    o_ode = ca.vertcat(O[:nd + kc], O[nd + N:])
    o_alg = ca.vertcat(O[nd + kc:nd + N], A)
    ode_approx = ca.vertcat(x_full[nd:], Acc[:kc], Acc[N:])
    alg_approx = ca.vertcat(Acc[kc:N], A)
    empty = ca.MX(0, 1)
    dae = ca.Function("dae_idas", [tau, x, z, p_ext, u], [o_ode, o_alg, empty, empty],
                      list(DYN_IN), list(DYN_OUT))

    J = {"ode_x": ca.jacobian(ode_approx, x), "ode_z": ca.jacobian(ode_approx, z),
         "alg_x": ca.jacobian(alg_approx, x),
         "alg_z": ca.jacobian(alg_approx, z)}
    outs_in = [ca.MX.sym(f"out_{n}", dae.sparsity_out(i)) for i, n in enumerate(DYN_OUT)]
    sizes_in = {n: dae.numel_in(i) for i, n in enumerate(DYN_IN)}
    sizes_out = {n: dae.numel_out(i) for i, n in enumerate(DYN_OUT)}
    res, names = [], []
    for o in DYN_OUT:
        for i in DYN_IN:
            key = f"{o}_{i}"
            res.append(J[key] if key in J else ca.MX(ca.Sparsity(sizes_out[o], sizes_in[i])))
            names.append(f"jac_{key}")
    jac = ca.Function("jac_dae_idas", [tau, x, z, p_ext, u] + outs_in, res,
                      list(DYN_IN) + [f"out_{n}" for n in DYN_OUT], names)
    return {"dae_idas": dae, "jac_dae_idas": jac, **_integrator_functions(dae, jac)}


def _integrator_functions(dae: ca.Function, jac: ca.Function) -> dict[str, ca.Function]:
    """daeF and jacF, the two functions CasADi's IDAS builds from its oracle, with the names
    and signatures it asks for: it then takes them from the oracle's library (External::factory)
    instead of wrapping the oracle in MX graphs. Its own jacF evaluated the residual, then
    jac_dae_idas, then one group of operations per colour: 1.9 ms per Newton-matrix setup at
    860 modes, against 0.63 ms for this one. Both call dae_idas and jac_dae_idas (calls, so the
    C code holds each body once). daeF carries its Jacobian sparsity in the library
    (WITH_SPARSITY): without it CasADi probes it, 1 s per integrator at 860 modes."""
    args = [ca.MX.sym(n, dae.sparsity_in(i)) for i, n in enumerate(DYN_IN)]
    outs = [ca.MX(dae.sparsity_out(i)) for i in range(dae.n_out())]      # unused by jac
    J = dict(zip(jac.name_out(), jac(*args, *outs)))
    blocks = ("ode_x", "alg_x", "ode_z", "alg_z")              # the order CasADi asks for
    return {"daeF": ca.Function("daeF", args, dae(*args)[:2], list(DYN_IN), ["ode", "alg"]),
            "jacF": ca.Function("jacF", args, [J[f"jac_{b}"] for b in blocks], list(DYN_IN),
                                [f"jac_{b}" for b in blocks])}


# The cache around the generated wheel_sincos (a static function called by dae_idas, daeF and
# jacF): the last x_ref and its 2N values. A hit needs x_ref equal to the last one, so it returns
# what the computation would (up to the sign of a zero); one cache per process (CasADi calls the
# integrator's functions from one thread).
SINCOS_CACHE_C = """
static casadi_real fstdyn_sc_x, fstdyn_sc_v[{n}];
static int fstdyn_sc_ok = 0;
static int {f}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {{
  /* fstdyn: reuse the last sines and cosines when x_ref is the same (IDAS's Newton iterations) */
  casadi_real x = arg[0] ? arg[0][0] : 0;
  casadi_int i;
  if (!(fstdyn_sc_ok && x == fstdyn_sc_x)) {{
    const casadi_real* a[1] = {{&x}};
    casadi_real* r[1] = {{fstdyn_sc_v}};
    fstdyn_sc_ok = 0;
    if ({f}_uncached(a, r, iw, w, mem)) return 1;
    fstdyn_sc_x = x;
    fstdyn_sc_ok = 1;
  }}
  if (res[0]) for (i = 0; i < {n}; ++i) res[0][i] = fstdyn_sc_v[i];
  return 0;
}}
"""


def _cached_sincos(m: re.Match) -> str:
    """The generated wheel_sincos renamed <f>_uncached, followed by the cache under its name."""
    n, f = m.group(1), m.group(2)
    body = m.group(0).replace(f"static int {f}(", f"static int {f}_uncached(", 1)
    return body + SINCOS_CACHE_C.format(n=n, f=f)


WHEEL_SINCOS_CACHE = CPatch(
    name="wheel_sincos_cache",
    replaces=f"the generated {WHEEL_SINCOS} function",
    why="reuses the wheels' 2N sines and cosines while IDAS iterates at one time",
    pattern=re.compile(r"/\* " + WHEEL_SINCOS + r":\(x_ref\)->\(sc\[(\d+)\]\) \*/\n"
                       r"static int (casadi_f\d+)\(.*?\n\}\n", re.S),
    rewrite=_cached_sincos)
