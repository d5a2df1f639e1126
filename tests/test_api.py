"""The public Python API (`import fstdyn`): cases, simulate, results, files, the isolator law."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

import fstdyn
from fstdyn.runtime.case import files as case_files
from fstdyn.runtime.errors import FstdynError, InputError

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def reduced4():
    """Case 4 on the reduced model, Zhai's method (the quickest integrator on it)."""
    return fstdyn.Case.table4("case4").reduced().with_integrator(method="zhai")


@pytest.fixture(scope="module")
def result4(reduced4):
    return fstdyn.simulate(reduced4)


# ------------------------------------------------------------------------------ the front door
def test_version_and_names():
    assert fstdyn.__version__ == metadata.version("fstdyn")
    for name in ("Case", "Result", "simulate", "compare", "ensemble", "sweep", "optimize",
                 "generate", "load", "qzs"):
        obj = getattr(fstdyn, name)
        assert (obj.__doc__ or "").strip(), name
    with pytest.raises(AttributeError):
        fstdyn.no_such_name                          # noqa: B018


def test_importing_the_generator_does_not_load_the_runtime():
    code = ("import sys, fstdyn.generator.beams; "
            "print([m for m in sys.modules if m.startswith(('fstdyn.runtime.core', 'casadi'))])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "fstdyn.runtime.core" not in out.stdout, out.stdout


def test_every_public_name_has_a_docstring_with_an_example():
    from fstdyn import dynamics
    for obj in (fstdyn.Case, fstdyn.simulate, fstdyn.compare, fstdyn.load, fstdyn.Result,
                fstdyn.Case.table4, fstdyn.Case.with_isolator, fstdyn.Case.with_model,
                fstdyn.Case.with_run, fstdyn.Case.with_irregularity, fstdyn.Case.with_integrator,
                fstdyn.Case.reduced, fstdyn.Result.series, fstdyn.Result.plot, fstdyn.Result.save,
                fstdyn.Result.to_xarray, fstdyn.qzs.force, fstdyn.qzs.evaluate, fstdyn.modes,
                fstdyn.modes_vs_load, fstdyn.frf, dynamics.check_load,
                dynamics.ModalReport, dynamics.FrequencyResponse, fstdyn.FstdynError,
                fstdyn.IncompleteRunWarning):
        assert ">>>" in (obj.__doc__ or ""), obj


def test_the_errors_a_user_catches_are_public_names():
    from fstdyn.runtime import errors
    assert {"FstdynError", "InputError", "FileInputError", "OutputError", "RunError",
            "SpecError", "IncompleteRunWarning"} <= set(dir(fstdyn))
    with pytest.raises(fstdyn.SpecError, match="n_modes"):
        fstdyn.Case.table4("case4").with_model(n_modes=0)
    assert fstdyn.InputError is errors.InputError and issubclass(fstdyn.RunError, fstdyn.FstdynError)
    with pytest.raises(fstdyn.InputError, match="l_hat = 1.2"):
        fstdyn.Case.table4("case4").with_isolator(l_hat=1.2)


# ------------------------------------------------------------------------------ cases
def test_case_from_table4_keywords_and_changes():
    c4 = fstdyn.Case.table4("case4")
    assert c4.isolator == pytest.approx({"Kv_kN_per_mm": 15.0, "alpha": 0.8, "L_mm": 10.0,
                                         "l_hat": 0.6})
    stiff = c4.with_isolator(Kv_kN_per_mm=18.0)
    assert stiff.config.isolator_values()["Kv"] == pytest.approx(18e6)      # SI inside
    assert stiff.isolator["alpha"] == 0.8 and c4.isolator["Kv_kN_per_mm"] == 15.0  # immutable
    assert stiff.key != c4.key
    assert stiff.name == "case4-custom" and c4.with_isolator(alpha=0.5, name="mine").name == "mine"
    assert stiff.with_isolator(alpha=0.5).name == "case4-custom"          # renamed once
    mine = fstdyn.Case("mine", Kv_kN_per_mm=12.0, alpha=0.5, L_mm=10.0, l_hat=0.6)
    assert mine.name == "mine" and mine.config.isolator_values()["alpha"] == 0.5
    r = c4.reduced()
    assert (r.config.spec.rail.n_modes, r.config.spec.slab.n_slabs, r.config.spec.train.n_cars,
            r.config.run.duration) == (130, 13, 1, 1.75)
    assert c4.with_run(speed_kmh=72.0).config.run.speed == pytest.approx(20.0)
    assert c4.with_irregularity(seed=7).key != c4.key
    assert c4.with_integrator(method="idas").config.integrator.method == "idas"
    assert c4.with_parameters(Cv=2400.0).config.overrides == {"Cv": 2400.0}


@pytest.mark.parametrize("build, parameter", [
    (lambda: fstdyn.Case.table4("case9"), "Table 4 case"),
    (lambda: fstdyn.Case.table4("case4").with_isolator(l_hat=1.2), "l_hat"),
    (lambda: fstdyn.Case.table4("case4").with_isolator(Kv_kN_per_mm=-1.0), "Kv_kN_per_mm"),
    (lambda: fstdyn.Case.table4("case4").with_run(speed_kmh=0.0), "speed_kmh"),
    (lambda: fstdyn.Case.table4("case4").with_irregularity(band_m=(30.0, 0.1)), "band_m"),
    (lambda: fstdyn.Case.table4("case4").with_irregularity(track_class=9), "track_class"),
    (lambda: fstdyn.Case.table4("case4").with_integrator(method="euler"), "method"),
    (lambda: fstdyn.Case.table4("case4").with_parameters(Kx=1.0), "parameter"),
    (lambda: fstdyn.Case("x"), "Kv_kN_per_mm"),
])
def test_bad_input_is_one_line_naming_the_parameter(build, parameter):
    with pytest.raises(InputError) as exc:
        build()
    msg = str(exc.value)
    assert exc.value.parameter.startswith(parameter) and "\n" not in msg, msg


def test_a_case_file_gives_the_same_case_as_the_command_line(tmp_path):
    f = tmp_path / "soft.toml"
    f.write_text('name = "soft"\n[isolator]\nKv_kN_per_mm = 8.0\nalpha = 0.0\n'
                 '[irregularity]\nseed = 11\n[run]\nspeed_kmh = 60.0\n')
    case = fstdyn.Case.from_toml(f)
    cfg, _ = case_files.to_config(case_files.resolve(str(f)), progress=False)
    assert case.key == cfg.key() and case.name == "soft"
    same = fstdyn.Case("soft", Kv_kN_per_mm=8.0).with_irregularity(seed=11).with_run(speed_kmh=60.0)
    assert same.config.isolator_values() == case.config.isolator_values()
    with pytest.raises(FstdynError):
        fstdyn.Case.from_toml(tmp_path / "missing.toml")


# ------------------------------------------------------------------------------ results
def test_simulate_returns_a_result_with_units_and_series(result4):
    r = result4
    assert r.complete and r.name == "case4" and re.fullmatch(r"[0-9a-f]{16}", r.key)
    assert r.units["max_slab_mid_mm"] == "mm"
    z = r.series("slab_displacement")
    assert z.shape == r.t.shape
    # the summary's maximum is taken over the analysis window: never above the whole record's
    assert r.summary["max_slab_mid_mm"] <= 1e3 * np.max(np.abs(z)) + 1e-9
    assert r.series("wheel_rail_force").shape == (r.t.size, 4)     # one car: four wheels
    assert r.unit("wheel_rail_force") == "N" and "mid-point" in r.describe("slab_displacement")
    assert r.unit("max_slab_mid_mm") == "mm" and r.unit("Z_s") == "m"
    with pytest.raises(InputError, match="unit of = 'nope'"):
        r.unit("nope")
    with pytest.raises(InputError):
        r.series("no_such_series")
    assert [c["ok"] for c in r.safety] == [c["ok"] for c in r.summary["safety"]]


def test_a_run_that_did_not_complete_warns_and_passes_no_safety_check(reduced4):
    """A Zhai step above the model's stable one diverges: the result says why, with the limit,
    IncompleteRunWarning says so, and none of its safety checks is passed (a design script
    testing all(ok) must not call it safe)."""
    with pytest.warns(fstdyn.IncompleteRunWarning, match="did not complete"):
        r = fstdyn.simulate(reduced4.with_integrator(dt=2.5e-4))
    assert not r.complete and "is above the stable step" in r.failure
    assert "--method idas" in r.failure
    assert len(r.safety) == 3 and not any(c["ok"] for c in r.safety)
    assert all(c["value"] is None and "not judged" in c["note"] for c in r.safety)


@pytest.mark.parametrize("build, parameter", [
    (lambda: fstdyn.Case("x", Kv_kN_per_mm=1.8e7), "Kv_kN_per_mm"),          # N/m for kN/mm
    (lambda: fstdyn.Case.table4("case4").with_isolator(Kv_kN_per_mm=0.001), "Kv_kN_per_mm"),
    (lambda: fstdyn.Case("x", Kv_kN_per_mm=15, alpha=0.8, L_mm=0.01, l_hat=0.6), "L_mm"),
    (lambda: fstdyn.Case.table4("case1").with_run(speed_kmh=2000), "speed_kmh")])
def test_the_api_refuses_what_a_case_file_refuses(build, parameter):
    """The Python API checks values as a case file's are checked (the law's and the plausible
    ranges), so a unit mistake is refused before a model is built, not simulated."""
    with pytest.raises(InputError, match=rf"^{parameter} = .*allowed .*plausible"):
        build()


def test_integrator_options_out_of_range_name_the_option():
    from fstdyn.runtime.core import integrate
    with pytest.raises(InputError, match=r"^dt = 0.01: allowed a whole fraction"):
        integrate.Options(dt=0.01).check()
    with pytest.raises(InputError, match=r"^method = 'rk4': allowed one of cvodes, idas, zhai"):
        integrate.Options(method="rk4").check()
    with pytest.raises(InputError, match=r"^rtol = 2: allowed 0 < rtol < 1"):
        integrate.Options(rtol=2.0).check()


def test_plot_returns_axes_in_user_units(result4):
    ax = result4.plot("slab_displacement")
    y = ax.lines[0].get_ydata()
    assert np.allclose(y, 1e3 * result4.series("slab_displacement"))
    assert "(mm)" in ax.get_ylabel()


def test_save_and_load_round_trip_with_provenance(result4, tmp_path):
    folder = result4.save(tmp_path / "r")
    back = fstdyn.load(folder)
    for name in ("Z_r", "Z_s", "A_s", "P_w", "F_iso"):
        assert np.array_equal(back.series(name), result4.series(name)), name
    s = json.loads((folder / "summary.json").read_text())
    prov = s["provenance"]
    assert prov["fstdyn"] == fstdyn.__version__
    assert {"python", "casadi", "sympy", "numpy"} <= set(prov["versions"])
    cfg = s["config"]
    assert cfg["spec"]["rail"]["n_modes"] == 130 and cfg["run"]["duration"] == 1.75
    assert cfg["integrator"]["method"] == "zhai"
    with pytest.raises(FstdynError):
        fstdyn.load(tmp_path / "nothing-here")
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())  # no temporary left


