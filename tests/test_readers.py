"""One reader per TOML table: case, sweep and optimisation files read [run], [irregularity],
[integrator], [model] and [parameters] with the same functions (runtime/case/files.py), so the
same bad value gets the same one-line message whichever file it is in; wrong types anywhere
in the three formats and in model spec files are InputErrors or SpecErrors naming the key,
never a TypeError. No model is generated here: every check happens while reading."""
from __future__ import annotations

import contextlib
import copy
import io
import json
import math
from pathlib import Path

import pytest

from fstdyn.generated import spec as model_spec
from fstdyn.runtime import cli
from fstdyn.runtime.case import files as case_files
from fstdyn.runtime.commands import design as design_command
from fstdyn.runtime.errors import FileInputError, InputError
from fstdyn.runtime.optimize import files as optimize_files
from fstdyn.runtime.study import sweep as study_sweep

# A valid head of each kind of file; the table under test is appended to it.
HEADS = {"simulate": '[isolator]\nKv_kN_per_mm = 10.0\nalpha = 0.0\n',
         "sweep": 'base = "case1"\n[parameters]\nCv = [2000.0]\n',
         "optimize": 'kind = "dynamic"\n'}


def with_head(command: str, table: str) -> str:
    """A file of that kind with `table` (a top-level key comes before any table)."""
    head = HEADS[command]
    return table + head if not table.startswith("[") else head + table

# (table text, what the message must name): wrong types, out of range, unknown keys
IN_ALL = [
    ("[run]\nspeed_kmh = -5\n", "[run] speed_kmh"),
    ("[run]\nspeed_kmh = [80]\n", "[run] speed_kmh"),
    ("[run]\nduration_s = \"long\"\n", "[run] duration_s"),
    ("[run]\nduration_s = {s = 1}\n", "[run] duration_s"),
    ("[run]\nlength = 3\n", "[run] key"),
    ("run = 5\n", "[run]"),
    ("[integrator]\nrtol = -1e-4\n", "[integrator] rtol"),
    ("[integrator]\natol = [1e-9]\n", "[integrator] atol"),
    ("[integrator]\nrtol = \"tight\"\n", "[integrator] rtol"),
    ("[integrator]\ndt_out = 1e-3\n", "[integrator] dt_out"),
    ("[integrator]\nsteps = 4\n", "[integrator] key"),
    ("[model.rail]\nn_modes = \"many\"\n", "rail.n_modes"),
    ("[model.rail]\nn_modes = 1.5\n", "rail.n_modes"),
    ("[model.slab]\nisolator_positions = 5\n", "slab.isolator_positions"),
    ("[model.slab]\nisolator_positions = [0.5, \"x\"]\n", "slab.isolator_positions"),
    ("[model.slab]\nlength = {m = 6}\n", "slab.length"),
    ("[model.output]\nobserved_slab = \"middle\"\n", "output.observed_slab"),
    ("[model.rail]\nmodes = 3\n", "rail.modes"),
    ("[model.tunnel]\nlength = 3\n", "tunnel"),
    ("[model]\nrail = 5\n", "rail"),
    ("model = 5\n", "[model]"),
]
# tables a sweep file does not have ([parameters] there are the swept values)
IN_CASE_AND_OPTIMIZE = [
    ("[irregularity]\nband_m = [30, 0.1]\n", "[irregularity] band_m"),
    ("[irregularity]\nband_m = 5\n", "[irregularity] band_m"),
    ("[irregularity]\nband_m = [0.1, \"long\"]\n", "[irregularity] band_m"),
    ("[irregularity]\nband_m = [0.1, inf]\n", "[irregularity] band_m"),
    ("[irregularity]\nclass = 7\n", "[irregularity] class"),
    ("[irregularity]\nclass = \"5\"\n", "[irregularity] class"),
    ("[irregularity]\nseed = -1\n", "[irregularity] seed"),
    ("[irregularity]\nk = {a = 1}\n", "[irregularity] k"),
    ("[irregularity]\ngrade = 5\n", "[irregularity] key"),
    ("[parameters]\nCv = -1.0\n", "[parameters] Cv"),
    ("[parameters]\nCv = \"soft\"\n", "[parameters] Cv"),
    ("[parameters]\nM_c = [1.0]\n", "[parameters] M_c"),
    ("[parameters]\nfoo = 1.0\n", "[parameters] key"),
    ("[parameters]\nKv = 1e7\n", "Kv_kN_per_mm"),
]
CASES = [(t, w, fmts) for fmts, group in ((tuple(HEADS), IN_ALL),
                                          (("simulate", "optimize"), IN_CASE_AND_OPTIMIZE))
         for t, w in group]


