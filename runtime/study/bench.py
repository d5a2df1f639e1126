"""``python -m fstdyn.runtime.study.bench --bench``: runs per minute, serial against a
LocalCluster, on the reduced model, and the split of the time per run.
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

from fstdyn.generated.spec import ModelSpec
from fstdyn.runtime.case import config as case_config
from fstdyn.runtime.case.run import log_stderr
from fstdyn.runtime.core import metrics
from fstdyn.runtime.core.model import forget_loaded
from fstdyn.runtime.study.ensemble import ensemble_tasks, seed_list
from fstdyn.runtime.study.execution import DaskBackend, SerialBackend, run_study
from fstdyn.runtime.study.tables import time_split
from fstdyn.runtime.study.tasks import prepare_models


# ================================================================================ benchmark
def bench(n_runs: int = 8, workers: int = 2, method: str = "zhai", out: Path | None = None,
          log=log_stderr, spec: ModelSpec | None = None, run=None,
          model: str = "reduced: 1 car, 13 slabs, 130 rail modes, 1.75 s") -> dict:
    """Runs per minute of case 4 over n_runs seeds, serial against a LocalCluster of `workers`,
    and the split of the time per run: on the reduced model (1 car, 13 slabs, 130 rail modes,
    1.75 s) unless `spec` and `run` say otherwise (`model` describes them). Fresh study folders
    each time (nothing reused); the LocalCluster start-up is timed separately."""
    from fstdyn.generated.spec import RailSpec, RunSpec, SlabSpec, TrainSpec
    from fstdyn.runtime.core import integrate
    if spec is None:
        spec = ModelSpec(rail=RailSpec(n_modes=130), slab=SlabSpec(n_slabs=13),
                         train=TrainSpec(n_cars=1))
    run = run if run is not None else RunSpec(duration=1.75)
    cfg = case_config.CaseConfig(case="case4", spec=spec, run=run,
                                integrator=integrate.Options(method=method, progress=False))
    t0 = time.perf_counter()
    prepare_models([spec], log)
    t_gen = time.perf_counter() - t0
    tasks = ensemble_tasks({"case4": cfg}, seed_list(n_runs))
    report = {"model": model, "method": method,
              "runs": n_runs, "workers": workers, "cpu_count": os.cpu_count(),
              "model_prepare_s": t_gen}
    with tempfile.TemporaryDirectory() as tmp:
        forget_loaded()                             # the serial run pays its model load once, too
        t0, c0 = time.perf_counter(), time.process_time()
        res = run_study(tasks, Path(tmp) / "serial", SerialBackend(), log=None)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        # cores_used > 1: the serial runs already keep a second core busy part of the time
        # (Zhai's stability limit is found in a thread beside the process's first run)
        report["serial"] = {"wall_s": wall, "runs_per_min": n_runs / wall * 60,
                            "cpu_s": cpu, "cores_used": cpu / wall,
                            "time_split_s": time_split(res.records.values())}
        log(f"serial: {n_runs} runs in {wall:.1f} s = {n_runs / wall * 60:.1f} runs/min")
        t0 = time.perf_counter()
        with DaskBackend(n_workers=workers) as be:
            t_up = time.perf_counter() - t0
            t1 = time.perf_counter()
            recs = dict((t.key, r) for t, r in be.run(tasks))
            wall = time.perf_counter() - t1
        report["local_cluster"] = {"startup_s": t_up, "wall_s": wall,
                                   "runs_per_min": n_runs / wall * 60,
                                   "runs_per_min_with_startup": n_runs / (wall + t_up) * 60,
                                   "time_split_s": time_split(recs.values())}
        log(f"LocalCluster ({workers} workers): start-up {t_up:.1f} s, {n_runs} runs in "
            f"{wall:.1f} s = {n_runs / wall * 60:.1f} runs/min "
            f"({n_runs / (wall + t_up) * 60:.1f} with start-up)")
    for k in ("serial", "local_cluster"):
        t = report[k]["time_split_s"]
        log(f"{k}: per run static {t['static']:.2f} s, integration {t['integration']:.2f} s, "
            f"post-processing {t['post_processing']:.3f} s, total {t['total']:.2f} s; model load "
            f"{t['model_load_per_process']:.2f} s × {t['model_loads']} process(es)")
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(metrics.jsonable(report), indent=2))
    return report


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="python -m fstdyn.runtime.study.bench",
                                 description="Study benchmark: runs per minute, serial vs "
                                             "LocalCluster, on the reduced model.")
    ap.add_argument("--bench", action="store_true", help="run the benchmark")
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--method", default="zhai")
    ap.add_argument("--out", default=None, help="write the report as JSON here")
    a = ap.parse_args(argv)
    if not a.bench:
        ap.print_help()
        return 2
    bench(a.runs, a.workers, a.method, Path(a.out) if a.out else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
