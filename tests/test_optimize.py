"""Design optimisation: the static isolator NLP against closed-form optima and Table 4,
independent re-evaluation, the dynamic NLP's sensitivities against finite differences of whole
simulations, and the `fstdyn optimize` command."""
from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

from fstdyn.generated import store
from fstdyn.generated.spec import ModelSpec, RailSpec, RunSpec, SlabSpec, TrainSpec
from fstdyn.runtime import cli, provenance
from fstdyn import studies
from fstdyn.runtime.core import isolator as core_isolator
from fstdyn.runtime.core.groups import KN_PER_MM, MM
from fstdyn.runtime.errors import InputError
from fstdyn.runtime.optimize import design as optimize_design
from fstdyn.runtime.optimize import dynamic as optimize_dynamic
from fstdyn.runtime.optimize import files as optimize_files
from fstdyn.runtime.optimize import load as optimize_load
from fstdyn.runtime.optimize import static as optimize_static

LIMIT = 3.0 * MM


def tiny_spec() -> ModelSpec:
    """One car on 6 slabs (36 m), 40 rail modes, 1 bending mode per slab: 136 states."""
    return ModelSpec(rail=RailSpec(n_modes=40), slab=SlabSpec(n_slabs=6, n_bending=1),
                     train=TrainSpec(n_cars=1))


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("FSTDYN_CACHE", str(tmp_path / "cache"))


# ------------------------------------------------------------------------------ the law
def test_closed_form_law_matches_the_generated_functions():
    Fg, Kg, _ = core_isolator.isolator_functions()
    xs = np.linspace(-5e-3, 5e-3, 101)
    for case in ("case3", "case4", "case5", "T1-4"):
        v = optimize_design.group_values(case)
        F = np.array(Fg(xs[None, :], *v.values())).ravel()
        K = np.array(Kg(xs[None, :], *v.values())).ravel()
        assert np.allclose(core_isolator.np_force(xs, **v), F, rtol=1e-12, atol=1e-9)
        assert np.allclose(core_isolator.np_stiffness(xs, **v), K, rtol=1e-12, atol=1e-6)


# ------------------------------------------------------------------------------ static NLP
def test_linear_spring_optimum_is_the_closed_form():
    """alpha = 0: K = Kv everywhere, F(limit) = Kv limit >= F_req gives Kv* = F_req / limit."""
    d = optimize_design.Design(free={"Kv": (5 * KN_PER_MM, 30 * KN_PER_MM)},
                        fixed={"alpha": 0.0, "L": 10 * MM, "l_hat": 0.6},
                        start={"Kv": 20 * KN_PER_MM})
    for F_req in (20e3, 28e3, 45e3):
        res = optimize_static.solve_static(optimize_static.StaticProblem(design=d, F_op=15e3, F_req=F_req,
                                                           compare=()))
        assert res.ipopt["success"]
        assert res.optimum.values["Kv"] == pytest.approx(F_req / LIMIT, rel=1e-8)
        assert res.optimum.objective == pytest.approx(F_req / LIMIT, rel=1e-8)
        assert res.optimum.x_op == pytest.approx(15e3 * LIMIT / F_req, rel=1e-8)
        assert res.optimum.feasible


def test_load_beyond_the_bearing_capacity_makes_the_linear_spring_optimal():
    """With F_op >= F_req the operating point lies at or beyond the limit. K is even and
    non-decreasing in |x| for alpha >= 0, so K(x_op) >= K(limit) >= F(limit)/limit >= F_req/limit,
    with equality only for alpha = 0: the optimum is the steel spring Kv = F_req / limit."""
    res = optimize_static.solve_static(optimize_static.StaticProblem(F_op=39.66e3))
    o = res.optimum
    assert res.success
    assert o.values["alpha"] == pytest.approx(0.0, abs=1e-7)
    assert o.objective == pytest.approx(28e3 / LIMIT, rel=1e-7)
    assert o.x_op > LIMIT


