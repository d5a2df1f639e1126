"""Run every bad input of the test suite's command-line tables through a real `fstdyn`
process and check that none writes a traceback: each must end with exit status 2 (bad
input) or 1 (a run that cannot be done), and one `fstdyn ...: error:` line on stderr
(notes aside).

    python tests/traceback_check.py [WORKDIR]

The inputs: test_simulate_cli.BAD (simulate and compare), and those of the classes of
failure of test_reliability.py (results folders, saved results, studies, the store). Prints
one line per input that fails the check and a count; exit status 0 when none does.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import test_simulate_cli  # noqa: E402  (the suite's table of bad simulate/compare inputs)

REDUCED = ["--spec", "{reduced}", "--duration", "1.75", "--method", "zhai", "--quiet",
           "--no-plots"]

#: Bad inputs of the failure classes (argv; "{x}" is a file or folder made below).
MORE = [
    ["simulate", "case1", *REDUCED, "--out", "{a_file}"],
    ["simulate", "case1", *REDUCED, "--out", "{case_is_a_file}"],
    ["ensemble", "case1", "--seeds", "2", *REDUCED, "--out", "{a_file}"],
    ["ensemble", "case1", "--seeds", "2", *REDUCED, "--scheduler", "foo"],
    ["ensemble", "case1", "--seeds", "2", *REDUCED, "--scheduler", "tcp://h:99999"],
    ["ensemble", "case1", "--seeds", "0", *REDUCED],
    ["ensemble", "case1", "--seeds", "2", "--workers", "0", *REDUCED],
    ["sweep", "{missing}"],
    ["generate", "{missing}"],
    ["generate", "{bad_spec_key}"],
    ["optimize", "{missing}"],
    ["optimize", str(HERE.parent / "runtime" / "data" / "optimize_static_light.toml"),
     "--out", "{a_file}"],
]


def make_files(d: Path) -> dict[str, Path]:
    files = test_simulate_cli.bad_files(d)
    (d / "reduced.toml").write_text(test_simulate_cli.SPEC)
    (d / "a_file").write_text("x")
    (d / "case_is_a_file").mkdir(exist_ok=True)
    (d / "case_is_a_file" / "case1").write_text("x")
    (d / "bad_spec_key.toml").write_text("title = 'x'\n[model.rail]\nn_modes = 130\n")
    return {**files, "reduced": d / "reduced.toml", "a_file": d / "a_file",
            "case_is_a_file": d / "case_is_a_file", "missing": d / "missing.toml",
            "bad_spec_key": d / "bad_spec_key.toml", "short.csv": d / "short.csv"}


def fill(argv: list[str], files: dict[str, Path], d: Path) -> list[str]:
    out = []
    for a in argv:
        if a.startswith("{") and a.endswith("}"):
            key = a[1:-1]
            a = str(files.get(key, d / key))
        out.append(a)
    return out


def inputs(d: Path) -> list[list[str]]:
    files = make_files(d)
    base = ["--out", str(d / "out"), *fill(REDUCED, files, d)]
    out = []
    for argv, _ in test_simulate_cli.BAD:
        args = fill(argv, files, d)
        out.append([*args[:2], *base, *args[2:]] if args[0] == "simulate" else [*args, *base])
    return out + [fill(a, files, d) for a in MORE]


def check(argv: list[str]) -> str | None:
    """None if the command ends as a bad input should; else what is wrong."""
    p = subprocess.run([sys.executable, "-m", "fstdyn.runtime.cli", *argv],
                       capture_output=True, text=True, timeout=600)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip() and not ln.startswith("note:")]
    if "Traceback" in p.stderr:
        return "a traceback: " + p.stderr.strip().splitlines()[-1]
    if p.returncode not in (1, 2) or len(lines) != 1 or ": error: " not in lines[0]:
        return f"exit {p.returncode}, stderr {p.stderr.strip()[-200:]!r}"
    return None


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    d = Path(argv[0]) if argv else Path(tempfile.mkdtemp(prefix="fstdyn-bad-"))
    d.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("MPLBACKEND", "Agg")
    cases = inputs(d)
    bad = 0
    for a in cases:
        problem = check(a)
        if problem:
            bad += 1
            print(f"fstdyn {' '.join(a)}: {problem}")
    print(f"{len(cases)} bad inputs, {bad} without a one-line error")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
