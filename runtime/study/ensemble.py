"""Ensembles: the same cases over many irregularity seeds, changes formed seed by seed, and
their statistics.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from fstdyn.generated import atomic
from fstdyn.runtime import provenance
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.case.config import CaseConfig
from fstdyn.runtime.core import irregularity, metrics
from fstdyn.runtime.errors import InputError
from fstdyn.runtime.study.execution import run_study
from fstdyn.runtime.study.stats import (
    LEVEL,
    MIN_SEEDS,
    STATS_VERSION,
    describe,
    describe_band,
    describe_ratio,
    pct_to_db,
    seeds_needed,
)
from fstdyn.runtime.study.tables import (
    CONFIG_COLUMNS,
    NOT_RUN,
    change_columns,
    metric_columns,
    provenance_lines,
    run_row,
    time_split,
    unit_of,
    write_json,
    write_table,
    write_timing,
)
from fstdyn.runtime.study.tasks import BAND_KEYS, CHANGE_KEYS, RunTask, run_configuration

#: The columns of runs.csv before the metrics: the run, its status and its configuration.
RUN_COLUMNS = ["case", "seed", "status", "error"] + CONFIG_COLUMNS


# ================================================================================ ensembles
def seed_list(n: int, seed0: int = irregularity.DEFAULT_SEED) -> list[int]:
    return [int(seed0) + i for i in range(int(n))]


def ensemble_configs(configs, baseline: CaseConfig | None = None) -> tuple[dict, str]:
    """The cases of an ensemble checked and ordered: ({name: config}, baseline name), the
    baseline first (default: case1 if given, else the first case).

    Every case must make a valid run on an FRA class sample (a measured profile has no seeds),
    distinct cases need distinct names, and all share the baseline's irregularity, model spec
    and run (speed, duration): the changes are formed seed by seed. Raises InputError.
    """
    given = ([baseline] if baseline is not None else []) + list(configs)
    out: dict[str, CaseConfig] = {}
    for cfg in given:
        case_run.check_run(cfg.spec, cfg.run)
        if cfg.profile_csv:
            raise InputError("case", cfg.case, "an FRA class sample (a measured profile has no "
                             "seeds to vary)")
        if cfg.case in out and out[cfg.case].key() != cfg.key():
            raise InputError("case", cfg.case, f"cases with distinct names: {cfg.case!r} is "
                             "already in the ensemble with another configuration")
        out.setdefault(cfg.case, cfg)
    if not out:
        raise InputError("cases", [], "at least one case")
    name = baseline.case if baseline is not None else ("case1" if "case1" in out else next(iter(out)))
    ref = out[name]
    for c, cfg in out.items():
        for what, a, b in (("irregularity (class, wavelengths, k)",
                            (cfg.track_class, cfg.band, cfg.psd_k),
                            (ref.track_class, ref.band, ref.psd_k)),
                           ("model spec", cfg.spec.structural(), ref.spec.structural()),
                           ("run (speed, duration)", (cfg.run.speed, cfg.run.duration),
                            (ref.run.speed, ref.run.duration))):
            if a != b:
                raise InputError("case", c, f"the same {what} as the baseline {name!r}: "
                                 "cases of an ensemble are compared seed by seed")
    order = [name] + [c for c in out if c != name]
    return {c: out[c] for c in order}, name


def ensemble_tasks(configs: dict, seeds) -> list[RunTask]:
    """N seeded realisations per case, the same seeds for every case (cases outer)."""
    return [RunTask(replace(cfg, seed=s), {}) for cfg in configs.values() for s in seeds]


@dataclass
class EnsembleResult:
    cases: list
    baseline: str
    seeds: list
    rows: list                        # one per run (cases outer, seeds inner)
    columns: list
    stats: dict                       # case -> column -> describe()
    bands: dict                       # case -> per-band mean/std, comparisons per band
    missing: int
    failed: int
    precision: dict
    timing: dict
    metrics: list = field(default_factory=list)       # the metric columns of rows
    configuration: dict = field(default_factory=dict)  # what provenance records (full config)
    folder: Path | None = None                        # where it was written
    files: list = field(default_factory=list)         # the files written there (names)
    runs: int = 0                                     # runs of the ensemble (cases x seeds)
    interrupted: bool = False                         # stopped by Ctrl-C (finished runs kept)
    lost: str | None = None                           # why the scheduler was lost (runs not run)

    @property
    def complete(self) -> bool:
        """Every run simulated and none failed."""
        return not (self.missing or self.failed or self.interrupted)


def ensemble_result(configs: dict, baseline: str, seeds, records: dict,
                    precision_db: float = 0.5, precision_pct: float = 5.0) -> EnsembleResult:
    """Tables and statistics of an ensemble from its records (missing runs allowed)."""
    cases = list(configs)
    tasks = {c: [RunTask(replace(configs[c], seed=s)) for s in seeds] for c in cases}
    nominal = next((r["bands"]["nominal_hz"] for r in records.values() if r.get("bands")),
                   metrics.third_octave_bands().nominal.tolist())
    metric_cols = metric_columns(nominal, len(cases) > 1)
    columns = RUN_COLUMNS + metric_cols
    rows, per_case = [], {}
    for c in cases:
        per_case[c] = []
        for t, tb in zip(tasks[c], tasks[baseline]):
            rec, ref = records.get(t.key), records.get(tb.key)
            row = run_row(t, rec, ref if (c != baseline and ref is not None) else None)
            rows.append(row)
            per_case[c].append(row)
    stats, bands = {}, {}
    for c in cases:
        ok = [r for r in per_case[c] if r["status"] == "ok"]
        stats[c] = {col: statistics(col)([r.get(col, math.nan) for r in ok])
                    for col in metric_cols if c != baseline or not col.startswith("d")}
        bands[c] = {"nominal_hz": nominal}
        for p, key, u in BAND_KEYS:
            d = [describe([r.get(f"{p}_{f:g}Hz_{u}", math.nan) for r in ok]) for f in nominal]
            bands[c][key] = {"mean": [x["mean"] for x in d], "std": [x["std"] for x in d]}
        if c != baseline:
            for prefix, _, _, unit in CHANGE_KEYS:
                arr = [r[f"{prefix}_per_band"] for r in ok if f"{prefix}_per_band" in r]
                fn = describe_ratio if unit == "pct" else describe
                d = [fn([a[j] for a in arr]) for j in range(len(nominal))]
                bands[c][prefix] = {k: [x.get(k, math.nan) for x in d]
                                    for k in ("mean", "std", "ci_low", "ci_high", "half_width",
                                              "mean_dB", "half_width_dB")}
                bands[c][prefix]["n"] = len(arr)
                bands[c][prefix]["few_seeds"] = len(arr) < MIN_SEEDS
    prec = {"level": LEVEL, "half_width_dB": precision_db, "half_width_pct": precision_pct,
            "needed": {}}
    for c in cases:
        for col, d in stats[c].items():
            if not (col.startswith("d") or col == "VAL_peak_dB"):
                continue
            if unit_of(col) == "dB":
                d["seeds_for_precision"] = seeds_needed(d["std"], precision_db)
            elif unit_of(col) == "%":          # ±h % read as a level: ±20 log10(1 + h / 100) dB
                d["seeds_for_precision"] = seeds_needed(d["std_dB"],
                                                        float(pct_to_db(precision_pct)))
        key = "dVAL_peak_dB" if c != baseline else "VAL_peak_dB"
        prec["needed"][c] = {"metric": key, **stats[c][key]}
    all_recs = [records[t.key] for c in cases for t in tasks[c] if t.key in records]
    return EnsembleResult(cases=cases, baseline=baseline, seeds=list(seeds), rows=rows,
                          columns=columns, stats=stats, bands=bands,
                          missing=sum(1 for r in rows if r["status"] == NOT_RUN),
                          failed=sum(1 for r in rows if r["status"] == "failed"),
                          precision=prec, timing=time_split(all_recs), metrics=metric_cols,
                          configuration=ensemble_configuration(configs, baseline, seeds, prec))


def statistics(col: str):
    """The statistics of a metric column: :func:`describe_ratio` (log ratios, geometric mean)
    for a percentage change, :func:`describe_band` (the most frequent band) for a band label,
    :func:`describe` for the rest."""
    if col in BAND_LABELS:
        return describe_band
    return describe_ratio if unit_of(col) == "%" else describe


#: Columns holding a 1/3-octave band's centre (Hz): labels, not quantities to average.
BAND_LABELS = ("resonance_band_hz", "resonance_band_force_hz")


def ensemble_configuration(configs: dict, baseline: str, seeds, precision: dict) -> dict:
    """What an ensemble's provenance records: every case's full configuration (model spec,
    run, integrator, isolator, irregularity; SI; its seed replaced by the ensemble's), the
    baseline, the seeds, the precision asked for, and each run's key (as in runs.csv)."""
    cases = {}
    for c, cfg in configs.items():
        d = run_configuration(cfg)
        for k in ("seed", "key"):
            d.pop(k, None)
        cases[c] = d
    runs = [{"key": t.key, "case": t.cfg.case, "seed": t.cfg.seed}
            for t in ensemble_tasks(configs, seeds)]
    return {"study": "ensemble", "baseline": baseline, "seeds": list(seeds),
            "precision": {k: precision[k] for k in ("level", "half_width_dB", "half_width_pct")},
            "cases": cases, "runs": runs}


def fmt_number(v, nd=2) -> str:
    return "nan" if v is None or not np.isfinite(v) else f"{v:.{nd}f}"


FEW_SEEDS_NOTE = f"fewer than {MIN_SEEDS} seeds: interval indicative only"


def band_counts_text(d: dict) -> str:
    """'10 Hz in 7 of 12 runs (others: 8 Hz: 3, 12.5 Hz: 2)' from :func:`describe_band`."""
    counts = list(d["counts"].items())
    if not counts:
        return "no runs"
    text = f"{counts[0][0]} Hz in {counts[0][1]} of {d['n']} runs"
    if len(counts) > 1:
        text += " (others: " + ", ".join(f"{b} Hz: {k}" for b, k in counts[1:]) + ")"
    return text


def _interval(d: dict, nd: int = 2) -> str:
    if d["n"] == 0:
        return "no runs"
    if "counts" in d:                                   # a band label: its runs per band
        return band_counts_text(d)
    if d["n"] < 2:
        return f"{fmt_number(d['mean'], nd)} (1 run)"
    spread = "" if "mean_dB" in d else f" ± {fmt_number(d['half_width'], nd)}"   # % : asymmetric
    flag = f"  ({FEW_SEEDS_NOTE})" if d.get("few_seeds") else ""
    return (f"{fmt_number(d['mean'], nd)}{spread} "
            f"[{fmt_number(d['ci_low'], nd)}, {fmt_number(d['ci_high'], nd)}]{flag}")


HEADLINE = ("max_slab_mid_mm", "max_slab_slab_mm", "max_rail_slab_mm", "wheel_load_reduction",
            "VAL_peak_dB", "resonance_band_hz", "VLz_dB")


def headline_columns(with_changes: bool) -> list[str]:
    return list(HEADLINE) + (change_columns() if with_changes else [])


def precision_lines(res: EnsembleResult) -> list[str]:
    p = res.precision
    out = []
    for c, d in p["needed"].items():
        what = (f"ΔVAL at the resonance band (peak band vs peak band), {c} − {res.baseline}"
                if d["metric"].startswith("d") else f"VAL at the resonance band, {c}")
        if d["n"] < 2:
            out.append(f"{what}: fewer than 2 successful seeds, no spread yet")
            continue
        need = seeds_needed(d["std"], p["half_width_dB"])
        out.append(f"{what}: s = {d['std']:.2f} dB over {d['n']} seeds, now ±"
                   f"{d['half_width']:.2f} dB ({100 * p['level']:g} %); ±{p['half_width_dB']:g} dB "
                   f"needs {need} seeds (n ≈ (t·s/h)²)")
    return out


def ensemble_text(res: EnsembleResult) -> str:
    lines = [f"Ensemble of {len(res.seeds)} seeds ({res.seeds[0]}…{res.seeds[-1]}) per case, "
             f"baseline {res.baseline}; mean ± half-width [95 % interval] (Student t); "
             "force changes (%): geometric mean [interval] from log ratios"]
    if res.missing or res.failed:
        lines.append(f"  left out: {res.failed} failed runs and {res.missing} runs not run "
                     "(a plain re-run does these)")
    for c in res.cases:
        n_ok = sum(1 for r in res.rows if r["case"] == c and r["status"] == "ok")
        lines.append(f"\n{c} ({n_ok} of {len(res.seeds)} runs ok)")
        for col in headline_columns(c != res.baseline):
            d = res.stats[c].get(col)
            if d is not None:
                lines.append(f"  {col:<28s} {unit_of(col):>4s}  {_interval(d)}")
    lines += [""] + precision_lines(res)
    t = res.timing
    if np.isfinite(t["total"]):
        lines.append(f"\ntime per run (mean of the successful runs): static "
                     f"{t['static']:.1f} s, integration {t['integration']:.1f} s, "
                     f"post-processing {t['post_processing']:.2f} s, total {t['total']:.1f} s; "
                     f"model loads {t['model_loads']} ({t['model_load_per_process']:.1f} s "
                     "each: one per process and session)")
    return "\n".join(lines)


def _stats_rows(res: EnsembleResult) -> list[dict]:
    rows = []
    for c in res.cases:
        for col, d in res.stats[c].items():
            rows.append({"case": c, "metric": col, "unit": unit_of(col), **d})
    return rows


def write_ensemble(res: EnsembleResult, folder: Path) -> list[Path]:
    """runs.csv (one row per run), summary.csv / .json / .md and provenance.json (the
    provenance record, which summary.json holds too)."""
    folder = Path(folder)
    paths = [write_table(folder / "runs.csv", res.rows, res.columns)]
    cols = ["case", "metric", "unit", "n", "mean", "std", "ci_low", "ci_high", "half_width",
            "mean_dB", "std_dB", "half_width_dB", "few_seeds", "seeds_for_precision"]
    paths.append(write_table(folder / "summary.csv", _stats_rows(res), cols))
    prov = provenance.provenance(res.configuration)
    summary = {"results_version": STATS_VERSION, "cases": res.cases, "baseline": res.baseline,
               "seeds": res.seeds, "level": LEVEL, "min_seeds": MIN_SEEDS, "failed": res.failed, "missing": res.missing,
               "stats": res.stats, "bands": res.bands, "precision": res.precision,
               "timing_s": res.timing,
               "units": {col: unit_of(col) for col in res.metrics}, "provenance": prov}
    paths.append(write_json(folder / "summary.json", summary))
    paths.append(write_json(folder / "provenance.json", prov))
    md = [f"# Ensemble: {', '.join(res.cases)} (baseline {res.baseline})", ""]
    md += [f"- {line}" for line in provenance_lines(prov, res.configuration["cases"])] + [""]
    md += [f"{len(res.seeds)} irregularity seeds per case ({res.seeds[0]}…{res.seeds[-1]}), the "
           f"same for every case; changes formed seed by seed. Mean, standard deviation and "
           f"{100 * LEVEL:g} % confidence interval of the mean (Student t). Force changes (%) "
           "are formed on log ratios: the mean is the geometric mean change, the spread is that "
           "of 20 log10(F_case / F_ref) in dB, the interval back-transformed to %. Intervals "
           f"from fewer than {MIN_SEEDS} seeds are marked *.", ""]
    if res.missing or res.failed:                   # the same words as the printed summary
        md += [f"**Partial:** {res.failed} failed runs and {res.missing} runs not run are left "
               "out (a plain re-run does these); each case's n says how many runs it rests on.",
               ""]
    for c in res.cases:
        n_ok = sum(1 for r in res.rows if r["case"] == c and r["status"] == "ok")
        md += [f"## {c} ({n_ok} of {len(res.seeds)} runs ok)", "",
               "| metric | unit | n | mean | std | 95 % interval |",
               "|---|---|---:|---:|---:|---|"]
        for col in headline_columns(c != res.baseline):
            d = res.stats[c].get(col)
            if d is not None:
                std = (f"{fmt_number(d['std_dB'])} dB" if "std_dB" in d
                       else fmt_number(d["std"]))
                star = " *" if d["few_seeds"] and d["n"] >= 2 else ""
                interval = (band_counts_text(d) if "counts" in d else
                            f"[{fmt_number(d['ci_low'])}, {fmt_number(d['ci_high'])}]{star}")
                md.append(f"| {col} | {unit_of(col)} | {d['n']} | {fmt_number(d['mean'])} | "
                          f"{std} | {interval} |")
        md.append("")
    md += [f"- {line}" for line in precision_lines(res)]
    atomic.write_file(folder / "summary.md", "\n".join(md) + "\n")
    paths.append(folder / "summary.md")
    return paths


def run_ensemble(configs: dict, baseline: str, seeds, folder: Path, backend, *,
                 max_runs: int | None = None, retry_failed: bool = False,
                 precision_db: float = 0.5, precision_pct: float = 5.0,
                 others: Path | None = None, log=None) -> EnsembleResult:
    """Simulate the runs of an ensemble not yet on disk (configs and baseline as from
    :func:`ensemble_configs`; with `others`, runs finished in the studies under it are copied
    in: execution.run_study), then write its tables into `folder`: runs/, runs.csv,
    timing.csv, summary.csv / .json / .md, provenance.json. Missing runs (max_runs, Ctrl-C)
    and failed ones are left out of the statistics and counted in the result."""
    folder = Path(folder)
    tasks = ensemble_tasks(configs, seeds)
    out = run_study(tasks, folder, backend, max_runs=max_runs, retry_failed=retry_failed,
                    others=others, log=log)
    res = ensemble_result(configs, baseline, seeds, out.records, precision_db, precision_pct)
    paths = write_ensemble(res, folder)
    paths.insert(1, write_timing(folder / "timing.csv", tasks, out.records))
    res.folder, res.files = folder, [p.name for p in paths]
    res.runs, res.interrupted, res.lost = len(tasks), out.interrupted, out.lost
    return res