def test_save_replaces_a_saved_result_but_never_deletes_anything_else(result4, reduced4,
                                                                        tmp_path, monkeypatch):
    folder = result4.save(tmp_path / "r")
    (folder / "fig12_displacement.png").write_bytes(b"")    # as Result.figures names them
    assert result4.save(folder) == folder                # a saved case folder: replaced
    assert fstdyn.load(folder).key == result4.key
    mine = tmp_path / "mine"
    (mine / "keep").mkdir(parents=True)
    (mine / "notes.txt").write_text("thesis")
    (mine / "keep" / "a.txt").write_text("x")
    with pytest.raises(fstdyn.OutputError, match=r"holds keep/, notes.txt, not only a saved"):
        result4.save(mine)
    (folder / "notes.txt").write_text("mine")           # a result with the user's file in it
    with pytest.raises(fstdyn.OutputError, match="holds notes.txt"):
        result4.save(folder)
    assert (mine / "notes.txt").read_text() == "thesis" and (mine / "keep" / "a.txt").exists()
    (tmp_path / "afile").write_text("x")
    with pytest.raises(fstdyn.OutputError, match="a file, not a folder"):
        result4.save(tmp_path / "afile")
    monkeypatch.chdir(mine)
    with pytest.raises(fstdyn.OutputError, match="the current folder"):
        result4.save(".")
    assert (tmp_path / "afile").read_text() == "x" and (folder / "notes.txt").exists()
    kept = result4.save(tmp_path / "kept")                  # another key's result: kept
    seed7 = fstdyn.simulate(reduced4.with_irregularity(seed=7))
    with pytest.raises(fstdyn.OutputError, match="another configuration"):
        seed7.save(kept)
    assert fstdyn.load(kept).key == result4.key
    (tmp_path / "link").symlink_to(kept, target_is_directory=True)
    with pytest.raises(fstdyn.OutputError, match="is a link"):
        result4.save(tmp_path / "link")