def test_optimum_is_reevaluated_and_not_worse_than_feasible_table4_cases():
    # F_req = 27 kN: Table 4 cases 4 (27.3 kN at 3 mm) and 5 (27.6 kN) become feasible
    res = optimize_static.solve_static(optimize_static.StaticProblem(F_op=20e3, F_req=27e3))
    o = res.optimum
    assert res.success and o.feasible and o.in_design_space
    # independent re-evaluation on the dense grid, with margins
    assert o.F_limit >= 27e3 * (1 - 1e-7)
    assert o.K_min_dense >= 1.0 * KN_PER_MM * (1 - 1e-7)
    assert o.values["L"] <= 10 * MM * (1 + 1e-9) or o.values["alpha"] == 0
    assert float(core_isolator.np_force(o.x_op, **o.values)) == pytest.approx(20e3, rel=1e-9)
    assert o.generated_vs_closed_form < 1e-10
    feasible = {e.name for e in res.comparison if e.feasible}
    assert feasible == {"case1", "case4", "case5"}
    checks = dict(res.not_worse_than_feasible_cases())
    assert set(checks) == {"case1", "case4", "case5"} and all(checks.values())


def test_at_28_kN_no_qzs_case_of_table4_is_feasible():
    res = optimize_static.solve_static(optimize_static.StaticProblem(F_op=20e3))
    by = {e.name: e for e in res.comparison}
    for c in ("case3", "case4", "case5"):
        assert not by[c].feasible
        assert [ch.name for ch in by[c].checks if not ch.ok] == ["bearing capacity F(limit)"]
    assert by["case4"].F_limit / 1e3 == pytest.approx(27.33, abs=0.01)   # short of 28
    assert by["case1"].feasible
    assert res.optimum.objective <= by["case1"].objective


def test_light_operating_load_favours_a_qzs_design():
    """Far below the bearing capacity (F_op = 10 kN) the QZS law beats any steel spring meeting
    F(limit) >= F_req (whose least K is F_req / limit)."""
    res = optimize_static.solve_static(optimize_static.StaticProblem(F_op=10e3))
    o = res.optimum
    assert res.success and o.feasible
    assert o.values["alpha"] > 0.5
    assert o.objective < 0.95 * 28e3 / LIMIT
    assert all(ok for _, ok in res.not_worse_than_feasible_cases())


def test_snap_through_guard_and_installation_limit():
    # a design space that contains bistable designs (l_hat small, alpha large): the K >= K_min
    # constraint keeps the optimum out of them; L is capped by L_max
    d = optimize_design.Design(free={"alpha": (0.0, 3.0), "l_hat": (0.2, 0.9), "L": (5 * MM, 20 * MM)},
                        fixed={"Kv": 20 * KN_PER_MM}, start={"alpha": 2.5, "l_hat": 0.25,
                                                             "L": 15 * MM})
    res = optimize_static.solve_static(optimize_static.StaticProblem(design=d, F_op=10e3, F_req=25e3,
                                                       K_min=2 * KN_PER_MM, L_max=8 * MM,
                                                       compare=()))
    o = res.optimum
    assert res.success and o.feasible
    assert o.K_min_dense >= 2 * KN_PER_MM * (1 - 1e-6)
    assert o.values["L"] <= 8 * MM * (1 + 1e-9)


# tiny_spec: 40 rail modes, too few for the fasteners, small on purpose
@pytest.mark.filterwarnings("ignore:rail.n_modes = .* resolves:UserWarning")
@pytest.mark.slow
def test_design_load_from_the_coupled_static_solve():
    rec = optimize_load.design_load("case4", tiny_spec())
    assert rec["F_op_N"] > 10e3 and not rec["cached"]
    again = optimize_load.design_load("case4", tiny_spec())
    assert again["cached"] and again["F_op_N"] == rec["F_op_N"]
    v = optimize_design.group_values("case4")
    assert float(core_isolator.np_force(rec["x_op_m"], **v)) == pytest.approx(rec["F_op_N"])


# ------------------------------------------------------------------------------ dynamic NLP
def _tiny_problem(method: str = "zhai"):
    d = optimize_design.default_design("case4", free=("Kv", "alpha", "l_hat"))
    return optimize_dynamic.DynamicProblem(design=d, spec=tiny_spec(), run=RunSpec(duration=0.3, margin=3.0),
                                           window=(0.0, 0.3), bands=(10.0, 12.5), method=method,
                                           rtol=1e-10, atol=1e-13)


@pytest.fixture(scope="module")
def tiny_evaluator():
    return optimize_dynamic.DynamicEvaluator(_tiny_problem())


