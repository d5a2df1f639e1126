"""`fstdyn qzs` through the command line: bad input, output files, user groups."""
from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from fstdyn.runtime.cli import main

GOOD_FLAGS = {"--Kv": "12", "--alpha": "0.7", "--L": "10", "--l-hat": "0.6"}


def flags(**over) -> list[str]:
    d = dict(GOOD_FLAGS)
    for k, v in over.items():
        key = "--" + k.replace("_", "-")
        if v is None:
            d.pop(key, None)
        else:
            d[key] = v
    return [t for kv in d.items() for t in kv]


def run_cli(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc, err, *needles):
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])


# Each bad flag value: (flag overrides, words the message must contain: parameter, value, range)
BAD_FLAGS = [
    ({"l_hat": "1.2"}, ["--l-hat", "1.2", "0 < --l-hat < 1"]),
    ({"l_hat": "1"}, ["--l-hat", "= 1", "< 1"]),
    ({"l_hat": "0"}, ["--l-hat", "= 0", "0 <"]),
    ({"l_hat": "-0.5"}, ["--l-hat", "-0.5", "0 < --l-hat < 1"]),
    ({"Kv": "0"}, ["--Kv", "= 0", "> 0 kN/mm"]),
    ({"Kv": "-5"}, ["--Kv", "-5", "> 0 kN/mm"]),
    ({"L": "0"}, ["--L", "= 0", "> 0 mm"]),
    ({"L": "-10"}, ["--L", "-10", "> 0 mm"]),
    ({"alpha": "-0.1"}, ["--alpha", "-0.1", ">= 0"]),
    ({"Kv": "nan"}, ["--Kv", "nan", "finite"]),
    ({"alpha": None}, ["--alpha", "(missing)", "required"]),
    ({"L": None}, ["--L", "(missing)", "required"]),
    ({"l_hat": None}, ["--l-hat", "(missing)", "required"]),
    ({"Kv": "1e7"}, ["--Kv", "1e+07", "<= 1000 kN/mm", "N/m"]),      # plausible, as in a case file
    ({"L": "0.01"}, ["--L", "0.01", "0.1 mm <="]),
]


@pytest.mark.parametrize("over, needles", BAD_FLAGS)
def test_bad_flag_group(over, needles, capsys, tmp_path):
    rc, out, err = run_cli(["qzs", *flags(**over), "--no-plots", "--out", str(tmp_path / "o")],
                           capsys)
    assert_one_line_error(rc, err, *needles)
    assert not (tmp_path / "o").exists()          # nothing written on bad input


@pytest.mark.parametrize("option, value, needles", [
    ("--limit", "0", ["--limit", "= 0", "> 0 mm"]),
    ("--limit", "-3", ["--limit", "-3", "> 0 mm"]),
    ("--limit", "inf", ["--limit", "inf", "> 0 mm"]),
    ("--mass", "0", ["--mass", "= 0", "> 0 kg"]),
    ("--mass", "-2400", ["--mass", "-2400", "> 0 kg"]),
    ("--limit", "abc", ["--limit", "'abc'"]),         # not a number (argparse, still one line)
])
def test_bad_limit_and_mass(option, value, needles, capsys, tmp_path):
    rc, out, err = run_cli(["qzs", "T1-1", option, value, "--no-plots", "--out", str(tmp_path)],
                           capsys)
    assert_one_line_error(rc, err, *needles)


def test_unknown_group(capsys, tmp_path):
    rc, out, err = run_cli(["qzs", "T1-1", "T1-11", "--no-plots", "--out", str(tmp_path)], capsys)
    assert_one_line_error(rc, err, "group", "'T1-11'", "T1-10", "case5")


def write(tmp_path, text, name="g.toml") -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


GOOD_TOML = """
[groups.mine]
Kv_kN_per_mm = 12.0
alpha = 0.7
L_mm = 10.0
l_hat = 0.6
source = "a test design"
aliases = ["m1"]

[groups.steel8]
Kv_kN_per_mm = 8.0
alpha = 0.0
"""