def test_simulate_with_out_reuses_by_key(reduced4, tmp_path):
    first = fstdyn.simulate(reduced4, out=tmp_path)
    assert first.folder == tmp_path / "case4" / reduced4.key
    again = fstdyn.simulate(reduced4, out=tmp_path)
    assert again.folder == first.folder
    assert (tmp_path / "case4" / "latest").resolve() == first.folder.resolve()
    assert fstdyn.load(tmp_path / "case4").key == reduced4.key


def test_xarray_and_netcdf(result4, tmp_path):
    xr = pytest.importorskip("xarray")
    pytest.importorskip("scipy")                     # the NetCDF writer xarray uses here
    ds = result4.to_xarray()
    assert ds["Z_s"].attrs["units"] == "m" and ds["t"].attrs["units"] == "s"
    assert ds.attrs["key"] == result4.key and "fstdyn" in json.loads(ds.attrs["provenance"])
    path = result4.to_netcdf(tmp_path / "case4.nc")
    with xr.open_dataset(path) as back:
        assert np.array_equal(back["P_w"].values, result4.series("P_w"))
        assert back.attrs["max_slab_mid_mm"] == pytest.approx(result4.summary["max_slab_mid_mm"])


def test_compare_writes_a_key_tagged_comparison(tmp_path, capfd):
    from fstdyn.running import stderr_log
    cases = [fstdyn.Case.table4(n).reduced().with_integrator(method="zhai") for n in ("case1", "case4")]
    comp = fstdyn.compare(cases, out=tmp_path, figures=False, log=stderr_log)
    assert set(comp["results"]) == {"case1", "case4"}
    stages = [ln for ln in capfd.readouterr().err.splitlines() if "[3/4] integration" in ln]
    # every stage line names its case, whether the cases ran in turn or side by side
    assert {ln.split(":")[0] for ln in stages} == {"case1", "case4"}, stages
    assert (comp["folder"] / "comparison.json").is_file()
    assert comp["folder"].parent == tmp_path / "compare_case1_case4"
    # each safety verdict says what it is on: the value, with its unit
    (slab,) = [r for r in comp["rows"] if r["quantity"].startswith("slab ≤ 3 mm")]
    for n, res in comp["results"].items():
        value = next(c["value"] for c in res.safety if c["quantity"] == "max slab displacement")
        assert slab["values"][n] in ("ok", "EXCEEDED") and slab["notes"][n] == f"{value:.3g} mm"
    # what produced it: the version, and the saved case results it was built from
    record = json.loads((comp["folder"] / "comparison.json").read_text())["provenance"]
    assert record["fstdyn"] == fstdyn.__version__ and record["configuration"]["baseline"] == "case1"
    assert {n: c["key"] for n, c in record["configuration"]["cases"].items()} == {
        n: r.key for n, r in comp["results"].items()}
    with pytest.raises(InputError):
        fstdyn.compare([cases[0], cases[1].with_irregularity(seed=5)])


