"""Builders that turn a (kind, spec) into CasADi functions for the artefact store."""
from __future__ import annotations

import casadi as ca

from fstdyn.generated.manifest import (
    IsolatorInfo,
    Irregularity,
    JacobianNnz,
    Layout,
    ModelInfo,
    Named,
    ParameterBlock,
)
from fstdyn.generated.spec import from_dict
from fstdyn.generated.store import Artefact, bind_constants

from . import assemble, c_loops, equations, newton, qzs, zhai
from .compile import DENSE_KERNEL, block_sparsity, library_sources, start_library


#: The artefact's functions compiled at generation (Zhai, the outputs of every run), each with
#: its directional derivative <name>_jvp (jvp: statics, linearisations, the dynamic design),
#: in the library compiled.so.
COMPILED = ("ode", "outputs")
#: The library compiled on first use (store.deferred_library), from C units generated with the
#: model: the same functions with CasADi's forward derivative fwd1_<name> of those in FORWARD
#: (CVODES, its sensitivities, CasADi's own derivatives of the compiled ode) and the IDAS
#: functions of generator/newton.py. A run of the default method needs none of it: its gcc
#: time (about two thirds of the whole) is spent when a run first asks for it.
DEFERRED = "derivatives"
FORWARD = ("ode",)
#: The deferred library's functions that carry their Jacobian sparsity (generator/compile.py):
#: the ode, whose t, x and p blocks CVODES and the dynamic design ask for when they build an
#: integrator (without them CasADi takes each block as dense: 17.7 million entries for
#: dxdot/dp), and the IDAS functions of generator/newton.py.
WITH_SPARSITY = ("ode", *newton.WITH_SPARSITY)


#: The compiled directional derivatives <name>_jvp seed the states and these scalar parameters
#: only. Left out: the speed and the first wheel's position, which move the wheels along the
#: irregularity spline (its derivative there rebuilds the spline's derivative coefficients, one
#: per coefficient, at every call: most of fwd1_<name>'s cost), the moving loads and the spline
#: coefficients themselves.
JVP_SCALARS = tuple(n for n in assemble.SCALARS if n not in ("v", "x_front0"))


def jvp(f: ca.Function) -> ca.Function:
    """<name>_jvp(t, x, p, fwd_x, fwd_p) -> (f's outputs, then fwd_<output> of each): f(t, x,
    p) (t s, x states, p parameters) and its exact derivative along the states' seed fwd_x and
    the parameters' seed fwd_p, of which only the JVP_SCALARS entries are used (the others are
    taken as 0). One call gives what f and fwd1_<name> give together, at about half
    fwd1_<name>'s cost: the dynamic design's forward sensitivities (runtime/optimize/dynamic.py)."""
    t, x, p = ca.MX.sym("t"), ca.MX.sym("x", f.size1_in(1)), ca.MX.sym("p", f.size1_in(2))
    fwd_x, fwd_p = ca.MX.sym("fwd_x", x.numel()), ca.MX.sym("fwd_p", p.numel())
    out = f.call([t, x, p], True, False)                  # inlined: derivatives of its graph
    idx = [list(assemble.SCALARS).index(n) for n in JVP_SCALARS]
    seed_p = ca.MX(p.numel(), 1)                           # structurally zero elsewhere
    seed_p[idx] = fwd_p[idx]
    xp, seed = ca.vertcat(x, p), ca.vertcat(fwd_x, seed_p)
    d = [ca.jtimes(o, xp, seed) for o in out]
    return ca.Function(f"{f.name()}_jvp", [t, x, p, fwd_x, fwd_p], [*out, *d],
                       ["t", "x", "p", "fwd_x", "fwd_p"],
                       [*f.name_out(), *(f"fwd_{n}" for n in f.name_out())])


def model_patches(n_wheels: int) -> tuple:
    """The patches the C of a model's deferred library is expected to take, in the order
    applied (each is recorded in the manifest; compiled.so takes DENSE_KERNEL). Without wheels the wheel sines are unused and CasADi emits no
    function to cache."""
    return (DENSE_KERNEL, newton.WHEEL_SINCOS_CACHE) if n_wheels else (DENSE_KERNEL,)


def build_isolator(spec: dict) -> Artefact:
    """The QZS law: F, K = dF/dx and dK/dx as functions of (x, Kv, alpha, L, l_hat)."""
    f = qzs.casadi_functions()
    inputs = ("x", *qzs.PARAMETERS)
    info = IsolatorInfo(inputs=inputs, units={n: qzs.UNITS[n] for n in (*inputs, "F", "K")},
                        outputs={"F_qzs": "F", "K_qzs": "K", "dK_qzs": "dK/dx (N/m^2)"})
    return Artefact(functions={"F_qzs": f.F, "K_qzs": f.K, "dK_qzs": f.dK}, info=info,
                    texts={"equations.md": qzs.equations_markdown()})