BAD_TOML = [
    ("[groups.a]\nKv_kN_per_mm = 10\nalpha = = 0.5\n", ["malformed TOML", "line 3"]),
    ("[groups.a\n", ["malformed TOML"]),
    ("[groups.a]\nalpha = 0.5\nL_mm = 10\nl_hat = 0.6\n", ["Kv_kN_per_mm", "(missing)", "required"]),
    ("[groups.a]\nKv_kN_per_mm = 10\nL_mm = 10\nl_hat = 0.6\n", ["alpha", "(missing)"]),
    ("[groups.a]\nKv_kN_per_mm = 10\nalpha = 0.5\nL_mm = 10\n", ["l_hat", "(missing)", "group 'a'"]),
    ("[groups.a]\nKv_kN_per_mm = 10\nalpha = 0.5\nl_hat = 0.6\n", ["L_mm", "(missing)"]),
    ("[groups.a]\nKv_kN_per_mm = 10\nalpha = 0.5\nL_mm = 10\nl_hat = 1.0\n",
     ["l_hat = 1", "0 < l_hat < 1", "group 'a'"]),
    ("[groups.a]\nKv_kN_per_mm = -10\nalpha = 0.5\nL_mm = 10\nl_hat = 0.6\n",
     ["Kv_kN_per_mm = -10", "> 0 kN/mm"]),
    ("[groups.a]\nKv_kN_per_mm = 10\nalpha = 0.5\nL_mm = 0\nl_hat = 0.6\n", ["L_mm = 0", "> 0 mm"]),
    ("[groups.a]\nKv_kN_per_mm = 10\nalpha = -1\nL_mm = 10\nl_hat = 0.6\n", ["alpha = -1", ">= 0"]),
    ("[groups.a]\nKv_kN_per_mm = '10'\nalpha = 0.5\nL_mm = 10\nl_hat = 0.6\n",
     ["Kv_kN_per_mm = '10'", "a number"]),
    ("[groups.a]\nKv = 10\nalpha = 0.5\nL_mm = 10\nl_hat = 0.6\n", ["field = 'Kv'", "Kv_kN_per_mm"]),
    ("[groups.T1-1]\nKv_kN_per_mm = 10\nalpha = 0.0\n", ["group name", "'T1-1'", "already"]),
    ("title = 'x'\n", ["top-level key", "'title'"]),
    ("[other]\n", ["top-level key", "'other'"]),
]


@pytest.mark.parametrize("text, needles", BAD_TOML)
def test_bad_groups_file(text, needles, capsys, tmp_path):
    path = write(tmp_path, text)
    rc, out, err = run_cli(["qzs", "--groups-file", path, "--no-plots", "--out",
                            str(tmp_path / "o")], capsys)
    assert_one_line_error(rc, err, *needles)
    assert not (tmp_path / "o").exists()


def test_missing_groups_file(capsys, tmp_path):
    rc, out, err = run_cli(["qzs", "--groups-file", str(tmp_path / "nope.toml"), "--no-plots"],
                           capsys)
    assert_one_line_error(rc, err, "nope.toml", "cannot be read")


def test_console_script_exit_status_and_no_traceback(tmp_path):
    exe = Path(sys.executable).with_name("fstdyn")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "fstdyn.runtime.cli"]
    res = subprocess.run([*cmd, "qzs", "--Kv", "10", "--alpha", "0.5", "--L", "10", "--l-hat",
                          "1.5", "--no-plots", "--out", str(tmp_path)],
                         capture_output=True, text=True)
    assert res.returncode == 2
    assert res.stderr.strip() == ("fstdyn qzs: error: --l-hat = 1.5 (command-line flags): "
                                  "allowed 0 < --l-hat < 1 (open interval)")