def run_cli(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def message(command: str, path, tmp_path) -> tuple[int, str]:
    """Exit status and the one line after 'fstdyn <command>: error: '."""
    extra = {"simulate": ["--out", tmp_path / "out", "--quiet"],
             "sweep": ["--serial", "--out", tmp_path / "out", "--quiet"],
             "optimize": ["--out", tmp_path / "out"]}[command]
    rc, _, err = run_cli([command, path, *extra])
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    prefix = f"fstdyn {command}: error: "
    assert lines[0].startswith(prefix), lines[0]
    return rc, lines[0][len(prefix):]


@pytest.mark.parametrize("table, names, formats", CASES,
                         ids=[t.replace("\n", " ").strip() for t, _, _ in CASES])
def test_the_same_bad_table_gives_the_same_line_in_every_file(table, names, formats, tmp_path):
    path = tmp_path / "bad.toml"             # one path: the messages name the same file
    seen = {}
    for command in formats:
        path.write_text(with_head(command, table))
        rc, seen[command] = message(command, path, tmp_path)
        assert rc == 2, (command, seen[command])
        assert names in seen[command] and str(path) in seen[command], seen[command]
    assert len(set(seen.values())) == 1, seen
    assert not (tmp_path / "out").exists()


def test_the_python_readers_raise_the_same_error_class(tmp_path):
    """The same line is the same InputError whichever reader meets it."""
    path = tmp_path / "bad.toml"
    found = []
    readers = {"simulate": lambda p: case_files.to_config(case_files.from_file(p)),
               "sweep": study_sweep.read_sweep, "optimize": optimize_files.load}
    for command, read in readers.items():
        path.write_text(with_head(command, "[integrator]\nrtol = [1e-4]\n"))
        with pytest.raises(InputError) as exc:
            read(path)
        found.append((exc.value.parameter, exc.value.value, exc.value.allowed, exc.value.where))
    assert found[0] == ("[integrator] rtol", [1e-4], "a number > 0", f"file {str(path)!r}")
    assert found.count(found[0]) == 3


@pytest.mark.parametrize("key, value", [("Kv_kN_per_mm", -5.0), ("alpha", -0.5), ("L_mm", 0.0),
                                        ("l_hat", 1.2), ("l_hat", 0)])
def test_isolator_values_are_checked_alike_in_isolator_design_and_sweeps(key, value, tmp_path):
    """[isolator] of a case file, [design] of an optimisation file and swept isolator values
    share the isolator law's ranges: the same 'allowed' text. (Types differ on purpose:
    [design] takes a list, a table or "free" too.)"""
    v = json.dumps(value)
    iso = {"Kv_kN_per_mm": 10.0, "alpha": 0.5, "L_mm": 10.0, "l_hat": 0.6, key: value}
    texts = {
        "simulate": "[isolator]\n" + "".join(f"{k} = {json.dumps(x)}\n" for k, x in iso.items()),
        "optimize": f'kind = "static"\n[design]\nKv_kN_per_mm = [5.0, 30.0]\n{key} = {v}\n'
        if key != "Kv_kN_per_mm" else f'kind = "static"\n[design]\nalpha = [0.0, 2.0]\n{key} = {v}\n',
        "sweep": f'base = "case4"\n[parameters]\n{key} = [{v}]\n'}
    path = tmp_path / "bad.toml"
    allowed = set()
    for command, text in texts.items():
        path.write_text(text)
        rc, line = message(command, path, tmp_path)
        assert rc == 2 and key in line, line
        allowed.add(line.split(": allowed ", 1)[1])
    assert len(allowed) == 1, allowed


@pytest.mark.parametrize("command, text, names", [
    ("simulate", '[isolator]\nKv_kN_per_mm = 10.0\nalpha = 0.0\n[run]\nmargin_m = 4.0\n',
     "[run] margin_m"),
    ("sweep", 'base = "case1"\n[parameters]\nCv = [2000.0]\n[run]\nmargin_m = 4.0\n',
     "[run] margin_m"),
    ("optimize", 'kind = "dynamic"\n[irregularity]\nprofile = "p.csv"\n',
     "[irregularity] profile"),
    ("optimize", 'kind = "dynamic"\n[integrator]\natol_v = 1e-6\n', "[integrator] atol_v"),
])
def test_a_key_this_kind_of_file_cannot_use_says_where_it_belongs(command, text, names, tmp_path):
    path = tmp_path / "f.toml"
    path.write_text(text)
    rc, line = message(command, path, tmp_path)
    assert rc == 2 and names in line and "allowed only in" in line, line


# ------------------------------------------------------------------------------ every key
def toml(doc: dict) -> str:
    """A document as TOML, every table inline (values: numbers, strings, lists, tables)."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float) and not math.isfinite(v):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return "{" + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + "}"
    return "".join(f"{k} = {value(v)}\n" for k, v in doc.items())


MODEL = {"rail": {"n_modes": 130},
         "slab": {"n_slabs": 13, "length": 6.0, "n_bending": 3, "fasteners_per_slab": 10,
                  "isolator_positions": [0.5, 3.0, 5.5]},
         "train": {"n_cars": 1, "car_length": 22.8, "bogie_spacing": 15.7, "wheelbase": 2.5,
                   "n_moving_loads": 0},
         "irregularity": {"knot_spacing": 0.02},
         "output": {"observed_slab": -1, "slab_points": [0.0, 3.0]}, "contact": "hertz"}
INTEGRATOR = {"method": "zhai", "rtol": 1e-4, "atol": 1e-9, "atol_v": 1e-6, "dt": 1e-4,
              "dt_out": 5e-4}
DOCS = {
    "case": {"name": "c", "isolator": {"Kv_kN_per_mm": 15.0, "alpha": 0.8, "L_mm": 10.0,
                                       "l_hat": 0.6},
             "model": MODEL, "run": {"speed_kmh": 80.0, "duration_s": 1.75},
             "irregularity": {"class": 5, "seed": 1, "band_m": [0.1, 30.0], "k": 0.25},
             "integrator": INTEGRATOR,
             "parameters": {"Cv": 2400.0, "zeta_s": 0.02, "wheel_radius": 0.43}},
    "case_profile": {"isolator": {"Kv_kN_per_mm": 10.0, "alpha": 0.0},
                     "irregularity": {"profile": "profile.csv"}},
    "sweep": {"name": "s", "base": "case1", "baseline": "case1", "seeds": 2, "seed0": 3,
              "design": {"method": "lhs", "samples": 2, "seed": 0},
              "parameters": {"Kv_kN_per_mm": [5.0, 20.0], "alpha": {"values": [0.0, 0.5]},
                             "Cv": [1000.0, 3000.0], "speed_kmh": [60.0, 80.0],
                             "class": [4, 5]},
              "plot": {"x": "Kv_kN_per_mm", "y": "alpha", "z": "VAL_peak_dB"},
              "model": MODEL, "run": {"speed_kmh": 80.0, "duration_s": 1.75},
              "integrator": INTEGRATOR},
    "static": {"kind": "static", "name": "o", "base": "case4",
               "design": {"Kv_kN_per_mm": [5.0, 30.0],
                          "alpha": {"min": 0.0, "max": 2.0, "start": 0.8}, "L_mm": 10.0,
                          "l_hat": "free"},
               "operating_point": {"F_op_kN": 20.0, "case": "case4", "model": MODEL},
               "constraints": {"F_req_kN": 28.0, "limit_mm": 3.0, "K_min_kN_per_mm": 1.0,
                               "L_max_mm": 10.0, "grid": 61, "nse_compressed": False,
                               "op_within_limit": False},
               "compare": {"cases": ["case1", "case4"]},
               "solver": {"max_iter": 200, "tol": 1e-10, "multistart": True,
                          "ipopt": {"print_level": 0}}},
    "dynamic": {"kind": "dynamic", "name": "d", "base": "case4",
                "design": {"Kv_kN_per_mm": [5.0, 30.0], "alpha": [0.0, 2.0],
                           "l_hat": [0.3, 0.95]},
                "model": {"rail": {"n_modes": 40}, "slab": {"n_slabs": 6, "n_bending": 1},
                          "train": {"n_cars": 1}},
                "run": {"speed_kmh": 80.0, "duration_s": 0.3, "margin_m": 3.0},
                "window": {"start_s": 0.0, "end_s": 0.3},
                "irregularity": {"class": 5, "seed": 1, "band_m": [0.1, 30.0], "k": 0.25},
                "objective": {"quantity": "slab_acceleration", "bands_hz": [10.0, 12.5],
                              "point": 1},
                "constraints": {"slab_mm": 5.0, "rail_mm": 4.0, "wheel_load_reduction": 0.65,
                                "ks_rho": 1000.0, "K_min_kN_per_mm": 1.0,
                                "guard_limit_mm": 3.0, "guard_grid": 31},
                "integrator": {"rtol": 1e-8, "atol": 1e-11, "dt_out": 5e-4},
                "parameters": {"Cv": 2400.0}, "check": {"full_model": False, "method": "cvodes"},
                "compare": {"cases": ["case1"]},
                "solver": {"max_iter": 10, "tol": 1e-5, "acceptable_tol": 1e-3,
                           "ipopt": {"print_level": 0}}},
    "spec": MODEL,
    "design": {"name": "d", "case": "case4", "limit_mm": 3.0, "static_limit_mm": 2.5,
               "fit_static_limit": True, "isolator": "qzs", "starts": 5,
               "screen_on": "reduced", "verify": True},
    "design_tradeoff": {"name": "t", "case": "case4", "limits_mm": [2.0, 3.0], "starts": 2,
                        "screen_on": "case", "verify": False},
}
READ = {"case": lambda p: case_files.to_config(case_files.from_file(p), progress=False),
        "sweep": study_sweep.read_sweep, "static": optimize_files.load,
        "dynamic": optimize_files.load,
        "spec": lambda p: model_spec.validate(model_spec.load_toml(p))}    # as generate does
READ["case_profile"] = READ["case"]
READ["design"] = READ["design_tradeoff"] = design_command.read
# a number where a list or a table belongs, a string, a table where a number belongs, a
# string in a list of numbers, an empty list, a boolean
WRONG = [5, "x", {"a": 1}, [0.5, "x"], [], True]


def kind_of(v) -> str:
    """The type of a TOML value as a reader sees it (a list by the kinds of its items)."""
    if isinstance(v, list):
        return "list of " + ",".join(sorted({kind_of(x) for x in v}))
    return {bool: "bool", int: "number", float: "number", str: "str", dict: "table"}[type(v)]


def keys(d: dict, path=()):
    for k, v in d.items():
        yield path + (k,)
        if isinstance(v, dict):
            yield from keys(v, path + (k,))


def doc_file(tmp_path: Path) -> Path:
    """Where each document is written, beside the profile CSV the case documents name."""
    (tmp_path / "profile.csv").write_text("x_m,eta_mm\n" + "".join(
        f"{0.5 * i},{0.1 * (i % 3)}\n" for i in range(300)))
    return tmp_path / "f.toml"


def copy_at(kind: str, where: tuple) -> tuple[dict, dict]:
    """A deep copy of DOCS[kind] and its table at the path `where`."""
    doc = copy.deepcopy(DOCS[kind])
    table = doc
    for k in where:
        table = table[k]
    return doc, table


@pytest.mark.parametrize("kind", list(DOCS))
def test_a_wrong_type_anywhere_is_an_error_naming_the_key(kind, tmp_path):
    path = doc_file(tmp_path)
    path.write_text(toml(DOCS[kind]))
    READ[kind](path)                            # the document itself is valid
    checked = 0
    for key in keys(DOCS[kind]):
        for wrong in WRONG:
            doc, parent = copy_at(kind, key[:-1])
            if parent[key[-1]] == wrong:
                continue
            right, parent[key[-1]] = parent[key[-1]], wrong
            path.write_text(toml(doc))
            try:
                READ[kind](path)                # a TypeError or the like fails the test
            except (InputError, FileInputError, model_spec.SpecError) as exc:
                text = str(exc)
                assert "\n" not in text, (key, wrong, text)
                if kind_of(wrong) != kind_of(right):          # a wrong type: the key named
                    assert key[-1] in text, (key, wrong, text)
                    checked += 1
    assert checked >= 3 * len(list(keys(DOCS[kind]))), checked


# ------------------------------------------------------------------------------ spec files
@pytest.mark.parametrize("command", ["generate", "simulate"])
def test_a_spec_file_with_model_refuses_other_top_level_keys(command, tmp_path):
    """`fstdyn generate SPEC` and `--spec SPEC`: a key beside [model] is not ignored."""
    f = tmp_path / "spec.toml"
    f.write_text('[model.rail]\nn_modes = 130\n[isolator]\nKv_kN_per_mm = 10.0\n')
    argv = ["generate", f] if command == "generate" else \
        ["simulate", "case1", "--spec", f, "--quiet", "--out", tmp_path / "out"]
    rc, _, err = run_cli(argv)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert "top-level key 'isolator'" in lines[0] and str(f) in lines[0], lines[0]


def test_a_spec_file_without_model_reads_its_top_level():
    spec = model_spec.from_dict(model_spec.spec_tables({"rail": {"n_modes": 80}}, "here"))
    assert spec.rail.n_modes == 80
    assert model_spec.spec_tables({"model": {"rail": {}}}, "here") == {"rail": {}}


def tables(d: dict, path=()):
    """The path of every table of a document, the top level included."""
    yield path
    for k, v in d.items():
        if isinstance(v, dict):
            yield from tables(v, path + (k,))


@pytest.mark.parametrize("kind", list(DOCS))
def test_an_unknown_key_in_any_table_is_refused_naming_it(kind, tmp_path):
    """Every table, [solver.ipopt] included (Ipopt's own options, checked by name with Ipopt)."""
    path = doc_file(tmp_path)
    missed = []
    for where in tables(DOCS[kind]):
        doc, parent = copy_at(kind, where)
        parent["bogus_key"] = 1.0
        path.write_text(toml(doc))
        try:
            READ[kind](path)
            missed.append(".".join(where) or "(top level)")
        except (InputError, FileInputError, model_spec.SpecError) as exc:
            assert "bogus_key" in str(exc) and "\n" not in str(exc), (where, str(exc))
    assert missed == []


@pytest.mark.parametrize("kind, change, words", [
    ("dynamic", lambda d: d["objective"].update(bands_hz=[250.0]), ["bands_hz", "250",
                                                                    "within 1-200 Hz"]),
    ("dynamic", lambda d: d["objective"].update(bands_hz=[0.8]), ["bands_hz", "0.8"]),
    ("static", lambda d: d["operating_point"].update(
        F_op_kN="model", model={"slab": {"n_slabs": 6}, "train": {"n_cars": 1}}),
     ["[operating_point.model]", "train spans 18.2 m", "track has 36.0 m"]),
    ("static", lambda d: d["constraints"].update(limit_mm=9.8),   # L_max 10 mm, l_hat >= 0.3
     ["[constraints] limit_mm = 9.8", "<= 9.539 mm", "L sqrt(1 - l_hat^2)"]),
])
def test_optimisation_geometry_and_bands_are_checked_before_the_work(kind, change, words,
                                                                     tmp_path):
    doc = copy.deepcopy(DOCS[kind])
    change(doc)
    path = tmp_path / "o.toml"
    path.write_text(toml(doc))
    with pytest.raises(InputError) as info:
        READ[kind](path)
    for w in words:
        assert w in str(info.value), (w, str(info.value))
