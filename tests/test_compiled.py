"""The compiled library (generator/compile.py) computes what the interpreted CasADi functions do.

The C code is compiled with -fassociative-math and a replaced dense kernel, and the IDAS oracle
has a patched cache of the wheels' sines: each may reorder sums, none may change a result by
more than round-off. Every function of the library is evaluated at random but plausible points
(a case's parameters with the isolator and speed varied, states near the static equilibrium,
one with a wheel out of contact) against its interpreted counterpart; each output must agree
within REL of its largest absolute value.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from conftest import load_spec, one_car_spec

from fstdyn.runtime.case import config as case_config
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.core import statics
from fstdyn.runtime.core.model import Model

REL = 1e-12
N_POINTS = 3
T_MAX = 0.3                     # s: the car stays on the 48 m rail of one_car_spec
IDAS = ("dae_idas", "jac_dae_idas", "daeF", "jacF")   # built by generator/newton.py only


def _points(m, seed):
    """N_POINTS of (t, x, z, p): t in s, x the states, z contact forces (N), p in SI."""
    rng = np.random.default_rng(seed)
    cfg = case_config.CaseConfig(case="case4", spec=one_car_spec(), seed=int(rng.integers(1, 99)))
    p0 = case_run.parameters(m, cfg)[0]
    b = m.parameter_blocks
    iw = statics.wheel_dofs(m)[0]
    out = []
    for k in range(N_POINTS):
        p = p0.copy()
        p[b["Kv"]] = rng.uniform(8e6, 16e6)           # N/m: the isolators of Table 4
        p[b["alpha"]] = rng.uniform(0.0, 0.9)
        p[b["l_hat"]] = rng.uniform(0.5, 0.8)
        p[b["v"]] = rng.uniform(15.0, 30.0)           # m/s
        t = rng.uniform(0.0, T_MAX)
        x = statics.solve(m, p, t0=t).x
        scale = np.concatenate([np.full(m.n_dof, 1e-5), np.full(m.n_dof, 1e-3)])   # m (or rad), m/s
        x = x + scale * rng.standard_normal(m.n_x)
        if k == N_POINTS - 1:
            x[iw] -= 1e-3                              # wheel 1 lifted 1 mm: out of contact
        # contact forces from an unloaded wheel to twice the static load, independent of x:
        # near-consistent ones would make alg = z - P_w(x) a small difference of large
        # values, whose round-off is P_w's (1e-13 of it), not the compiled code's
        z = m.static_wheel_load() * rng.uniform(0.0, 2.0, m.n_z)
        out.append((t, x, z, p))
    return out


def _args(f: ca.Function, t, x, z, p, rng):
    """Arguments for f by input name: the point's t, x, z, p; forward seeds fwd_<v> as random
    relative changes of v, entry by entry (so that no input's units dominate the directional
    derivative; zero entries get none);
    random values for a derivative's nominal outputs (out_<y>). For the IDAS oracle, time in
    the chunk and p extended by the chunk start; its x and z are the model's as long as no
    rail mode is first-order (one_car_spec: as many modes as fasteners)."""
    t_c = 0.5 * t
    named = {"t": t, "x": x, "z": z, "p": p}
    if f.numel_in(f.index_in("p")) == p.size + 1:       # the IDAS oracle: [p; t_c]
        named = {"t": t - t_c, "x": x, "z": z, "p": np.concatenate([p, [t_c]])}
    args = []
    for i, name in enumerate(f.name_in()):
        if name in named:
            args.append(named[name])
        elif name.startswith("fwd_") and name[4:] in named:
            v = np.abs(np.atleast_1d(named[name[4:]]))
            args.append(rng.standard_normal(v.size) * v)
        else:
            args.append(rng.standard_normal(f.sparsity_in(i).nnz()))
    return [ca.DM(f.sparsity_in(i), np.asarray(a, float).ravel()) if f.sparsity_in(i).nnz() else
            ca.DM(f.sparsity_in(i)) for i, a in enumerate(args)]


def _agree(compiled: ca.Function, interpreted: ca.Function, points, seed):
    """Largest |compiled - interpreted| / max |interpreted| over the outputs and points."""
    assert compiled.class_name() == "External" != interpreted.class_name()
    assert compiled.name_in() == interpreted.name_in()
    assert compiled.name_out() == interpreted.name_out()
    rng = np.random.default_rng(seed)
    worst = 0.0
    for pt in points:
        args = _args(interpreted, *pt, rng)
        a, b = compiled.call(args), interpreted.call(args)
        for name, ya, yb in zip(interpreted.name_out(), a, b):
            assert ya.sparsity() == yb.sparsity() or ya.nnz() == yb.nnz() == 0, name
            ya, yb = np.array(ca.densify(ya)), np.array(ca.densify(yb))
            scale = np.max(np.abs(yb), initial=0.0)
            err = np.max(np.abs(ya - yb), initial=0.0)
            assert np.all(np.isfinite(ya)) and np.all(np.isfinite(yb)), name
            assert err <= REL * scale, (compiled.name(), name, err, scale)
            worst = max(worst, err / scale if scale else 0.0)
    return worst


@pytest.fixture(scope="module")
def points(one_car_model):
    return _points(one_car_model, seed=7)


def test_the_library_holds_the_expected_functions(one_car_model):
    """Each function of the libraries has a check below: the artefact's own (with the ode's
    forward derivative, in the deferred library), the IDAS oracle's, rebuilt by the generator,
    Zhai's step loops, or the outputs at many states."""
    names = one_car_model.compiled_functions()
    assert names, one_car_model.manifest.get("build")
    assert set(names) == ({n for n in names if n in one_car_model.artefact.functions} | set(IDAS)
                          | {"zhai_steps", "zhai_sens_steps", "outputs_columns", "ode_jvp",
                             "outputs_jvp", "fwd1_ode"})
    assert set(one_car_model.manifest.deferred.functions) == {*IDAS, "fwd1_ode"}