@pytest.mark.slow
def test_default_run_writes_table_csv_markdown_and_figures(capsys, tmp_path):
    rc, out, err = run_cli(["qzs", "--out", str(tmp_path)], capsys)
    assert rc == 0, err
    out_dir = tmp_path / "qzs" / "latest"
    for stem in ("fig02_table1_cases1-3", "fig03_table1_cases3-5", "fig04_table1_cases5-10",
                 "fig06_table4_cases1-5"):
        png, pdf = out_dir / f"{stem}.png", out_dir / f"{stem}.pdf"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
        assert pdf.read_bytes()[:5] == b"%PDF-"
    assert not (out_dir / "qzs_selected_groups.png").exists()
    with open(out_dir / "qzs_groups.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["group"] for r in rows] == [*(f"T1-{i}" for i in range(1, 11)),
                                          *(f"case{i}" for i in range(1, 6))]
    by = {r["group"]: r for r in rows}
    assert {"Kv [kN/mm]", "K(0) [kN/mm]", "F(+limit) [kN]", "f_min [Hz]", "L [mm]"} <= set(rows[0])
    assert by["T1-4"]["status"] == "UNUSABLE" and by["T1-4"]["f_min [Hz]"] == ""
    assert by["T1-4"]["stable rests [mm]"].split() == ["-1.4530", "+1.4530"]
    assert float(by["T1-3"]["K_max [kN/mm]"]) == pytest.approx(8.6949, abs=1e-4)
    assert by["case1"]["L [mm]"] == "" and by["case1"]["status"] == "usable"
    md = (out_dir / "qzs_groups.md").read_text()
    usable_part, unusable_part = md.split("## UNUSABLE groups")
    assert "| T1-4 |" not in usable_part and "| T1-4 |" in unusable_part
    assert "[kN/mm]" in md and "[Hz]" in md
    # terminal: the table, and T1-4 only under UNUSABLE
    table, rest = out.split("UNUSABLE")
    assert "T1-10" in table and "case5" in table and "T1-4 " not in table
    assert "T1-4: negative stiffness" in rest and "±1.45 mm" in rest


def test_user_groups_file_flags_and_aliases(capsys, tmp_path):
    path = write(tmp_path, GOOD_TOML)
    rc, out, err = run_cli(["qzs", "m1", "steel8", "T4-4", "--groups-file", path,
                            *flags(), "--name", "flagged",
                            "--limit", "2.5", "--mass", "3000", "--out", str(tmp_path / "o")],
                           capsys)
    assert rc == 0, err
    out_dir = tmp_path / "o" / "qzs" / "latest"
    with open(out_dir / "qzs_groups.csv", newline="") as fh:
        rows = {r["group"]: r for r in csv.DictReader(fh)}
    assert list(rows) == ["mine", "steel8", "case4", "flagged"]
    assert rows["mine"]["source"] == "a test design" and rows["mine"]["limit [mm]"] == "2.5"
    assert rows["flagged"]["Kv [kN/mm]"] == "12" and rows["mine"]["mass [kg]"] == "3000"
    assert float(rows["steel8"]["K_max [kN/mm]"]) == pytest.approx(8.0, rel=1e-12)
    assert (out_dir / "qzs_selected_groups.png").exists()


def test_groups_file_alone_evaluates_its_groups(capsys, tmp_path):
    path = write(tmp_path, GOOD_TOML)
    rc, out, err = run_cli(["qzs", "--groups-file", path, "--no-plots", "--out",
                            str(tmp_path)], capsys)
    assert rc == 0, err
    assert "mine" in out and "steel8" in out and "T1-1 " not in out
    assert not list(tmp_path.rglob("*.png"))


def test_two_selections_are_two_folders_never_mixed(capsys, tmp_path):
    folders = []
    for argv in (["table1"], ["table4"], ["table4", "--limit", "2.5"]):
        assert run_cli(["qzs", *argv, "--no-plots", "--out", str(tmp_path)], capsys)[0] == 0
        folders.append((tmp_path / "qzs" / "latest").resolve())
    assert len(set(folders)) == 3
    with open(folders[1] / "qzs_groups.csv", newline="") as fh:
        assert [r["group"] for r in csv.DictReader(fh)] == [f"case{i}" for i in range(1, 6)]
    assert (folders[1] / "provenance.json").is_file()


def test_sets_and_help(capsys, tmp_path):
    rc, out, err = run_cli(["qzs", "table4", "--no-plots", "--out", str(tmp_path)], capsys)
    assert rc == 0 and "case5" in out and "T1-1 " not in out
    with pytest.raises(SystemExit) as exc:
        main(["qzs", "--help"])
    assert exc.value.code == 0
    assert "--groups-file" in capsys.readouterr().out
    assert main([]) == 2