@pytest.mark.filterwarnings("ignore:rail.n_modes = .* resolves:UserWarning")
@pytest.mark.slow
@pytest.mark.parametrize("method", optimize_dynamic.METHODS)
def test_sensitivities_match_central_differences_of_whole_simulations(tiny_evaluator, method):
    """Zhai's steps on the sensitivity-augmented system (the default) and CVODES's forward
    sensitivities, each against central differences of whole simulations with its own method."""
    ev = (tiny_evaluator if method == "zhai" else
          optimize_dynamic.DynamicEvaluator(_tiny_problem(method), model=tiny_evaluator.model))
    chk = optimize_dynamic.sensitivity_check(ev, h=1e-4)
    assert chk["max_relative_error"] < 1e-4, chk["relative_error"]
    A = np.array(chk["sensitivity"])
    assert np.all(np.abs(A).max(axis=1) > 0)          # every function depends on the design


@pytest.mark.filterwarnings("ignore:rail.n_modes = .* resolves:UserWarning")
@pytest.mark.slow
def test_zhai_and_cvodes_designs_agree(tiny_evaluator):
    """Objective, constraints and their gradients by Zhai's steps (compiled ode_jvp and
    outputs_jvp) and by CVODES at tight tolerances (fwd1_ode): two integrators, two
    derivative paths, the same numbers to well within the design's needs."""
    cv = optimize_dynamic.DynamicEvaluator(_tiny_problem("cvodes"), model=tiny_evaluator.model)
    w = tiny_evaluator.prob.design.scaled(optimize_design.group_values("case4"))
    a, b = tiny_evaluator.evaluate(w, sens=True), cv.evaluate(w, sens=True)
    assert a.f == pytest.approx(b.f, abs=0.05)       # dB: the bench's bound on the design's objective
    assert np.allclose(a.g, b.g, rtol=2e-3)
    D = lambda e: np.vstack([e.df, e.dg])
    assert np.allclose(D(a), D(b), rtol=0.02, atol=0.02 * np.abs(D(b)).max())


@pytest.mark.filterwarnings("ignore:rail.n_modes = .* resolves:UserWarning")
@pytest.mark.slow
def test_smoothed_values_bound_the_true_ones(tiny_evaluator):
    ev = tiny_evaluator
    w = ev.prob.design.scaled(optimize_design.group_values("case4"))
    e = ev.evaluate(w, keep_outputs=True)
    assert np.all(e.g >= e.true_max)
    assert np.all((e.g - e.true_max) / e.true_max < 0.01)     # rho = 1000: within 1 %
    # the in-graph DFT band energy is metrics.band_rms on the same samples
    from fstdyn.runtime.core import metrics
    a = e.outputs["A_s"][ev.point]
    b = metrics.third_octave_bands(10.0, 12.5)
    rms = metrics.band_rms(a, 1.0 / ev.prob.dt_out, b)
    assert e.f == pytest.approx(10 * np.log10(np.sum(rms ** 2) / 1e-12), abs=1e-9)


def _fake_full_model_run(pr, spec, opt, name, vals, log):
    """Stands in for a full-model run: where it ran, and a level from the design's Kv."""
    import os
    return {"pid": os.getpid(), "name": name, "complete": True, "safety": [{"ok": True}],
            "VAL_combined_dB": 100.0 + vals["Kv"] / 1e6}


@pytest.mark.parametrize("cores", [1, 2])
def test_full_model_check_runs_the_cases_beside_the_optimisation(monkeypatch, cores):
    """With a core to spare the reference cases start in one forked worker when the check is
    entered, and the optimum runs here when it finishes; with one core everything runs when it
    finishes. The record is the same either way."""
    import os
    from types import SimpleNamespace
    from fstdyn.runtime.core import processes
    monkeypatch.setattr(optimize_dynamic, "_full_model_run", _fake_full_model_run)
    monkeypatch.setattr(optimize_dynamic.FullModelCheck, "_load", lambda self: None)
    monkeypatch.setattr(processes, "usable_cores", lambda: cores)
    res = SimpleNamespace(optimum={"values": {"Kv": 30e6}}, full_model=None)
    with optimize_dynamic.FullModelCheck(None, ("case1", "case4")) as check:
        started = check._background is not None
        rec = check.finish(res)
    assert started == (cores == 2 and processes.can_fork())
    runs = rec["runs"]
    assert list(runs) == ["optimum", "case1", "case4"] and res.full_model == rec
    assert runs["optimum"]["pid"] == os.getpid()
    if started:
        assert runs["case1"]["pid"] == runs["case4"]["pid"] != os.getpid()
    v1, v4 = (100.0 + optimize_design.group_values(c)["Kv"] / 1e6 for c in ("case1", "case4"))
    assert runs["case4"]["VAL_combined_dB"] == v4
    o = runs["optimum"]
    assert o["safe"] and o["VAL_combined_change_vs_case1_dB"] == pytest.approx(130.0 - v1)
    assert o["VAL_combined_below_case4"] == (130.0 < v4)


