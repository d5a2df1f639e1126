"""Studies (fstdyn.runtime.study.*, `fstdyn ensemble`, `fstdyn sweep`) on the reduced model
(1 car, 13 slabs, 130 rail modes, 1.75 s: the least run covering the analysis window is
1.71 s) with Zhai's method: statistics, reproducibility, resume after an interrupt, failed
runs, LocalCluster against serial, sweeps, and the t quantiles and Latin hypercube."""
from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
from dataclasses import replace

from importlib import metadata

import numpy as np
import pytest
from conftest import reduced_run

from fstdyn.generated import store
from fstdyn.runtime import cli, provenance
from fstdyn import studies
from fstdyn.cases import Case
from fstdyn.runtime.case import config as case_config
from fstdyn.runtime.core import integrate
from fstdyn.runtime.errors import InputError
from fstdyn.runtime.study import ensemble as study_ensemble
from fstdyn.runtime.study import execution as study_execution
from fstdyn.runtime.study import stats as study_stats
from fstdyn.runtime.study import sweep as study_sweep
from fstdyn.runtime.study import tasks as study_tasks

SPEC = "[model.rail]\nn_modes = 130\n[model.slab]\nn_slabs = 13\n[model.train]\nn_cars = 1\n"
SEEDS = [11, 12]


