"""CVODES, IDAS and Zhai's explicit method agree on the same generated model (reduced run)."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import reduced_run

from fstdyn.runtime.case import config as case_config
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.core import integrate, metrics, statics
from fstdyn.runtime.core.model import Model

DURATION = 0.4      # s: the car crosses two slabs


@pytest.fixture(scope="module")
def runs():
    spec, run = reduced_run()
    m = Model.load(spec)
    cfg = case_config.CaseConfig(case="case4", spec=spec, run=run)
    p = case_run.parameters(m, cfg)[0]
    x0 = statics.solve(m, p).x
    out = {}
    for method in integrate.METHODS:
        opt = integrate.Options(method=method, progress=False, chunk=DURATION)
        r = integrate.simulate(m, p, x0, 0.0, DURATION, opt)
        assert r.failure is None, r.failure
        out[method] = r
    return out


def _max(r, name):
    return float(np.max(np.abs(r.outputs[name])))


@pytest.mark.parametrize("a, b", [("cvodes", "zhai"), ("idas", "zhai"), ("cvodes", "idas")])
def test_integrators_agree(runs, a, b):
    ra, rb = runs[a], runs[b]
    assert np.allclose(ra.t, rb.t)
    for name in ("Z_r", "Z_s"):                                   # displacements within 1 %
        assert _max(ra, name) == pytest.approx(_max(rb, name), rel=0.01), name
    assert _max(ra, "P_w") == pytest.approx(_max(rb, "P_w"), rel=0.02)   # wheel force within 2 %
    fs = 1.0 / (ra.t[1] - ra.t[0])
    bands = metrics.third_octave_bands(10.0, 100.0)              # 0.4 s resolves 10 Hz and up
    va = metrics.val_db(metrics.band_rms(ra.outputs["A_s"][:, 6], fs, bands))
    vb = metrics.val_db(metrics.band_rms(rb.outputs["A_s"][:, 6], fs, bands))
    assert np.max(np.abs(va - vb)) < 0.5


def test_the_run_is_not_trivial(runs):
    r = runs["cvodes"]
    assert np.ptp(r.outputs["P_w"]) > 1e3                        # the irregularity excites the wheels
    assert r.stats["nsteps"] > 100


def test_zhai_chunks_are_one_run(runs):
    """Zhai's chunks continue the two-step recursion (a and a_old carried over): four chunks
    give the one-chunk run to round-off (each chunk counts its steps' times from its own
    start). (Restarting each chunk with a_old = a kicked the
    highest rail modes every chunk; at 860 modes, where mode 860 has nodes at every fastener
    and only its modal damping, the kicks built up until the wheel force diverged.)"""
    spec, run = reduced_run()
    m = Model.load(spec)
    p = case_run.parameters(m, case_config.CaseConfig(case="case4", spec=spec, run=run))[0]
    x0 = statics.solve(m, p).x
    r = integrate.simulate(m, p, x0, 0.0, DURATION,
                           integrate.Options(method="zhai", progress=False, chunk=DURATION / 4))
    one = runs["zhai"]
    for name in one.outputs:
        scale = np.max(np.abs(one.outputs[name]))
        assert np.max(np.abs(r.outputs[name] - one.outputs[name])) <= 1e-9 * scale, name


@pytest.mark.parametrize("method", ["idas", "cvodes"])
def test_restarted_chunks_agree_with_one(runs, method):
    """Each chunk restarts the integrator from the last state (IDAS without IDACalcIC: its z0
    is built from the state): four chunks give the one-chunk run to within the tolerances."""
    spec, run = reduced_run()
    m = Model.load(spec)
    p = case_run.parameters(m, case_config.CaseConfig(case="case4", spec=spec, run=run))[0]
    x0 = statics.solve(m, p).x
    r = integrate.simulate(m, p, x0, 0.0, DURATION,
                           integrate.Options(method=method, progress=False, chunk=DURATION / 4))
    assert r.failure is None, r.failure
    one = runs[method]
    for name, rel in (("Z_r", 1e-3), ("Z_s", 1e-3), ("P_w", 2e-3)):
        scale = _max(one, name)
        assert np.max(np.abs(r.outputs[name] - one.outputs[name])) < rel * scale, name
    # the run's statistics count each chunk once: CasADi's own counters (function calls and
    # their timers) run over the integrator's life, SUNDIALS' over one call
    for s in (r.stats, one.stats):
        assert s["n_call_daeF"] == s["nfevals"] > 0 and 0 < s["t_wall_daeF"] < r.wall + one.wall


def _oscillator_growth(W: float, zeta: float, steps: int = 4000) -> float:
    """|state| after `steps` Zhai steps (dt = 1) of x'' + 2 zeta W x' + W^2 x = 0 from x = 1."""
    x, v, a_old = 1.0, 0.0, 0.0
    a = -W * W * x
    for _ in range(steps):
        x, v = x + v + a - 0.5 * a_old, v + 1.5 * a - 0.5 * a_old
        a_old, a = a, -W * W * x - 2 * zeta * W * v
    return abs(x) + abs(v) / W