@pytest.mark.parametrize("name", ["ode", "outputs"])
def test_compiled_equals_interpreted(one_car_model, points, name):
    from fstdyn.generator.emit import FORWARD
    m = one_car_model
    _agree(m.compiled(name), m[name], points, seed=1)
    if name in FORWARD:
        _agree(m.compiled(f"fwd1_{name}"), m[name].forward(1), points, seed=2)
    else:
        with pytest.raises(LookupError):
            m.compiled(f"fwd1_{name}")


@pytest.mark.parametrize("name", ["ode", "outputs"])
def test_compiled_jvp_is_the_forward_derivative_along_states_and_scalars(one_car_model, points, name):
    """<name>_jvp: the function and its forward derivative along fwd_x and the JVP_SCALARS
    entries of fwd_p, against the interpreted forward derivative with the other entries of the
    parameters' seed (speed, start position, loads, spline coefficients) and time's set to 0."""
    from fstdyn.generator.emit import JVP_SCALARS
    m = one_car_model
    f, fwd = m[name], m[name].forward(1)
    keep = np.zeros(m.n_p)
    keep[[m.parameter_blocks[n].start for n in JVP_SCALARS]] = 1.0
    assert keep.sum() == len(JVP_SCALARS) and keep[m.parameter_blocks["v"].start] == 0
    t, x, p = ca.MX.sym("t"), ca.MX.sym("x", m.n_x), ca.MX.sym("p", m.n_p)
    dx, dp = ca.MX.sym("fwd_x", m.n_x), ca.MX.sym("fwd_p", m.n_p)
    y = f(t, x, p)
    y = list(y) if isinstance(y, (list, tuple)) else [y]
    d = fwd(t, x, p, *y, 0, dx, dp * ca.DM(keep))
    d = list(d) if isinstance(d, (list, tuple)) else [d]
    ref = ca.Function(f"{name}_jvp_ref", [t, x, p, dx, dp], [*y, *d], ["t", "x", "p", "fwd_x", "fwd_p"],
                      [*f.name_out(), *(f"fwd_{n}" for n in f.name_out())])
    _agree(m.compiled(f"{name}_jvp"), ref, points, seed=3)


