"""`fstdyn simulate` and `fstdyn compare` end to end on the reduced model (1 car, 13 slabs,
130 rail modes, 1.75 s, Zhai's method): files and their contents, reuse and --force,
determinism, the comparison against recomputed band levels, and bad input."""
from __future__ import annotations

import contextlib
import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

from fstdyn.runtime.case import config as case_config
from fstdyn.runtime.case import files as case_files
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.cli import main

SPEC = "[model.rail]\nn_modes = 130\n[model.slab]\nn_slabs = 13\n[model.train]\nn_cars = 1\n"
FIGS = ("fig07_irregularity", "fig08_displacement", "fig09_wheel_rail",
        "fig10_slab_acceleration", "fig11_supporting_force")
#: case1 and case4 are in the paper's Figs. 12-14 (cases 1, 3, 4)
COMPARE_FIGS = ("fig07_irregularity", "fig12_displacement", "fig09_wheel_rail",
                "fig13_slab_acceleration", "fig14_supporting_force")


def run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("simulate")
    (d / "reduced.toml").write_text(SPEC)
    return d


def opts(work, out=None, *extra):
    return ["--spec", work / "reduced.toml", "--duration", "1.75", "--method", "zhai",
            "--out", out or work / "res", "--quiet", *extra]


@pytest.fixture(scope="module")
def simulated(work):
    rc, out, err = run(["simulate", "case1", *opts(work)])
    assert rc == 0, err
    return work / "res" / "case1" / "latest", out


def read_bands(path: Path) -> dict[float, float]:
    with open(path) as f:
        return {float(r["band_hz"]): float(r["VAL_dB"]) for r in csv.DictReader(f)}