def model_layout(spec, graph: assemble.ModelGraph) -> Layout:
    lay = graph.lay
    return Layout(
        n_rail_modes=lay.N, n_slabs=lay.S, modes_per_slab=lay.Ms, n_cars=lay.Nc,
        n_wheels=lay.n_wheels, n_moving_loads=lay.Nl, n_dof=lay.n_dof, n_states=2 * lay.n_dof,
        n_algebraic=lay.n_wheels, rail_length=spec.rail_length, slab_length=spec.slab.length,
        fastener_spacing=spec.fastener_spacing, observed_slab=spec.observed_slab,
        isolators_per_slab=len(spec.slab.isolator_positions),
        isolator_positions=tuple(spec.slab.isolator_positions),
        slab_points=tuple(spec.output.slab_points), wheel_offsets=tuple(spec.wheel_offsets()),
        train_span=spec.train_span(), idas_quasi_static_from=newton.quasi_static_from(graph))


def jacobian_nnz(ode: ca.Function, dae: ca.Function) -> JacobianNnz:
    """The nonzeros of the exact Jacobians d xdot/dx and d(ode, alg)/d(x, z) (the manifest
    records them; the artefact holds no Jacobian functions)."""
    def nnz(f, o, inputs):
        return sum(block_sparsity(f, o, f.index_in(n)).nnz() for n in inputs)
    return JacobianNnz(ode_jac=nnz(ode, 0, ("x",)), dae_jac_ode=nnz(dae, 0, ("x", "z")),
                       dae_jac_alg=nnz(dae, 1, ("x", "z")))


def build_model(spec_dict: dict) -> Artefact:
    """The coupled vehicle–track model: ode, dae and outputs, and the compiled library."""
    spec = from_dict(spec_dict)
    graph = assemble.ModelGraph(spec)
    functions = graph.functions()
    constants = graph.mats.constants()
    info = ModelInfo(
        layout=model_layout(spec, graph),
        states=tuple(Named(n, u) for n, u in assemble.state_names(spec)),
        algebraic=tuple(Named(f"p_{j}", "N") for j in range(graph.lay.n_wheels)),
        parameters=tuple(ParameterBlock(n, s, u, m) for n, s, u, m in assemble.parameter_layout(spec)),
        irregularity=Irregularity(degree=3, knots=tuple(float(k) for k in graph.knots),
                                  n_coef=graph.lay.n_coef),
        outputs={"Z_r": "m, rail at the observed slab's output points",
                 "Z_s": "m, slab at the output points", "A_s": "m/s^2, slab acceleration",
                 "P_w": "N, wheel-rail forces", "dz": "m, contact compressions",
                 "F_iso": "N, isolator forces under the observed slab",
                 "F_iso_total": "N, their sum"},
        jacobian_nnz=jacobian_nnz(functions["ode"], functions["dae"]),
        constants=tuple(constants))

    fast = {}

    def compiled_functions() -> dict[str, ca.Function]:
        """ode and outputs with the constant matrices built in (the fast path)."""
        if not fast:
            fast.update({n: bind_constants(functions[n], constants, plain=True) for n in COMPILED})
        return fast

    def compile_hook(folder):
        """The library compiled.so: the fast ode and outputs, their directional derivatives
        <name>_jvp, Zhai's step loops (generator/zhai.py) and the outputs at many states
        (generator/c_loops.py); started, and finished by the
        returned function (the store writes the other files meanwhile)."""
        f = compiled_functions()
        n_p = sum(b.size for b in info.parameters)
        out_sizes = [f["outputs"].numel_out(i) for i in range(f["outputs"].n_out())]
        return start_library(f, folder, plain={f"{n}_jvp": jvp(f[n]) for n in COMPILED},
                             patches=(DENSE_KERNEL,), forward=(),
                             exact={zhai.NAME: zhai.c_source(graph.lay.n_dof, n_p),
                                    zhai.SENS_NAME: zhai.sens_c_source(graph.lay.n_dof, n_p),
                                    c_loops.COLUMNS_NAME: c_loops.columns_c_source(
                                        2 * graph.lay.n_dof, n_p, out_sizes)})

    def deferred_hook():
        """The C units of the library compiled on first use (DEFERRED): the fast ode and outputs
        with fwd1_ode, the IDAS oracle with its sparse Newton-matrix Jacobian (generator/newton.py).
        The dae is not compiled: IDAS runs on the oracle, and statics on the interpreted dae."""
        return library_sources(compiled_functions(), DEFERRED, plain=newton.idas_functions(graph),
                               with_sparsity=WITH_SPARSITY,
                               patches=model_patches(graph.lay.n_wheels), forward=FORWARD)

    # the runtime reads the slab shapes at the isolators (statics, FRFs) whatever the inputs are
    return Artefact(functions=functions, info=info, arrays={**constants, "Sg": graph.mats.Sg},
                    texts={"equations.md": equations.markdown(spec)}, build_hook=compile_hook,
                    deferred_hook=deferred_hook)


BUILDERS = {"isolator": build_isolator, "model": build_model}


def build(kind: str, spec: dict) -> Artefact:
    try:
        builder = BUILDERS[kind]
    except KeyError:
        raise ValueError(f"unknown artefact kind '{kind}' (known: {', '.join(BUILDERS)})") from None
    return builder(spec)
