"""Kill `fstdyn simulate`, `fstdyn ensemble` and `fstdyn generate` with SIGKILL at random
moments, N times each, and check that nothing a later run trips on is left behind.

Every simulate runs a new irregularity seed (so that it writes, beside what the killed ones
before it left); each pair of ensemble kills runs one (the second resumes what the first
left). After every kill, every folder written is whole (a case folder passes check_saved, a
study's run records parse, an artefact folder loads) or absent. After the N kills, a run of
each configuration to the end must succeed (exit 0, no traceback) and leave no hidden
temporary file or folder anywhere below the results folder or the artefact store.

    python tests/kill_check.py WORKDIR [--n 20] [--only simulate,ensemble,generate]

It prints one line per command: kills, how many landed while the command still ran (the
moments are uniform over one uninterrupted run's duration, measured first), the problems found
(none expected). The reduced model is used for simulate and ensemble, a tiny one (4 rail
modes, 2 slabs, one moving load) for generate; WORKDIR holds the store and the results.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

REDUCED = "[model.rail]\nn_modes = 130\n[model.slab]\nn_slabs = 13\n[model.train]\nn_cars = 1\n"
TINY = ("[rail]\nn_modes = 4\n[slab]\nn_slabs = 2\nn_bending = 0\n"
        "[train]\nn_cars = 0\nn_moving_loads = 1\n")
RUN = ["--duration", "1.75", "--method", "zhai", "--quiet", "--no-plots"]


def commands(work: Path) -> dict[str, list[str]]:
    exe = [sys.executable, "-m", "fstdyn.runtime.cli"]
    spec = ["--spec", str(work / "reduced.toml")]
    return {"simulate": [*exe, "simulate", "case1", *spec, *RUN, "--out", str(work / "res")],
            "ensemble": [*exe, "ensemble", "case1", "--seeds", "3", *spec, *RUN,
                         "--out", str(work / "res")],
            "generate": [*exe, "generate", str(work / "tiny.toml")]}


def hidden(root: Path) -> list[str]:
    return [str(p) for p in root.rglob(".*")] if root.exists() else []


def problems(work: Path, what: str) -> list[str]:
    """What a later run could trip on, now."""
    from fstdyn.generated import store
    from fstdyn.runtime.case import results as case_results
    out = []
    if what == "simulate":
        for f in (work / "res" / "case1").glob("*"):
            if f.name.startswith(".") or f.name == "latest":
                continue
            raw, problem = case_results.check_saved(f, f.name.removesuffix(".failed"))
            if raw is None:
                out.append(f"{f}: {problem or 'empty'}")
        latest = work / "res" / "case1" / "latest"
        if latest.is_symlink() and case_results.check_saved(latest.resolve())[0] is None:
            out.append(f"{latest} points at no whole result")
    elif what == "ensemble":
        for f in (work / "res").glob("ensemble_*/*/runs/*.json"):
            try:
                json.loads(f.read_text())
            except ValueError as exc:
                out.append(f"{f}: {exc}")
    else:
        for f in Path(os.environ["FSTDYN_GENERATED"]).glob("model-*"):
            if "." in f.name:
                continue
            try:
                m = store.read_manifest(f)
                store.load("model", m.spec, generate=False)
            except Exception as exc:             # anything a later run would meet
                out.append(f"{f}: {type(exc).__name__}: {exc}")
    return out


def reset(work: Path, what: str) -> None:
    import shutil
    if what == "generate":
        for f in Path(os.environ["FSTDYN_GENERATED"]).glob("model-*"):
            if f.is_dir() and "model-" in f.name:
                from fstdyn.generated import store
                try:
                    if store.read_manifest(f).model.layout.n_rail_modes == 4:
                        shutil.rmtree(f)
                except Exception:
                    pass
    else:
        shutil.rmtree(work / "res", ignore_errors=True)


def duration(argv: list[str]) -> float:
    """Seconds one uninterrupted run of `argv` takes (the range of the random kill moments)."""
    t0 = time.perf_counter()
    subprocess.run(argv, capture_output=True)
    return time.perf_counter() - t0


def configuration(what: str, i: int) -> int:
    """The seed of the i-th kill: a new one for every simulate (each kill lands in a run that
    writes, beside the temporaries the killed ones before it left); one per pair of kills of
    an ensemble (the second resumes what the first left)."""
    return 100 + 10 * (i if what == "simulate" else i // 2)


def check(work: Path, what: str, n: int, rng: random.Random) -> dict:
    argv = commands(work)[what]
    reset(work, what)
    seconds = duration(argv + (["--out", str(work / "timing")] if what != "generate" else []))
    reset(work, what)
    found, landed = [], 0
    for i in range(n):
        if what == "generate":
            reset(work, what)                       # every kill lands in a generation
        seed = [] if what == "generate" else \
            ["--seed" if what == "simulate" else "--seed0", str(configuration(what, i))]
        p = subprocess.Popen(argv + seed, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)
        time.sleep(rng.uniform(0.0, seconds))
        if p.poll() is None:
            landed += 1
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        p.wait()
        found += problems(work, what)
    for j in sorted({configuration(what, i) for i in range(n)}):   # a later run of each
        seed = [] if what == "generate" else \
            ["--seed" if what == "simulate" else "--seed0", str(j)]
        done = subprocess.run(argv + seed, capture_output=True, text=True)
        if done.returncode != 0 or "Traceback" in done.stderr:
            found.append(f"the later run: exit {done.returncode}: {done.stderr.strip()[-300:]}")
        if what == "generate":
            break
    found += problems(work, what)
    roots = [Path(os.environ["FSTDYN_GENERATED"])] if what == "generate" else [work / "res"]
    found += [f"left behind: {h}" for r in roots for h in hidden(r)]
    return {"command": what, "kills": n, "while_running": landed,
            "run_seconds": round(seconds, 1), "problems": found}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("work")
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--only", default="simulate,ensemble,generate")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    work = Path(a.work).resolve()
    work.mkdir(parents=True, exist_ok=True)
    (work / "reduced.toml").write_text(REDUCED)
    (work / "tiny.toml").write_text(TINY)
    os.environ.setdefault("FSTDYN_GENERATED", str(work / "store"))
    subprocess.run(commands(work)["generate"][:-1] + [str(work / "reduced.toml")],
                   capture_output=True, check=True)           # the reduced model, once
    rng = random.Random(a.seed)
    bad = 0
    for what in a.only.split(","):
        r = check(work, what, a.n, rng)
        print(json.dumps(r), flush=True)
        bad += len(r["problems"])
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