@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.3])
def test_zhai_limit_is_where_the_oscillator_starts_to_grow(zeta):
    W = float(integrate.zhai_limit(zeta)[0])
    assert 1.0 < W <= 2.0
    assert _oscillator_growth(0.98 * W, zeta) < 10            # bounded just below the limit
    assert not _oscillator_growth(1.02 * W, zeta) < 1e3       # growing just above it (or overflow)
    assert integrate.zhai_limit([0.0])[0] == pytest.approx(2.0, abs=1e-5)   # the undamped limit


def test_zhai_default_step_is_stable_and_the_limit_is_real(runs):
    """On the reduced model the default step is the model's own (zhai_dt, a divisor of dt_out
    within its safety factor of the limit), and a step 1.3 times the limit diverges."""
    spec, run = reduced_run()
    m = Model.load(spec)
    p = case_run.parameters(m, case_config.CaseConfig(case="case4", spec=spec, run=run))[0]
    x0 = statics.solve(m, p).x
    dt = runs["zhai"].stats["dt"]
    assert dt == integrate.zhai_dt(m, p, x0)
    limit = integrate.zhai_stability_limit(m, p, x0)
    assert integrate.ZHAI_SAFETY * limit / 2 < dt <= integrate.ZHAI_SAFETY * limit
    assert round(5e-4 / dt) == pytest.approx(5e-4 / dt, abs=1e-9)
    over = integrate.simulate(m, p, x0, 0.0, 0.05, integrate.Options(
        method="zhai", dt=1.3 * limit, dt_out=1.3 * limit, progress=False))
    assert over.failure is not None or np.max(np.abs(over.outputs["P_w"])) > 1e7


def test_zhai_limit_falls_with_damping_so_its_floor_bounds_every_mode():
    """eigenvalue_limit skips the bisection of modes whose floor ZHAI_LIMIT_MIN / omega is above
    the limit already found: that needs zhai_limit to fall with zeta on [0, 1]."""
    zeta = np.linspace(0.0, 1.0, 401)
    lim = integrate.zhai_limit(zeta)
    assert np.all(np.diff(lim) <= 0)
    assert integrate.ZHAI_LIMIT_MIN == lim[-1] == pytest.approx(0.4721, abs=1e-4)