def run_cli(monkeypatch, argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def opts(work, out):
    return ["--spec", work / "reduced.toml", "--duration", "1.75", "--method", "zhai",
            "--out", out, "--quiet"]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("study")
    (d / "reduced.toml").write_text(SPEC)
    spec, _ = reduced_run()
    study_tasks.prepare_models([spec], log=None)          # generate once, in the client
    return d


def base_cfg(case="case1", seed=1):
    spec, run = reduced_run()
    return case_config.CaseConfig(case=case, spec=spec, run=run, seed=seed,
                                 integrator=integrate.Options(method="zhai", progress=False))


def read_rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


# ------------------------------------------------------------------------------ statistics
def test_t_quantile_known_values():
    for df, t in ((1, 12.706), (2, 4.303), (5, 2.571), (10, 2.228), (30, 2.042)):
        assert study_stats.t_quantile(0.975, df) == pytest.approx(t, abs=5e-4)
    assert study_stats.t_quantile(0.975, 1) == pytest.approx(math.tan(0.475 * math.pi), rel=1e-12)
    assert study_stats.t_quantile(0.975, 2) == pytest.approx(0.95 / math.sqrt(2 * 0.975 * 0.025),
                                                       rel=1e-12)
    assert study_stats.t_quantile(0.95, 4) == pytest.approx(2.132, abs=5e-4)
    assert study_stats.t_quantile(0.975, 120) == pytest.approx(1.980, abs=5e-4)
    assert study_stats.t_quantile(0.975, 1000) == pytest.approx(1.962, abs=5e-4)   # Cornish-Fisher
    assert study_stats.t_quantile(0.975, 10 ** 7) == pytest.approx(1.959964, abs=1e-6)
    assert study_stats.t_quantile(0.025, 5) == pytest.approx(-study_stats.t_quantile(0.975, 5))
    for df in (1, 2, 3, 7, 30, 299):
        assert study_stats.t_cdf(study_stats.t_quantile(0.9, df), df) == pytest.approx(0.9, abs=1e-12)


def test_describe_and_seeds_needed():
    d = study_stats.describe([1.0, 2.0, 3.0, 4.0, float("nan")])
    assert d["n"] == 4 and d["mean"] == 2.5
    assert d["std"] == pytest.approx(math.sqrt(5 / 3))
    assert d["half_width"] == pytest.approx(3.182446 * math.sqrt(5 / 3) / 2, rel=1e-6)
    assert math.isnan(study_stats.describe([1.0])["half_width"])
    s, h = 2.0, 0.5
    n = study_stats.seeds_needed(s, h)
    assert study_stats.t_quantile(0.975, n - 1) * s / math.sqrt(n) <= h
    assert study_stats.t_quantile(0.975, n - 2) * s / math.sqrt(n - 1) > h
    assert n > (1.96 * s / h) ** 2 and n == 64


def test_force_changes_on_log_ratios_stay_above_minus_100_pct():
    # force ratios of 0.1, 1.6, 0.3, 2.0, 0.15 (five seeds): the linear interval of the
    # percentage changes reaches below -100 %, the log-ratio one cannot
    ratios = np.array([0.1, 1.6, 0.3, 2.0, 0.15])
    pct = 100 * (ratios - 1)
    linear = study_stats.describe(pct)
    assert linear["ci_low"] < -100.0
    d = study_stats.describe_ratio(pct)
    assert -100.0 < d["ci_low"] < d["mean"] < d["ci_high"]
    db = 20 * np.log10(ratios)
    h = study_stats.t_quantile(0.975, 4) * np.std(db, ddof=1) / math.sqrt(5)
    assert d["mean_dB"] == pytest.approx(db.mean()) and d["half_width_dB"] == pytest.approx(h)
    geo = 100 * (np.prod(ratios) ** (1 / 5) - 1)                   # the geometric mean change
    assert d["mean"] == pytest.approx(geo)
    assert d["ci_low"] == pytest.approx(100 * (10 ** ((db.mean() - h) / 20) - 1))
    assert d["ci_high"] == pytest.approx(100 * (10 ** ((db.mean() + h) / 20) - 1))
    assert not d["few_seeds"] and study_stats.describe_ratio(pct[:4])["few_seeds"]
    assert math.isnan(d["half_width"])                     # no symmetric half-width in %
    with pytest.raises(ValueError):
        study_stats.describe_ratio([-100.0, 10.0])


def test_force_change_of_a_band_without_force_is_finite():
    from fstdyn.runtime.core import metrics
    f = np.array([8.0, 10.0, 12.5])
    c = metrics.compare_bands((f, [500.0, 0.0, 0.0]), (f, [250.0, 0.0, 400.0]), "force")
    change = c["per_band"]["change"]
    assert change[0] == pytest.approx(-50.0) and change[1] == 0.0
    assert change[2] == pytest.approx(100 * (400.0 / metrics.FORCE_FLOOR_N - 1))
    zero = metrics.compare_bands((f, [500.0, 1e3, 1e3]), (f, [0.0, 1e3, 1e3]), "force")
    assert zero["per_band"]["change"][0] > -100.0
    assert np.isfinite(study_stats.pct_to_db(zero["per_band"]["change"][0]))


def test_latin_hypercube_one_point_per_stratum():
    n, d = 12, 4
    u = study_stats.latin_hypercube(n, d, seed=5)
    assert u.shape == (n, d) and np.all((u >= 0) & (u < 1))
    for j in range(d):
        assert sorted(np.floor(u[:, j] * n).astype(int)) == list(range(n))
    assert np.array_equal(u, study_stats.latin_hypercube(n, d, seed=5))
    assert not np.array_equal(u, study_stats.latin_hypercube(n, d, seed=6))


# ------------------------------------------------------------------------------ ensembles
@pytest.fixture(scope="module")
def ensemble(work):
    """The same two-case, two-seed ensemble, serial, twice into separate folders."""
    mp = pytest.MonkeyPatch()
    out = []
    try:
        for name in ("a", "b"):
            rc, so, err = run_cli(mp, ["ensemble", "case1", "case4", "--seeds", 2, "--seed0",
                                       SEEDS[0], "--serial", *opts(work, work / name)])
            assert rc == 0, err
            out.append((work / name / "ensemble_case1_case4" / "latest", so))
    finally:
        mp.undo()
    return out


@pytest.mark.slow
def test_ensemble_files_and_paired_changes(ensemble):
    folder, text = ensemble[0]
    for f in ("runs.csv", "timing.csv", "summary.csv", "summary.json", "summary.md",
              "ensemble_spectra.png", "ensemble_changes.pdf"):
        assert (folder / f).is_file(), f
    assert len(list((folder / "runs").glob("*.json"))) == 4
    rows = read_rows(folder / "runs.csv")
    assert [(r["case"], int(r["seed"])) for r in rows] == \
        [("case1", 11), ("case1", 12), ("case4", 11), ("case4", 12)]
    assert all(r["status"] == "ok" for r in rows)
    by = {(r["case"], int(r["seed"])): r for r in rows}
    for s in SEEDS:          # changes are formed seed by seed against the baseline
        for band in ("8", "10", "12.5"):
            assert float(by["case4", s][f"dVAL_{band}Hz_dB"]) == pytest.approx(
                float(by["case4", s][f"VAL_{band}Hz_dB"]) - float(by["case1", s][f"VAL_{band}Hz_dB"]))
            ratio = float(by["case4", s][f"F_iso_{band}Hz_N"]) / float(by["case1", s][f"F_iso_{band}Hz_N"])
            assert float(by["case4", s][f"dF_iso_{band}Hz_pct"]) == pytest.approx(100 * (ratio - 1))
        assert by["case1", s]["dVAL_10Hz_dB"] == ""
    # the seeds are different realisations: the levels differ between them
    assert by["case1", 11]["VAL_10Hz_dB"] != by["case1", 12]["VAL_10Hz_dB"]
    summ = json.loads((folder / "summary.json").read_text())
    st = summ["stats"]["case4"]["dVAL_10Hz_dB"]
    vals = [float(by["case4", s]["dVAL_10Hz_dB"]) for s in SEEDS]
    assert st["n"] == 2 and st["mean"] == pytest.approx(np.mean(vals))
    assert st["half_width"] == pytest.approx(12.7062 * np.std(vals, ddof=1) / math.sqrt(2),
                                             rel=1e-4)
    # force changes: the geometric mean of the seeds' ratios, the interval above -100 %
    sf = summ["stats"]["case4"]["dF_iso_10Hz_pct"]
    ratios = [1 + float(by["case4", s]["dF_iso_10Hz_pct"]) / 100 for s in SEEDS]
    assert sf["mean"] == pytest.approx(100 * (math.prod(ratios) ** (1 / len(SEEDS)) - 1))
    assert -100.0 < sf["ci_low"] <= sf["mean"] <= sf["ci_high"] and sf["few_seeds"]
    assert summ["results_version"] == study_stats.STATS_VERSION and summ["min_seeds"] == 5
    assert "needs" in text and "seeds" in text and "indicative only" in text


def _check_provenance(prov, configuration_keys):
    assert prov["fstdyn"] == provenance.version() == metadata.version("fstdyn")
    assert prov["commit"] == provenance.git_commit()
    assert {"python", "casadi", "sympy", "numpy"} <= set(prov["versions"])
    assert prov["created"][:4].isdigit() and "T" in prov["created"]
    assert configuration_keys <= set(prov["configuration"])


def _check_setup(cfg: dict):
    """A run configuration of the reduced model, 1.75 s at 80 km/h with Zhai's method."""
    assert cfg["spec"]["rail"]["n_modes"] == 130 and cfg["spec"]["slab"]["n_slabs"] == 13
    assert cfg["spec"]["train"]["n_cars"] == 1
    assert cfg["run"]["duration"] == 1.75 and cfg["run"]["speed"] == pytest.approx(80 / 3.6)
    assert cfg["integrator"]["method"] == "zhai"


def _check_config_columns(rows):
    model_key = store.artefact_key("model", reduced_run()[0].structural())[:16]
    for r in rows:
        assert r["model"] == "1 car; 13 slabs (3 bending modes); 130 rail modes"
        assert r["model_key"] == model_key and r["method"] == "zhai"
        assert float(r["duration_s"]) == 1.75 and float(r["speed_kmh"]) == pytest.approx(80.0)
        assert len(r["key"]) == 16


@pytest.mark.slow
def test_ensemble_outputs_record_provenance(ensemble):
    folder, _ = ensemble[0]
    rows = read_rows(folder / "runs.csv")
    _check_config_columns(rows)
    summary = json.loads((folder / "summary.json").read_text())
    prov = summary["provenance"]
    assert json.loads((folder / "provenance.json").read_text()) == prov
    _check_provenance(prov, {"cases", "baseline", "seeds", "runs"})
    conf = prov["configuration"]
    assert set(conf["cases"]) == {"case1", "case4"} and conf["seeds"] == SEEDS
    for cfg in conf["cases"].values():
        _check_setup(cfg)
    assert conf["cases"]["case4"]["isolator_values"]["alpha"] == 0.8
    # every row's key names its run in provenance.json and its record in runs/
    by_key = {r["key"]: r for r in conf["runs"]}
    assert [(by_key[r["key"]]["case"], by_key[r["key"]]["seed"]) for r in rows] == \
        [(r["case"], int(r["seed"])) for r in rows]
    timing = read_rows(folder / "timing.csv")
    assert {r["key"] for r in timing} == set(by_key)
    for f in (folder / "runs").glob("*.json"):
        rec = json.loads(f.read_text())
        assert rec["key"] in by_key and rec["provenance"]["configuration"]["key"] == rec["key"]
        _check_setup(rec["provenance"]["configuration"])
    md = (folder / "summary.md").read_text()
    assert f"fstdyn {provenance.version()} (" in md and "CasADi" in md
    assert "1.75 s at 80 km/h; integrator zhai" in md and "130 rail modes" in md


@pytest.mark.slow
def test_api_ensemble_of_cases_is_the_commands_ensemble(work, ensemble, monkeypatch):
    """Case objects give the runs the command made from names and flags: all found on disk."""
    folder = ensemble[0][0]
    table = (folder / "runs.csv").read_bytes()

    def no_simulation(cfg):
        raise AssertionError(f"{cfg.case} seed {cfg.seed} simulated again")
    monkeypatch.setattr(study_execution, "execute", no_simulation)
    cases = [Case.table4(c).reduced().with_integrator(method="zhai") for c in ("case4", "case1")]
    res = studies.ensemble(cases, seeds=2, seed0=SEEDS[0], baseline=cases[1], out=work / "a",
                           serial=True, plots=False, progress=False)
    assert res.folder.resolve() == folder.resolve() and res.cases == ["case1", "case4"] and res.complete
    assert res.runs == 4 and {"runs.csv", "provenance.json", "summary.json"} <= set(res.files)
    assert (folder / "runs.csv").read_bytes() == table
    with pytest.raises(InputError, match="the same irregularity"):
        studies.ensemble([cases[0], cases[1].with_irregularity(track_class=4)], seeds=2,
                         out=work / "a", serial=True)


@pytest.mark.slow
def test_same_seeds_give_identical_statistics(ensemble):
    (a, _), (b, _) = ensemble
    assert (a / "runs.csv").read_bytes() == (b / "runs.csv").read_bytes()
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert sa["stats"] == sb["stats"] and sa["bands"] == sb["bands"]


@pytest.mark.slow
def test_local_cluster_gives_the_serial_table(work, ensemble, monkeypatch):
    rc, _, err = run_cli(monkeypatch, ["ensemble", "case1", "case4", "--seeds", 2, "--seed0",
                                       SEEDS[0], "--workers", 2, "--no-plots",
                                       *opts(work, work / "dask")])
    assert rc == 0, err
    folder = work / "dask" / "ensemble_case1_case4" / "latest"
    assert (folder / "runs.csv").read_bytes() == (ensemble[0][0] / "runs.csv").read_bytes()
    timing = read_rows(folder / "timing.csv")
    workers = {r["worker"] for r in timing}
    assert 1 <= len(workers) <= 2 and f":{os.getpid()}" not in "".join(workers)
    # each worker process loads the model once, on its first task
    loads = [r["worker"] for r in timing if float(r["model_load_s"]) > 0]
    assert sorted(loads) == sorted(workers)


@pytest.mark.slow
def test_interrupted_study_resumes_without_redoing_runs(work, monkeypatch):
    tasks = study_ensemble.ensemble_tasks({"case1": base_cfg()}, [21, 22, 23, 24])
    calls = []
    real = study_tasks.execute

    def interrupt_after_two(cfg):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(cfg.seed)
        return real(cfg)

    monkeypatch.setattr(study_execution, "execute", interrupt_after_two)
    folder = work / "resume"
    out = study_execution.run_study(tasks, folder, study_execution.SerialBackend(), log=None)
    assert out.interrupted and out.executed == 2 and len(out.records) == 2
    files = sorted((folder / "runs").iterdir())
    assert len(files) == 2 and not any(f.name.startswith(".") for f in files)
    stamp = {f.name: f.read_bytes() for f in files}

    calls.clear()
    monkeypatch.setattr(study_execution, "execute",
                        lambda cfg: (calls.append(cfg.seed), real(cfg))[1])
    out = study_execution.run_study(tasks, folder, study_execution.SerialBackend(), max_runs=1, log=None)
    assert calls == [23] and out.reused == 2 and out.remaining == 1
    out = study_execution.run_study(tasks, folder, study_execution.SerialBackend(), log=None)
    assert calls == [23, 24] and out.reused == 3 and out.remaining == 0
    assert len(out.records) == 4 and not out.failed
    for name, data in stamp.items():                # finished runs were not written again
        assert (folder / "runs" / name).read_bytes() == data
    out = study_execution.run_study(tasks, folder, study_execution.SerialBackend(), log=None)
    assert out.executed == 0 and calls == [23, 24]


def test_a_study_asked_for_more_seeds_takes_the_runs_it_shares_with_an_earlier_one(
        work, monkeypatch):
    calls = []

    def fake_execute(cfg):
        calls.append(cfg.seed)
        return {"record_version": study_tasks.RECORD_VERSION, "key": cfg.key(),
                "status": "failed" if cfg.seed == 43 else "ok", "seed": cfg.seed,
                "error": "RunError: bistable"}
    monkeypatch.setattr(study_execution, "execute", fake_execute)
    monkeypatch.setattr(study_execution, "prepare_models", lambda specs, log: None)
    cfgs = {"case1": base_cfg()}
    name = work / "more_seeds" / "ensemble_case1"
    serial = study_execution.SerialBackend

    first = study_ensemble.ensemble_tasks(cfgs, [41, 42, 43])
    study_execution.run_study(first, name / "three", serial(), others=name, log=None)
    assert calls == [41, 42, 43]
    (name / "latest").symlink_to("three")            # a link to a folder is not a second one
    calls.clear()
    lines = []
    more = study_ensemble.ensemble_tasks(cfgs, [41, 42, 43, 44])
    out = study_execution.run_study(more, name / "four", serial(), others=name, log=lines.append)
    # 41 and 42 come from the earlier study; its failed 43 is simulated again, and 44 is new
    assert calls == [43, 44] and out.reused == 2 and out.executed == 2
    assert "2 runs taken from other studies of the same name" in lines[0]
    for t in first[:2]:                   # copied whole: this folder stands on its own
        assert (name / "four" / "runs" / t.filename).read_bytes() == \
            (name / "three" / "runs" / t.filename).read_bytes()
    assert sorted(f.name for f in (name / "four" / "runs").iterdir()) == \
        sorted(t.filename for t in more)
    # another case's runs (other keys) are never taken
    other = study_ensemble.ensemble_tasks({"case4": base_cfg("case4")}, [41])
    calls.clear()
    study_execution.run_study(other, name / "case4", serial(), others=name, log=None)
    assert calls == [41]
    calls.clear()                          # without `others`, nothing is looked for beside it
    study_execution.run_study(more, name / "alone", serial(), log=None)
    assert calls == [41, 42, 43, 44]


def test_an_ensemble_asked_for_more_seeds_simulates_only_the_new_ones(work, monkeypatch):
    calls = []
    real = study_execution.execute
    monkeypatch.setattr(study_execution, "execute",
                        lambda cfg: (calls.append(cfg.seed), real(cfg))[1])
    case = Case.table4("case1").reduced().with_integrator(method="zhai")
    one = studies.ensemble(case, seeds=1, seed0=51, out=work / "grow", serial=True, plots=False,
                           progress=False)
    two = studies.ensemble(case, seeds=2, seed0=51, out=work / "grow", serial=True, plots=False,
                           progress=False)
    assert calls == [51, 52] and two.folder != one.folder and two.complete
    first, both = ({f.name for f in (r.folder / "runs").iterdir()} for r in (one, two))
    assert len(first) == 1 and len(both) == 2 and first < both          # seed 51's run copied


def test_local_workers_keep_glibcs_own_memory_rule():
    """Not Dask's MALLOC_TRIM_THRESHOLD_ (execution.DaskBackend.WORKER_CONFIG): with it a
    static solve took nine times the page faults in a worker, and 1.3 times as long. Nor the
    stack sampling of Dask's profile."""
    before = os.environ.get("MALLOC_TRIM_THRESHOLD_")        # the user's own, if any
    with study_execution.DaskBackend(n_workers=1) as be:
        seen = be.client.run(os.environ.get, "MALLOC_TRIM_THRESHOLD_")
        assert list(seen.values()) == [before], seen
        assert be.client.run(os.environ.get, "OPENBLAS_NUM_THREADS").popitem()[1] == "1"
        import dask
        profiled = be.client.run(dask.config.get, "distributed.worker.profile.enabled")
        assert list(profiled.values()) == [False], profiled
    # the nanny sets it in this process's environment too, for every process started later
    assert os.environ.get("MALLOC_TRIM_THRESHOLD_") == before


def test_failed_run_is_recorded_and_the_study_goes_on(work, monkeypatch):
    # T1-4 (l_hat = 0.3) is bistable: no usable static equilibrium (RunError in the task)
    cfgs = {"case1": base_cfg("case1"), "T1-4": base_cfg("T1-4")}
    tasks = study_ensemble.ensemble_tasks(cfgs, [31, 32])
    tasks.insert(1, study_tasks.RunTask(replace(base_cfg("case4", 31),
                                          overrides={"E_r": float("nan")})))   # injected failure
    folder = work / "failing"
    out = study_execution.run_study(tasks, folder, study_execution.SerialBackend(), log=None)
    assert out.executed == 5 and out.failed == 3
    recs = [out.records[t.key] for t in tasks]
    assert [r["status"] for r in recs] == ["ok", "failed", "ok", "failed", "failed"]
    for r in recs[3:]:
        assert "RunError" in r["error"] and "Traceback" in r["traceback"]
    assert "non-finite" in recs[1]["error"]
    on_disk = json.loads((folder / "runs" / tasks[3].filename).read_text())
    assert on_disk["status"] == "failed" and on_disk["traceback"] == recs[3]["traceback"]
    res = study_ensemble.ensemble_result(cfgs, "case1", [31, 32], out.records)
    assert res.failed == 2 and res.stats["T1-4"]["VAL_peak_dB"]["n"] == 0
    assert res.stats["case1"]["VAL_peak_dB"]["n"] == 2
    # a run without a record (interrupted, capped, lost with the scheduler) is "not run"
    fewer = {k: v for k, v in out.records.items() if k != tasks[0].key}
    res = study_ensemble.ensemble_result(cfgs, "case1", [31, 32], fewer)
    assert res.missing == 1 and [r["status"] for r in res.rows].count("not run") == 1
    assert "1 runs not run (a plain re-run does these)" in study_ensemble.ensemble_text(res)
    res.configuration = {"cases": {c: cfg.to_dict() for c, cfg in cfgs.items()}}
    study_ensemble.write_ensemble(res, work / "partial")          # the file says so too
    md = (work / "partial" / "summary.md").read_text()
    assert "**Partial:** 2 failed runs and 1 runs not run are left out" in md
    assert "## case1 (1 of 2 runs ok)" in md and "## T1-4 (0 of 2 runs ok)" in md
    # failed runs are kept on a restart (deterministic), simulated again on request
    calls = []
    real = study_tasks.execute
    monkeypatch.setattr(study_execution, "execute", lambda cfg: (calls.append(cfg.case), real(cfg))[1])
    assert study_execution.run_study(tasks, folder, study_execution.SerialBackend(), log=None).executed == 0
    study_execution.run_study(tasks, folder, study_execution.SerialBackend(), retry_failed=True, log=None)
    assert sorted(calls) == ["T1-4", "T1-4", "case4"]


# ------------------------------------------------------------------------------ sweeps
SWEEP = """name = "map"
base = "case4"
baseline = "case1"
[design]
method = "grid"
[parameters]
Kv_kN_per_mm = [10.0, 15.0]
alpha = [0.0, 0.5]
[run]
duration_s = 1.75
[integrator]
method = "zhai"
""" + SPEC


@pytest.mark.slow
def test_sweep_grid_table_and_design_map(work, monkeypatch):
    (work / "sweep.toml").write_text(SWEEP)
    rc, out, err = run_cli(monkeypatch, ["sweep", work / "sweep.toml", "--serial", "--quiet",
                                         "--out", work / "sw"])
    assert rc == 0, err
    folder = work / "sw" / "sweep_map" / "latest"
    rows = read_rows(folder / "sweep.csv")
    assert len(rows) == 5 and [r["point"] for r in rows] == ["0", "1", "2", "3", "baseline"]
    pts = {(float(r["Kv_kN_per_mm"]), float(r["alpha"])): r for r in rows[:4]}
    assert set(pts) == {(10.0, 0.0), (10.0, 0.5), (15.0, 0.0), (15.0, 0.5)}
    assert all(r["status"] == "ok" and r["speed_kmh"] == "80.0" for r in rows)
    # Kv 10 kN/mm with alpha 0 is case 1's linear spring: no change against the baseline
    assert float(pts[10.0, 0.0]["dVAL_peak_dB"]) == 0.0
    assert float(pts[15.0, 0.5]["dVAL_peak_dB"]) != 0.0
    # a stiffer spring deflects less
    assert float(pts[15.0, 0.0]["max_slab_slab_mm"]) < float(pts[10.0, 0.0]["max_slab_slab_mm"])
    assert len(read_rows(folder / "points.csv")) == 4
    assert (folder / "design_map.png").is_file() and (folder / "sweep.json").is_file()
    # provenance: the key and configuration columns, sweep.json and provenance.json
    _check_config_columns(rows)
    design = json.loads((folder / "sweep.json").read_text())
    assert json.loads((folder / "provenance.json").read_text()) == design["provenance"]
    _check_provenance(design["provenance"], {"base", "baseline", "parameters", "points", "runs"})
    conf = design["provenance"]["configuration"]
    _check_setup(conf["base"])
    _check_setup(conf["baseline"])
    assert conf["file"] == str(work / "sweep.toml") and len(conf["points"]) == 4
    assert {r["key"] for r in conf["runs"]} == {r["key"] for r in rows}


def test_sweep_lhs_points(work):
    (work / "lhs.toml").write_text(
        'base = "case4"\nseeds = 2\n[design]\nmethod = "lhs"\nsamples = 6\nseed = 4\n'
        '[parameters]\nKv_kN_per_mm = [8.0, 16.0]\nalpha = [0.0, 1.0]\nclass = [4, 5, 6]\n'
        'speed_kmh = {values = [60.0, 100.0]}\n[run]\nduration_s = 1.75\n' + SPEC)
    sw = study_sweep.read_sweep(work / "lhs.toml")
    assert len(sw.points) == 6
    kv = np.array([p["Kv_kN_per_mm"] for p in sw.points])
    assert sorted(np.floor((kv - 8.0) / 8.0 * 6).astype(int)) == list(range(6))
    assert {p["class"] for p in sw.points} <= {4, 5, 6}
    assert {p["speed_kmh"] for p in sw.points} <= {60.0, 100.0}
    pts, bases = study_sweep.sweep_tasks(sw)
    assert len(pts) == 12 and not bases
    c = study_sweep.point_config(sw, 0, 7)
    assert c.seed == 7 and c.track_class == sw.points[0]["class"]
    # the same travel distance at another speed
    assert c.run.duration * c.run.speed == pytest.approx(sw.base.run.duration * sw.base.run.speed)


def test_a_band_label_is_counted_not_averaged():
    """Seeds finding the resonance in 8 and 12.5 Hz do not make it a '10.2 Hz' resonance."""
    from fstdyn.runtime.study.ensemble import band_counts_text, statistics
    d = statistics("resonance_band_hz")([8.0, 12.5, 12.5, 8.0, 12.5])
    assert d["mean"] == 12.5 and d["counts"] == {"12.5": 3, "8": 2} and d["n"] == 5
    assert band_counts_text(d) == "12.5 Hz in 3 of 5 runs (others: 8 Hz: 2)"
    assert statistics("resonance_band_hz")([10.0, 8.0])["mean"] == 8.0      # a tie: the lower
    assert statistics("max_slab_mid_mm")([1.0, 2.0])["mean"] == 1.5