# ------------------------------------------------------------------------------ the isolator law
def test_qzs_law_steel_spring_is_linear_and_qzs_matches_the_closed_form():
    x = np.linspace(-3e-3, 3e-3, 7)
    assert np.allclose(fstdyn.qzs.force(x, Kv=10e6, alpha=0.0, L=0.01, l_hat=0.6), 10e6 * x,
                       rtol=0, atol=1e-6)
    Kv, alpha, L, l_hat = 15e6, 0.8, 0.01, 0.6
    l = l_hat * L
    # Eq. 4 of the paper: F = Kv x + 2 Kh x (1 - L / sqrt(x^2 + l^2)), Kh = alpha Kv / 2
    F = Kv * x + alpha * Kv * x * (1.0 - L / np.sqrt(x**2 + l**2))
    assert np.allclose(fstdyn.qzs.force(x, Kv=Kv, alpha=alpha, L=L, l_hat=l_hat), F, rtol=1e-12,
                       atol=1e-9)
    K = Kv + alpha * Kv * (1.0 - L * l**2 / (x**2 + l**2) ** 1.5)          # dF/dx
    Kq = fstdyn.qzs.stiffness(x, Kv=Kv, alpha=alpha, L=L, l_hat=l_hat)
    assert np.allclose(Kq, K, rtol=1e-12)
    with pytest.raises(InputError, match=r"^Kv = -1: allowed Kv > 0 N/m"):   # as passed, in SI
        fstdyn.qzs.force(x, Kv=-1, alpha=alpha, L=L, l_hat=l_hat)
    ev = fstdyn.qzs.evaluate("case4")
    assert ev.usable and ev.K0 == pytest.approx(Kq[3], rel=1e-12)
    assert not fstdyn.qzs.evaluate(fstdyn.Case.table4("case4").with_isolator(l_hat=0.3)).usable


# ------------------------------------------------------------------------------ the README script
def readme_script() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    scripts = [b for b in blocks if "import fstdyn" in b]
    assert scripts, "README.md has no Python example"
    return scripts[0]


def test_the_readme_script_runs(tmp_path, monkeypatch):
    """The README's example, on the reduced model (the same code; only the model is smaller)."""
    code = readme_script()
    assert "fstdyn.simulate(" in code and 'Case.table4("case4")' in code
    code = code.replace('Case.table4("case4")', 'Case.table4("case4").reduced()')
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})