def test_eigenvalue_limit_is_the_minimum_over_every_mode():
    """The pruned minimum equals the plain one over every eigenvalue (both of each conjugate
    pair, the real ones, one mode of negative damping), here on random spectra."""
    rng = np.random.default_rng(3)
    for trial in range(5):
        omega = 10 ** rng.uniform(2, 4, 300)
        zeta = rng.uniform(0, 1, 300)
        lam = omega * (-zeta + 1j * np.sqrt(1 - zeta ** 2))
        lam = np.concatenate([lam, lam.conj(), -rng.uniform(10, 5000, 20) + 0j])
        if trial == 4:
            lam = np.append(lam, [0.01 * 500 + 500j, 0.01 * 500 - 500j])      # growing mode
        om = np.abs(lam)
        z = np.where(np.abs(lam.imag) > 0, -lam.real / om, 1.0)
        assert integrate.eigenvalue_limit(lam) == float(np.min(integrate.zhai_limit(z) / om))


def _case_state(m, spec, run, case, **overrides):
    cfg = case_config.CaseConfig(case=case, spec=spec, run=run, overrides=overrides)
    p = case_run.parameters(m, cfg)[0]
    P0 = m.static_wheel_load(case_run.parameter_values(cfg))
    return p, statics.solve(m, p, P0=P0).x


def test_a_process_finds_the_stable_step_of_a_block_once():
    """Case 1 and case 4 differ in the isolators, which the block of rail modes and wheels does
    not hold, and their wheel loads are the same: their blocks differ by round-off, and after
    case 4 the process knows case 1's step at once. It is the step of case 1's own block's
    eigenvalues, unquantised; stiffer fasteners are another block, found anew."""
    spec, run = reduced_run()
    m = Model.load(spec)
    integrate.forget_stability_limits()
    p4, x4 = _case_state(m, spec, run, "case4")
    first = integrate.ZhaiStep(m, p4, x4)
    assert first.limit is None or first.ready()            # being found, unless already known
    dt4 = first.result()
    p1, x1 = _case_state(m, spec, run, "case1")
    J1 = integrate.zhai_block(m, p1, x1)
    assert not np.array_equal(J1, integrate.zhai_block(m, p4, x4))         # round-off apart
    second = integrate.ZhaiStep(m, p1, x1)
    assert second.limit is not None and second.ready() and second.guess == second.result()
    own = integrate.eigenvalue_limit(np.linalg.eigvals(J1))               # not quantised
    assert abs(second.limit - own) < 1e-6 * own                        # BLOCK_BITS
    assert second.result() == integrate.zhai_step_for(own) == dt4
    pf, xf = _case_state(m, spec, run, "case1", K_f=4 * 4.0e7)
    stiff = integrate.ZhaiStep(m, pf, xf)
    assert stiff.limit is None                                           # found anew
    stiff.result()
    assert stiff.limit < second.limit


def test_zhai_predicted_step_is_checked_and_a_wrong_one_restarts(runs, monkeypatch):
    """The run starts with the step diagonal_limit predicts while zhai_dt's eigenvalues are found
    beside it. On the reduced model the prediction is zhai_dt's step. With a prediction twice
    too long (or too short) the run starts again with zhai_dt's step: the same outputs, bit
    for bit, as the run that predicted right."""
    spec, run = reduced_run()
    m = Model.load(spec)
    p = case_run.parameters(m, case_config.CaseConfig(case="case4", spec=spec, run=run))[0]
    x0 = statics.solve(m, p).x
    one = runs["zhai"]
    assert integrate.ZhaiStep(m, p, x0).guess == one.stats["dt"] == integrate.zhai_dt(m, p, x0)
    assert "restarts" not in one.stats
    true_limit = integrate.diagonal_limit
    for factor in (2.0, 0.5):
        monkeypatch.setattr(integrate, "diagonal_limit", lambda J, f=factor: f * true_limit(J))
        integrate.forget_stability_limits()       # else the process knows the step at once
        r = integrate.simulate(m, p, x0, 0.0, DURATION,
                               integrate.Options(method="zhai", progress=False, chunk=DURATION))
        assert r.failure is None and r.stats["restarts"] == 1
        assert r.stats["dt"] == one.stats["dt"] and r.stats["nsteps"] == one.stats["nsteps"]
        for name in one.outputs:
            assert np.array_equal(r.outputs[name], one.outputs[name]), name