# ------------------------------------------------------------------------------ command
@pytest.fixture
def fstdyn():
    assert "fstdyn.runtime.commands.optimize" in cli.SUBCOMMANDS
    return cli.main


def test_optimize_command_static(fstdyn, tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text('kind = "static"\nname = "lin"\n[design]\nKv_kN_per_mm = [5.0, 30.0]\n'
                    'alpha = 0.0\n[operating_point]\nF_op_kN = 15.0\n[compare]\n'
                    'cases = ["case1", "case4"]\n')
    assert fstdyn(["optimize", str(spec), "--out", str(tmp_path)]) == 0
    out, err = capsys.readouterr()
    assert "K(x_op)" in err and "iter" in err                   # one line per Ipopt iteration
    assert re.search(r"iter +0 .* Kv [0-9.]+ kN/mm", err) and "report failed" not in err
    assert "9.3333" in out
    r = json.loads((tmp_path / "optimize_lin" / "latest" / "result.json").read_text())
    assert r["success"] and r["optimum"]["values"]["Kv"] == pytest.approx(28e3 / LIMIT)
    assert (tmp_path / "optimize_lin" / "latest" / "stiffness.png").is_file()
    assert "results in" in out and "result.json, report.txt, stiffness.png" in out
    prov = r["provenance"]
    assert prov["fstdyn"] == provenance.version() and prov["commit"] == provenance.git_commit()
    assert {"python", "casadi", "sympy", "numpy"} <= set(prov["versions"]) and prov["created"]
    conf = prov["configuration"]
    assert conf["optimisation"] == "static" and conf["file"] == str(spec)
    assert conf["file_sha256"] == hashlib.sha256(spec.read_bytes()).hexdigest()
    assert conf["problem"]["F_op"] == 15e3 and conf["problem"]["F_req"] == 28e3
    assert conf["problem"]["design"]["fixed"]["alpha"] == 0.0


def test_progress_shows_each_iterate_within_its_bounds(fstdyn, tmp_path, capsys):
    """The shipped static problem (its operating load as a number: no model to load), whose
    optimum is a steel spring: Ipopt's iterates stray up to 1e-8 past alpha >= 0 (it relaxes
    the bounds), and the progress printed 'alpha -1e-08'."""
    shipped = Path(optimize_files.__file__).parent.parent / "data" / "optimize_static.toml"
    text = shipped.read_text().replace('F_op_kN = "model"', "F_op_kN = 39.6572")
    spec = tmp_path / "s.toml"
    spec.write_text(text.replace('case = "case4"\n', "").replace(
        'cases = ["case1", "case2", "case3", "case4", "case5"]', 'cases = ["case1"]'))
    assert fstdyn(["optimize", str(spec), "--out", str(tmp_path)]) == 0
    _, err = capsys.readouterr()
    alphas = [float(a) for a in re.findall(r"alpha (\S+?),", err)]
    assert len(alphas) > 10 and min(alphas) >= 0.0 and min(alphas) < 1e-6, alphas


def test_a_run_stopped_at_its_iteration_limit_is_a_last_iterate_and_exits_1(fstdyn, tmp_path,
                                                                            capsys):
    """Ipopt stopping at max_iter has not converged: exit status 1, its point is called the
    last iterate (never the optimum) and the reason is one line on stderr."""
    spec = tmp_path / "s.toml"
    spec.write_text('kind = "static"\nname = "qzs"\n[operating_point]\nF_op_kN = 10.0\n')
    assert fstdyn(["optimize", str(spec), "--max-iter", "1", "--no-plots", "--quiet",
                   "--out", str(tmp_path)]) == 1
    out, err = capsys.readouterr()
    assert "Last iterate:" in out and "Optimum" not in out
    assert "Maximum_Iterations_Exceeded (max_iter = 1)" in err and "not an optimum" in err
    assert fstdyn(["optimize", str(spec), "--no-plots", "--quiet", "--out", str(tmp_path)]) == 0
    out, err = capsys.readouterr()
    assert "Optimum:" in out and "last iterate" not in out and "not converged" not in err


def test_optimize_api_returns_the_result_and_its_files(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('kind = "static"\nname = "lin"\n[design]\nKv_kN_per_mm = [5.0, 30.0]\n'
                    'alpha = 0.0\n[operating_point]\nF_op_kN = 15.0\n')
    res = studies.optimize(spec, out=tmp_path, plots=False, progress=False)
    assert isinstance(res, optimize_static.StaticResult) and res.ok
    assert res.folder.parent == tmp_path / "optimize_lin" and (tmp_path / "optimize_lin" / "latest").resolve() == res.folder.resolve() and res.files == ["result.json", "report.txt"]
    assert "9.3333" in (res.folder / "report.txt").read_text()
    with pytest.raises(InputError, match="max_iter"):
        studies.optimize(spec, out=tmp_path, max_iter=0)


# the tiny model is coarse on purpose (seconds per simulation); the static command's test
# checks the same provenance fields in the fast tier
@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:rail.n_modes = .* resolves:UserWarning")
def test_optimize_command_dynamic_records_model_run_and_integrator(fstdyn, tmp_path, capsys):
    """One Ipopt iteration of the tiny shipped problem (the tiny model): not converged, so
    exit status 1, and its result.json names the model spec, run and integrator."""
    from importlib import resources
    spec = resources.files("fstdyn.runtime").joinpath("data/optimize_dynamic_tiny.toml")
    assert fstdyn(["optimize", str(spec), "--max-iter", "1", "--no-plots", "--quiet",
                   "--out", str(tmp_path)]) == 1
    out, err = capsys.readouterr()
    assert "note: rail.n_modes = 40" in err and "iter   1" not in err
    assert "results in" in out and "result.json, report.txt" in out
    r = json.loads((tmp_path / "optimize_dynamic_tiny" / "latest" / "result.json").read_text())
    assert r["ipopt"]["iter_count"] == 1
    conf = r["provenance"]["configuration"]
    assert conf["optimisation"] == "dynamic" and conf["problem"]["max_iter"] == 1
    assert conf["problem"]["spec"] == tiny_spec().structural()
    assert conf["model_key"] == store.artefact_key("model", tiny_spec().structural())[:16]
    assert conf["run"] == {"duration_s": 0.3, "speed_kmh": pytest.approx(80.0)}
    assert conf["integrator"]["method"] == "cvodes" and conf["integrator"]["rtol"] == 1e-8
    assert conf["full_model_check"]["enabled"] is False


@pytest.mark.parametrize("text, word", [
    ('kind = "static"\n[design]\nKv_kN_per_mm = [30.0, 5.0]\n', "Kv_kN_per_mm"),
    ('kind = "static"\n[design]\nfoo = 1.0\n', "[design] key"),
    ('kind = "static"\nbogus = 1\n', "top-level key"),
    ('kind = "moving"\n', "kind"),
    ('kind = "static"\n[constraints]\nF_req_kN = -3\n', "F_req_kN"),
    ('kind = "dynamic"\n[objective]\nbands_hz = [9.0]\n', "bands_hz"),
    ('kind = "dynamic"\n[integrator]\nmethod = "idas"\n', "[integrator] method"),
    ('kind = "dynamic"\n[integrator]\nmethod = "cvodes"\ndt = 1e-4\n', "[integrator] dt"),
    ('kind = "dynamic"\n[run]\nduration_s = 0.5\n', "[run] duration_s = 0.5"),
    ('kind = "static"\n[design\n', "malformed"),
])
def test_optimize_command_bad_input(fstdyn, tmp_path, capsys, text, word):
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    assert fstdyn(["optimize", str(spec), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and word in err, err


def test_shipped_example_specs_parse():
    from importlib import resources
    data = resources.files("fstdyn.runtime").joinpath("data")
    names = sorted(p.name for p in data.iterdir() if p.name.startswith("optimize_"))
    assert names
    for n in names:
        kind, name, prob, _ = optimize_files.load(str(data / n))
        assert kind in ("static", "dynamic") and prob.design.names


def test_a_trial_point_where_the_model_is_nan_prints_nothing_mid_progress(capfd):
    """Ipopt backtracks from a NaN trial point; CasADi's per-evaluation warning would print a
    line into the design's progress for each. The solve's status still says what happened."""
    import casadi as ca
    from fstdyn.runtime.optimize.ipopt import ipopt_options
    x = ca.MX.sym("x")
    f = ca.if_else(x > 2, ca.sqrt(x - 1e9), (x - 1) ** 2)          # NaN beyond x = 2
    solver = ca.nlpsol("nan_trial", "ipopt", {"x": x, "f": f}, ipopt_options(50, 1e-10))
    solver(x0=3.0)
    out, err = capfd.readouterr()
    assert "NaN detected" not in out + err
    assert solver.stats()["return_status"] == "Invalid_Number_Detected"