def test_simulate_writes_results(simulated):
    folder, out = simulated
    s = json.loads((folder / "summary.json").read_text())
    assert s["complete"] and s["case"] == "case1" and s["integrator"]["method"] == "zhai"
    for key, unit in case_config.UNITS.items():
        assert key in s and s["units"][key] == unit
    assert s["static_wheel_load_kN"] == pytest.approx(78.38, abs=0.01)
    assert 1.0 < s["max_rail_mid_mm"] <= s["max_rail_slab_mm"] < 10.0
    assert 1.0 < s["max_slab_mid_mm"] <= s["max_slab_slab_mm"] < 10.0
    assert 0.0 < s["wheel_load_reduction"] < 1.0
    assert s["min_wheel_force_kN"] < 78.38 < s["max_wheel_force_kN"]
    assert 5.0 <= s["resonance_band_hz"] <= 20.0
    assert [c["quantity"] for c in s["safety"]] == ["max slab displacement",
                                                     "max rail displacement",
                                                     "wheel-load reduction ratio"]
    assert [c["limit"] for c in s["safety"]] == [3.0, 4.0, 0.65]
    assert s["safety"][0]["ok"] == (s["max_slab_slab_mm"] <= 3.0)
    assert s["irregularity"]["seed"] == 1981 and s["key"] == s["key"].lower()
    with np.load(folder / "timeseries.npz") as z:
        units, meta = json.loads(str(z["units"])), json.loads(str(z["meta"]))
        n = len(z["t"])
        assert z["Z_r"].shape == z["Z_s"].shape == z["A_s"].shape == (n, 13)
        assert z["P_w"].shape == z["x_w"].shape == (n, 4) and z["F_iso"].shape == (n, 5)
        assert units["Z_r"] == "m" and units["A_s"] == "m/s^2" and units["P_w"] == "N"
        assert units["t"] == "s" and units["irr_eta"] == "m"
        assert np.allclose(np.diff(z["t"]), 5e-4)
        assert meta["slab_points_m"][meta["mid_index"]] == 3.0
        w = meta["window"]
        assert 0 <= w["start"] < w["stop"] <= n
        assert np.max(np.abs(z["Z_r"][w["start"]:w["stop"], meta["mid_index"]])) * 1e3 == \
            pytest.approx(s["max_rail_mid_mm"])
    with open(folder / "bands.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 24 and rows[0]["band_hz"] == "1" and rows[-1]["band_hz"] == "200"
    assert "isolator_force_rms_N" in rows[0]
    with open(folder / "summary.csv") as f:
        summ = {r["quantity"]: r for r in csv.DictReader(f)}
    assert summ["max_slab_slab_mm"]["unit"] == "mm" and summ["max_slab_slab_mm"]["limit"] == "3"
    with open(folder / "maxima.csv") as f:
        assert len(list(csv.DictReader(f))) == 13
    for fig in FIGS:
        assert (folder / f"{fig}.png").stat().st_size > 0 and (folder / f"{fig}.pdf").is_file()
    assert "static wheel load P0" in out and "78.38" in out and "paper §4" in out
    assert ("EXCEEDED" in out) == (not all(c["ok"] for c in s["safety"]))


def test_reduced_flag_is_the_api_reduced_case(simulated, work):
    """--reduced is the same configuration as --spec reduced.toml --duration 1.75, and as
    Case.reduced() in the Python API: the same key, so the saved result is reused."""
    import fstdyn
    rc, out, err = run(["simulate", "case1", "--reduced", "--method", "zhai", "--out",
                        work / "res", "--quiet"])
    key = simulated[0].resolve().name
    assert rc == 0 and f"case1/{key}" in out, (out, err)
    assert fstdyn.Case.table4("case1").reduced().with_integrator(method="zhai").key == key


def test_compare_from_the_command_line_simulates_the_cases_side_by_side(work, tmp_path):
    """The command's stage-line log reaches forked processes, so `compare` runs one case per
    core (with one core, in turn)."""
    import os
    rc, out, err = run(["compare", "case1", "case4", "--reduced", "--method", "zhai",
                        "--no-plots", "--out", tmp_path])
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    lines = [ln for ln in err.splitlines() if ": simulating (" in ln]
    assert rc == 0 and len(lines) == 2, err
    assert all(("2 cases side by side" in ln) == (cores >= 2) for ln in lines), lines


def test_reuse_force_and_same_seed_identical(simulated, work):
    folder, _ = simulated
    mtime = (folder / "summary.json").stat().st_mtime_ns
    with np.load(folder / "timeseries.npz") as z:
        before = {k: z[k] for k in ("t", "Z_r", "Z_s", "A_s", "P_w", "F_iso")}
    rc, out, err = run(["simulate", "case1", *opts(work)])
    assert rc == 0 and "reusing the saved result" in out
    assert (folder / "summary.json").stat().st_mtime_ns == mtime
    rc, out, err = run(["simulate", "case1", *opts(work), "--force", "--no-plots"])
    assert rc == 0 and "reusing" not in out
    assert (folder / "summary.json").stat().st_mtime_ns == mtime    # a key's folder: written once
    rc, out, err = run(["simulate", "case1", *opts(work), "--force", "--no-plots",
                        "--out", work / "again"])
    assert rc == 0 and "reusing" not in out
    with np.load(work / "again" / "case1" / "latest" / "timeseries.npz") as z:
        for k, v in before.items():
            assert np.array_equal(z[k], v), k           # same seed: bit-identical
    rc, out, err = run(["simulate", "case1", *opts(work), "--seed", "7", "--no-plots",
                        "--out", work / "seed7"])
    assert rc == 0
    s7 = json.loads((work / "seed7" / "case1" / "latest" / "summary.json").read_text())
    s0 = json.loads((folder / "summary.json").read_text())
    assert s7["irregularity"]["seed"] == 7 and s7["key"] != s0["key"]
    assert s7["max_wheel_force_kN"] != s0["max_wheel_force_kN"]


def test_another_seed_into_the_same_out_keeps_both_results(work, tmp_path):
    """Results are key-tagged: a second configuration never replaces the first one's folder."""
    out = tmp_path / "res"
    rc, _, err = run(["simulate", "case1", *opts(work, out, "--no-plots")])
    assert rc == 0, err
    first = (out / "case1" / "latest").resolve()
    s0 = json.loads((first / "summary.json").read_text())
    rc, _, err = run(["simulate", "case1", *opts(work, out, "--no-plots", "--seed", "7")])
    assert rc == 0, err
    second = (out / "case1" / "latest").resolve()
    assert second != first and second.name == json.loads((second / "summary.json").read_text())["key"]
    assert json.loads((first / "summary.json").read_text()) == s0     # untouched
    assert sorted(p.name for p in (out / "case1").iterdir() if not p.is_symlink()) == \
        sorted([first.name, second.name])
    with np.load(second / "timeseries.npz") as z:
        assert str(z["key"]) == second.name
    with open(second / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows and all(r["key"] == second.name for r in rows)


@pytest.mark.slow
def test_compare_table_figures_and_band_changes(simulated, work):
    rc, out, err = run(["compare", "case1", "case4", *opts(work)])
    assert rc == 0, err
    assert "case1: reusing" in out and "ΔVAL" in out
    folder = work / "res" / "compare_case1_case4" / "latest"
    for name in ("comparison.csv", "comparison.md", "comparison.json", "comparison.txt"):
        assert (folder / name).stat().st_size > 0
    for fig in (*COMPARE_FIGS, "band_changes_val", "band_changes_force"):
        assert (folder / f"{fig}.png").is_file() and (folder / f"{fig}.pdf").is_file()
    comp = json.loads((folder / "comparison.json").read_text())
    assert comp["baseline"] == "case1" and comp["cases"] == ["case1", "case4"]
    b1 = read_bands(work / "res" / "case1" / "latest" / "bands.csv")
    b4 = read_bands(work / "res" / "case4" / "latest" / "bands.csv")
    val = comp["band_changes"]["case4"]["val"]
    for rec in val["same_band"]:
        assert rec["change"] == pytest.approx(b4[rec["band_hz"]] - b1[rec["band_hz"]], abs=1e-8)
    assert [r["band_hz"] for r in val["same_band"]] == [8.0, 10.0, 12.5]
    inside = [f for f in b1 if 5.0 <= f <= 20.0]
    p1, p4 = max(inside, key=b1.get), max(inside, key=b4.get)
    pk = val["peak_band"]
    assert (pk["ref_band_hz"], pk["case_band_hz"]) == (p1, p4)
    assert pk["change"] == pytest.approx(b4[p4] - b1[p1], abs=1e-8)
    s1 = json.loads((work / "res" / "case1" / "latest" / "summary.json").read_text())
    s4 = json.loads((work / "res" / "case4" / "latest" / "summary.json").read_text())
    assert s1["irregularity"] == s4["irregularity"]                      # same seed
    with open(folder / "comparison.csv") as f:
        rows = list(csv.DictReader(f))
    rail = {r["case"]: r for r in rows if r["quantity"] == "max rail displacement, mid-point"}
    # a one-car, 1.75 s run is not the paper's: no paper column (test_paper_values_only_...)
    assert rail["case1"]["paper"] == "" and rail["case4"]["paper"] == ""
    assert float(rail["case4"]["computed"]) == pytest.approx(s4["max_rail_mid_mm"])
    peak = next(r for r in rows if r["case"] == "case4"
                and r["quantity"] == "ΔVAL, peak band vs peak band (5–20 Hz)")
    assert peak["paper"] == "" and float(peak["computed"]) == pytest.approx(pk["change"])
    assert "| quantity |" in (folder / "comparison.md").read_text()


def test_snap_through_design_is_one_line_exit_1(work, tmp_path):
    rc, out, err = run(["simulate", "T1-4", *opts(work, tmp_path)])
    assert rc == 1 and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "snap-through" in lines[0] and "T1-4" in lines[0], err


def test_a_divergence_at_the_own_step_names_the_whole_models_stable_step(tmp_path):
    """A very light slab (rho_s 10 kg/m^3) is stiffer than the rail modes
    and wheels that set the own step: the failure gives the whole model's stable step."""
    f = tmp_path / "light.toml"
    f.write_text('[isolator]\nKv_kN_per_mm = 12.0\nalpha = 0\n[model.rail]\nn_modes = 130\n'
                 '[model.slab]\nn_slabs = 13\n[model.train]\nn_cars = 1\n[run]\n'
                 'duration_s = 1.75\n[parameters]\nrho_s = 10.0\n')
    rc, _, err = run(["simulate", f, "--out", tmp_path, "--no-plots"])
    assert rc == 1 and "Traceback" not in err
    assert "the model's own step is above the stable step" in err and "another part is stiffer" in err
    assert "light: incomplete (the integration failed); results in" in err


def test_integration_failure_is_kept_and_reported(work, tmp_path):
    rc, out, err = run(["simulate", "case1", *opts(work, tmp_path), "--dt", "5e-4", "--no-plots"])
    assert rc == 1 and "Traceback" not in err
    assert "incomplete" in err and "is above the stable step" in err  # why, with the limit
    (failed,) = (tmp_path / "case1").iterdir()           # beside the key's folder, not in it
    s = json.loads((failed / "summary.json").read_text())
    assert failed.name == s["key"] + ".failed" and f"{failed}" in out
    assert s["complete"] is False and "set dt to 0.0001 s" in s["integrator"]["failure"]
    assert "nothing to evaluate" in out and "nan" not in out
    assert (failed / "timeseries.npz").is_file()


def test_case_file(tmp_path):
    (tmp_path / "p.csv").write_text("x_m,eta_mm\n0,0\n100,0.1\n200,0\n300,-0.1\n")
    f = tmp_path / "soft.toml"
    f.write_text('name = "soft one"\n[isolator]\nKv_kN_per_mm = 12.0\nalpha = 0.7\nL_mm = 10\n'
                 'l_hat = 0.6\n[run]\nspeed_kmh = 72\n[irregularity]\nprofile = "p.csv"\n'
                 '[integrator]\nmethod = "zhai"\n[parameters]\nCv = 3000.0\nwheel_radius = 0.43\n'
                 + "[model.train]\nn_cars = 1\n")
    s = case_files.resolve(str(f))
    cfg, _ = case_files.to_config(s, progress=False)
    assert cfg.case == "soft_one" and cfg.isolator == pytest.approx(
        {"Kv": 12e6, "alpha": 0.7, "L": 0.01, "l_hat": 0.6})
    assert cfg.run.speed == pytest.approx(20.0) and cfg.integrator.method == "zhai"
    assert cfg.profile_csv == str(tmp_path / "p.csv") and cfg.spec.train.n_cars == 1
    assert cfg.overrides == {"Cv": 3000.0, "wheel_radius": 0.43}
    assert case_run.parameter_values(cfg)["contact"] != case_run.parameter_values(
        case_config.CaseConfig())["contact"]


def bad_files(d: Path) -> dict[str, Path]:
    files = {"malformed": "[isolator\nKv_kN_per_mm = 1\n",
             "no_isolator": "[run]\nspeed_kmh = 80\n",
             "l_hat": "[isolator]\nKv_kN_per_mm = 10\nalpha = 0.5\nL_mm = 10\nl_hat = 1.2\n",
             "unknown": "[isolator]\nKv_kN_per_mm = 10\nalpha = 0\n[irregularity]\ngrade = 5\n",
             "param": "[isolator]\nKv_kN_per_mm = 10\nalpha = 0\n[parameters]\nKv = 1e7\n",
             "badspec": "[model.rail]\nn_modes = 0\n",
             "kv_in_n_per_m": "[isolator]\nKv_kN_per_mm = 1e7\nalpha = 0\n",
             "l_in_m": "[isolator]\nKv_kN_per_mm = 10\nalpha = 0.5\nL_mm = 0.01\nl_hat = 0.6\n"}
    out = {}
    for k, text in files.items():
        out[k] = d / f"{k}.toml"
        out[k].write_text(text)
    (d / "short.csv").write_text("x_m,eta_mm\n0,0\n1,0.5\n")
    (d / "feet.csv").write_text("x_ft,eta_mm\n0,0\n1,0.5\n2,0\n3,0.1\n")
    (d / "far.csv").write_text("x_m,eta_mm\n0,0\n1,0.5\n2,0\n3,0.1\n")
    return out


BAD = [
    (["simulate", "case9"], ["CASE", "case9", "case1"]),
    (["simulate", "{malformed}"], ["malformed TOML"]),
    (["simulate", "{no_isolator}"], ["[isolator]", "(missing)"]),
    (["simulate", "{l_hat}"], ["l_hat", "1.2", "< 1"]),
    (["simulate", "{unknown}"], ["grade", "class, seed"]),
    (["simulate", "{param}"], ["Kv", "[isolator] Kv_kN_per_mm"]),
    (["simulate", "missing.toml"], ["missing.toml", "no such case file"]),
    (["simulate", "case1", "--duration", "0"], ["--duration", "= 0", "> 0 s"]),
    (["simulate", "case1", "--duration", "-2"], ["--duration", "-2"]),
    (["simulate", "case1", "--speed", "0"], ["--speed", "> 0 km/h"]),
    (["simulate", "case1", "--rtol", "0"], ["--rtol", "> 0"]),
    (["simulate", "case1", "--atol=-1e-9"], ["--atol", "-1e-09", "> 0"]),
    (["simulate", "case1", "--dt-out", "1e-3"], ["dt_out", "2 kHz"]),
    (["simulate", "case1", "--method", "rk4"], ["--method", "'rk4'", "cvodes, idas, zhai"]),
    (["simulate", "case1", "--class", "7"], ["--class", "7", "1, 2, 3, 4, 5, 6"]),
    (["simulate", "case1", "--seed", "-1"], ["--seed", "-1", ">= 0"]),
    (["simulate", "case1", "--duration", "3"], ["wheels leave the modelled rail"]),
    (["simulate", "case1", "--spec", "{badspec}"], ["rail.n_modes = 0"]),
    (["simulate", "case1", "--duration", "1.0"], ["duration", "last wheel"]),
    (["simulate", "case1", "--profile", "{short.csv}"], ["short.csv", "only 2 data points"]),
    (["simulate", "case1", "--profile", "nope.csv"], ["nope.csv", "cannot read"]),
    (["simulate", "case1", "--rtol", "abc"], ["--rtol", "'abc'"]),
    (["simulate", "case1", "--speed", "1000"], ["--speed", "1000", "<= 600 km/h", "575 km/h"]),
    (["simulate", "{kv_in_n_per_m}"], ["Kv_kN_per_mm", "1e+07", "<= 1000 kN/mm", "N/m"]),
    (["simulate", "{l_in_m}"], ["L_mm", "0.01", "0.1 mm <=", "in m where mm"]),
    (["simulate", "case1", "--profile", "{feet.csv}"], ["feet.csv", "'ft'", "metric"]),
    (["simulate", "case1", "--profile", "{far.csv}"], ["far.csv", "wheels' path", "covers 0.0-3.0 m",
                                                        "no irregularity"]),
    (["compare", "case1"], ["at least two"]),
    (["compare", "case1", "case4", "--baseline", "nothing"], ["nothing"]),
]


@pytest.mark.parametrize("argv, needles", BAD, ids=[" ".join(a[1:]) for a, _ in BAD])
def test_bad_input_one_line_exit_2(argv, needles, work, tmp_path):
    files = bad_files(tmp_path)
    args = []
    for a in argv:
        if a.startswith("{") and a.endswith("}"):
            key = a[1:-1]
            a = str(files[key]) if key in files else str(tmp_path / key)
        args.append(a)
    base = opts(work, tmp_path / "out")
    # flags given in the test come after the defaults, so they win
    rc, out, err = run([*args[:2], *base, *args[2:]] if args[0] == "simulate"
                       else [*args, *base])
    assert rc == 2, (rc, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    assert not (tmp_path / "out").exists()


def test_paper_values_only_beside_the_papers_run_and_its_mid_point():
    """The paper's Section 4 values stand beside a shipped case on the paper's run (four cars,
    80 km/h, the whole default duration, class 5), never beside a reduced or shorter run, and
    only on the mid-point rows the paper reports."""
    from types import SimpleNamespace

    from fstdyn.runtime.report import case as report
    iso = {"Kv": 15e6, "alpha": 0.8, "L": 0.01, "l_hat": 0.6}
    cfg = {"case": "case4", "isolator_values": iso, "spec": {"train": {"n_cars": 4}},
           "run": {"speed": 80 / 3.6, "duration": 6.5}, "track_class": 5, "profile_csv": None}
    assert report.paper_case(SimpleNamespace(config=cfg))["max_rail_mm"] == 3.8
    for change in ({"spec": {"train": {"n_cars": 1}}}, {"run": {"speed": 80 / 3.6, "duration": 1.75}},
                   {"track_class": 6}, {"profile_csv": "measured.csv"},
                   {"isolator_values": {**iso, "Kv": 18e6}}):
        assert report.paper_case(SimpleNamespace(config={**cfg, **change})) is None, change
    summary = {"max_rail_mid_mm": 3.7, "max_rail_slab_mm": 4.9, "max_slab_mid_mm": 3.1,
               "max_slab_slab_mm": 4.8}
    rows = report.case_rows(SimpleNamespace(config=cfg, summary=summary, meta={}))
    paper = {r[0]: r[3] for r in rows}
    assert paper["max rail displacement, mid-point"] == "3.8"
    assert paper["max rail displacement, observed slab"] == ""


def test_reduced_says_what_it_replaces_in_the_file():
    """--reduced puts the reduced model and run over the file's: a note names each value of
    the file it replaces (a file without them gets none)."""
    import argparse
    s = case_files.Settings(name="m", model={"rail": {"n_modes": 200}}, duration_s=2.5)
    out = case_files.apply_flags(s, argparse.Namespace(reduced=True))
    (note,) = out.notes
    assert "[model.rail] n_modes = 200" in note and "[run] duration_s = 2.5" in note
    assert out.model["rail"]["n_modes"] == case_files.REDUCED["n_modes"]
    plain = case_files.apply_flags(case_files.Settings(name="m"), argparse.Namespace(reduced=True))
    assert plain.notes == ()


def test_a_track_class_written_as_a_float_is_told_so():
    from fstdyn.runtime.errors import InputError
    with pytest.raises(InputError, match=r"written as an integer \(5, not 5.0\)"):
        case_files.track_class("[irregularity] class", 5.0)
    assert case_files.track_class("[irregularity] class", 5) == 5


def test_method_names_in_any_case_and_the_baseline_named_as_given(tmp_path):
    assert case_files.method("--method", "IDAS") == "idas"
    assert case_files.method("[integrator] method", "Zhai") == "zhai"
    rc, _, err = run(["compare", "case1", "case4", "--reduced", "--baseline", "case9",
                      "--out", tmp_path])
    assert rc == 2 and "--baseline = 'case9': allowed a Table 4 case" in err