def test_compiled_idas_functions_equal_the_generators(one_car_model, points):
    """The IDAS oracle, its Newton-matrix Jacobian and the integrator's daeF and jacF exist only
    compiled; their interpreted counterparts come from the generator (1 s in a session that
    generated the model, whose symbolic work the generator caches; 9 s otherwise)."""
    from fstdyn.generated.spec import from_dict
    from fstdyn.generator import assemble, newton
    graph = assemble.ModelGraph(from_dict(one_car_model.manifest.spec))
    interpreted = newton.idas_functions(graph)
    assert set(interpreted) == set(IDAS)
    for k, name in enumerate(IDAS):
        _agree(one_car_model.compiled(name), interpreted[name], points, seed=10 + k)


def test_compiled_refuses_what_the_library_lacks(one_car_model):
    with pytest.raises(LookupError, match="fwd1_outputs"):
        one_car_model.compiled("fwd1_outputs")     # the outputs carry outputs_jvp instead
    with pytest.raises(LookupError, match="dae"):
        one_car_model.compiled("dae")              # IDAS runs on the oracle, statics interpreted


def test_the_ode_carries_its_exact_jacobian_sparsity(one_car_model):
    """CVODES asks the compiled ode for its Jacobian blocks (t, x, p): the patterns of the
    library that holds fwd1_ode are the interpreted function's, not CasADi's dense guess."""
    m = one_car_model
    ext, ode = m.fast("ode", derivatives=True), m["ode"]
    assert ext.is_a("External")
    for i in range(ode.n_in()):
        assert ext.jac_sparsity(0, i, False) == ode.jac_sparsity(0, i, False), ode.name_in(i)
    assert not ext.jac_sparsity(0, 2).is_dense()


def test_compiled_zhai_loop_is_the_numpy_loop(one_car_model, points):
    """Zhai's compiled step loop (generator/zhai.py) gives the NumPy loop's states bit for bit:
    a run's first chunk (Euler-like first step) across several calls of the library function,
    then a chunk continuing from its accelerations."""
    from fstdyn.runtime.core import integrate
    m = one_car_model
    t, x, _, p = points[0]
    acc = integrate.zhai_accelerations(m, p)
    loop = integrate.ZhaiLoop.of(m, p)
    assert loop is not None and loop.samples < 120
    a_prev = {}
    for name, run in (("numpy", integrate.zhai_chunk), ("compiled", loop)):
        x1, a1, a_old1, X1 = run(acc, x, None, t, 240, 1e-4, 2, True)
        x2, a2, a_old2, X2 = run(acc, x1, (a1, a_old1), t + 0.024, 30, 1e-4, 3, False)
        a_prev[name] = (x1, a1, a_old1, X1, x2, a2, a_old2, X2)
    for u, v in zip(a_prev["numpy"], a_prev["compiled"]):
        assert u.shape == v.shape and np.array_equal(u, v)
    assert np.abs(a_prev["numpy"][3] - x[:, None]).max() > 0      # the states moved


def test_outputs_by_columns_are_the_outputs_state_by_state(one_car_model, points):
    """integrate.Outputs through the library's outputs_columns (generator/c_loops.py), over
    more states than one call takes (so across calls, the last one partly filled), gives the
    outputs of each state by the compiled outputs, bit for bit."""
    from fstdyn.runtime.core import integrate
    m = one_car_model
    t, x, _, p = points[1]
    by_columns = integrate.Outputs(m, p)
    assert by_columns.columns is not None
    n = 2 * by_columns.n_columns + 7
    rng = np.random.default_rng(5)
    X = np.asfortranarray(x[:, None] * (1 + 0.01 * rng.standard_normal((len(x), n))))
    ts = t + 1e-3 * np.arange(n)
    got = by_columns(ts, X)
    one = integrate.Outputs(m, p)
    one.columns = None                                  # one state per call
    ref = one(ts, X)
    assert set(got) == set(ref)
    for name in ref:
        assert got[name].shape == ref[name].shape and np.array_equal(got[name], ref[name]), name
    assert np.ptp(ref["P_w"], axis=0).max() > 0           # the states differ


def test_compiled_sensitivity_loop_is_the_numpy_loop(one_car_model, points):
    """The dynamic design's compiled loop on the sensitivity-augmented system (zhai_sens_steps)
    gives the NumPy loop's states and accelerations bit for bit, for one and for two parameter
    directions (Kv, alpha), across calls and continuing from a chunk's accelerations; and the
    sensitivities are not zero."""
    from fstdyn.runtime.core import integrate
    m = one_car_model
    t, x, _, p = points[0]
    nd, blocks = m.n_dof, m.parameter_blocks
    E = np.zeros((m.n_p, 2))
    E[blocks["Kv"].start, 0], E[blocks["alpha"].start, 1] = 1e7, 1.0
    rng = np.random.default_rng(3)
    for k in (1, 2):
        S = rng.normal(size=(m.n_x, k)) * 1e-4
        xa = np.concatenate([x[:nd], S[:nd].T.ravel(), x[nd:], S[nd:].T.ravel()])
        acc = integrate.zhai_sensitivity_accelerations(m, p, E[:, :k])
        loop = integrate.ZhaiLoop.sensitivities(m, p, E[:, :k])
        assert loop is not None and loop.samples < 120
        got = {}
        for name, run in (("numpy", integrate.zhai_chunk), ("compiled", loop)):
            x1, a1, a_old1, X1 = run(acc, xa, None, t, 240, 1e-4, 2, True)
            got[name] = (x1, a1, a_old1, X1, *run(acc, x1, (a1, a_old1), t + 0.024, 30, 1e-4, 3, False))
        for u, v in zip(got["numpy"], got["compiled"]):
            assert u.shape == v.shape and np.array_equal(u, v)
        X = got["compiled"][3]
        assert X.shape == (2 * nd * (1 + k), 120)
        assert np.abs(X[nd:nd * (1 + k)] - xa[nd:nd * (1 + k), None]).max() > 0
    assert integrate.ZhaiLoop.sensitivities(m, p, np.zeros((m.n_p, 5))) is None   # > 4 directions


def test_state_columns_without_a_compiled_library_use_the_interpreted_functions(one_car_model):
    """Without the compiled <name>_jvp (no compiler, another CPU), Model.jvp builds the same
    directional derivative on the interpreted function, with a warning: the exact derivatives
    the runtime takes (statics, linearisation, FRFs) are the compiled ones to round-off."""
    m = one_car_model
    bare = Model(m.artefact)                     # fresh caches

    def refuse(name):
        raise LookupError(f"no compiled {name}: test")
    bare.compiled = refuse
    p = m.parameters()
    x = np.random.default_rng(5).normal(size=m.n_x) * 1e-5
    cols = np.arange(0, m.n_x, 7)
    with pytest.warns(UserWarning, match="interpreted ode_jvp"):
        got = bare.state_columns("ode", 0.0, x, p, cols)["xdot"]
    ref = m.state_columns("ode", 0.0, x, p, cols)["xdot"]
    assert np.max(np.abs(got - ref)) <= 1e-10 * np.max(np.abs(ref))
    with pytest.warns(UserWarning, match="interpreted outputs_jvp"):
        got = bare.state_columns("outputs", 0.0, x, p, cols)["P_w"]
    ref = m.state_columns("outputs", 0.0, x, p, cols)["P_w"]
    assert np.max(np.abs(got - ref)) <= 1e-10 * np.max(np.abs(ref))


@pytest.mark.slow            # make test-all: a second model generated beside the first
def test_each_models_deferred_library_finds_its_own_ode(one_car_model):
    """Every model's libraries have the same file names; the deferred one links its model's
    compiled.so by path, so that with two models loaded in one process each finds its own ode
    (linked by name, the second found the first's, of another size)."""
    other = Model.load(load_spec(24, n_slabs=2, n_bending=1))
    for m in (one_car_model, other):
        f = m.fast("ode", derivatives=True)
        assert f.is_a("External") and f.size1_in(1) == m.n_x
        p = m.parameters(**({} if m.n_z else {"P_load": 1e4, "x_load0": 3.0}))
        x = np.full(m.n_x, 1e-6)
        ref = np.array(m.compiled("ode")(0.0, x, p)).ravel()
        assert np.array_equal(np.array(f(0.0, x, p)).ravel(), ref)
