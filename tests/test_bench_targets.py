"""The bench's target judgement (runtime/bench.py) on synthetic reports: an implicit run that is
faster but outside the accuracy bounds does not count."""
from fstdyn.runtime import bench, bench_commands


def _acc(force=0.001, slab=0.001, val=0.1):
    return {"max_wheel_force_rel": force, "max_slab_rel": slab, "VAL_max_dB": val}


def _record(zhai, idas, idas_acc, cvodes=None):
    r = {"rail_modes": 860, "zhai_dt": 5e-5,
         "zhai": {"wall_per_simulated_s": zhai, "accuracy_vs_reference": _acc()},
         "idas": {"wall_per_simulated_s": idas, "accuracy_vs_reference": idas_acc}}
    if cvodes is not None:
        r["cvodes"] = {"wall_per_simulated_s": cvodes, "accuracy_vs_reference": _acc()}
    return r


def test_faster_needs_speed_and_accuracy():
    assert bench.faster(_record(2.5, 2.0, _acc()))["met"]
    assert not bench.faster(_record(2.5, 2.6, _acc()))["met"]
    slow_ok = bench.faster(_record(2.5, 2.0, _acc(val=0.6)))       # VAL outside 0.5 dB
    assert not slow_ok["met"] and slow_ok["implicit"] is None
    both = bench.faster(_record(2.5, 2.0, _acc(force=0.03), cvodes=2.4))
    assert both["implicit"] == "cvodes" and both["met"]
    assert abs(both["explicit_over_implicit"] - 2.5 / 2.4) < 1e-12


def test_with_repeats_faster_means_every_repeat():
    """Medians 1 % apart, repeats overlapping: not faster; every repeat faster: faster."""
    r = _record(2.68, 2.67, _acc())
    r["zhai"]["wall_per_simulated_s_repeats"] = [2.63, 2.79, 2.68]
    r["idas"]["wall_per_simulated_s_repeats"] = [2.61, 2.71, 2.67]
    v = bench.faster(r)
    assert not v["met"] and v["implicit"] == "idas" and v["explicit_over_implicit"] > 1
    r["idas"]["wall_per_simulated_s_repeats"] = [2.40, 2.50, 2.45]
    r["idas"]["wall_per_simulated_s"] = 2.45
    assert bench.faster(r)["met"]


def test_targets_judge_the_full_run_at_twice_the_modes():
    ok = _acc(0.0001, 0.0001, 0.01)
    report = {
        "default_run_case4": {"model": {"rail_modes": 430}, "integrators": {
            "zhai": {"wall_per_simulated_s": 0.8, "accuracy_vs_reference": ok},
            "cvodes": {"wall_per_simulated_s": 2.4, "accuracy_vs_reference": ok},
            "idas": {"wall_per_simulated_s": 1.5, "accuracy_vs_reference": ok}}},
        "rail_modes_scan": [_record(2.6, 2.5, _acc())],
        "twice_the_rail_modes_full_run": _record(2.4, 2.7, _acc()),
    }
    t = bench.targets(report)
    assert t["explicit_at_1e-4_s_per_s"]["met"]
    assert t["default_explicit_over_implicit"]["implicit"] == "idas"
    assert t["default_explicit_over_implicit"]["met"]                # 0.8 / 1.5 >= 0.5
    assert t["twice_the_rail_modes_implicit_faster_1s_window"]["met"]
    assert not t["twice_the_rail_modes_implicit_faster"]["met"]      # the full run decides


def test_issue_targets_judge_what_the_report_holds():
    """Each speed target is judged on its number against its limit; a target without numbers
    in the report (the bench run without generation) is left out."""
    run = {"integrators": {"zhai": {"wall_per_simulated_s": 0.30},
                           "idas": {"wall_per_simulated_s": 0.95}}}
    t = bench.issue_targets({"default_run_case4": run})
    assert t["zhai_default_s_per_s"] == {"value": 0.30, "limit": 0.35, "met": True}
    assert not t["idas_default_s_per_s"]["met"] and "generation_default_s" not in t
    gen = {"default": {"wall_s": 25.0, "artefact_MB": 14.0}, "twice": {"wall_s": 39.0}}
    t = bench.issue_targets({"default_run_case4": run, "generation": gen})
    assert not t["generation_default_s"]["met"] and t["artefact_default_MB"]["met"]
    assert t["generation_twice_the_modes_s"]["met"]


def test_the_page_puts_an_earlier_reports_target_values_beside_the_new():
    ok = _acc(0.0001, 0.0001, 0.01)

    def report(zhai, idas, date):
        r = {"date": date, "default_run_case4": {"model": {"rail_modes": 430}, "integrators": {
            "zhai": {"wall_per_simulated_s": zhai, "accuracy_vs_reference": ok},
            "cvodes": {"wall_per_simulated_s": 2.4, "accuracy_vs_reference": ok},
            "idas": {"wall_per_simulated_s": idas, "accuracy_vs_reference": ok}}}}
        r["targets"] = bench.targets(r)
        return r
    old, new = report(0.95, 1.38, "2026-12-13"), report(0.67, 1.51, "2026-12-17")
    old.pop("targets")                      # an older report: its targets are judged anew
    page = bench.performance_markdown(new, before=old)
    assert "| target | before (2026-12-13) | value | limit | met |" in page
    idas_row = next(ln for ln in page.splitlines() if ln.startswith("| default run: IDAS"))
    assert "| 1.380 | 1.510 | 0.8 | no |" in idas_row, idas_row
    old["source"] = "bench-2026-12-13b.json"       # as the command names it: by its file
    assert "| target | before (bench-2026-12-13b.json) |" in bench.performance_markdown(new, before=old)


def test_whole_command_targets_and_the_default_method():
    """make run and the design are judged on wall time (only when they exited 0), the study
    speedup as at least 1.6; the default method must be the fastest accurate one."""
    ok = _acc(0.0001, 0.0001, 0.01)
    r = {"date": "2026-12-17", "default_run_case4": {"model": {"rail_modes": 430}, "integrators": {
        "zhai": {"wall_per_simulated_s": 0.67, "accuracy_vs_reference": ok},
        "cvodes": {"wall_per_simulated_s": 2.9, "accuracy_vs_reference": ok},
        "idas": {"wall_per_simulated_s": 0.60, "accuracy_vs_reference": _acc(val=0.7)}}},
        "make_run": {"command": "fstdyn compare case1 case4", "wall_s": 30.0, "exit_code": 0,
                     "timing_lines": ["[1/4] model: generated ... in 14.0 s"],
                     "load_average_before": [1.0, 1.0, 1.0]},
        "dynamic_design": {"spec": "optimize_dynamic.toml", "wall_s": 100.0, "exit_code": 1},
        "studies": {"runs": 4, "model": "default", "method": "zhai", "workers": 2,
                    "serial": {"wall_s": 28.0, "runs_per_min": 8.6},
                    "local_cluster": {"wall_s": 18.0, "startup_s": 1.7, "runs_per_min": 13.3,
                                      "runs_per_min_with_startup": 12.1},
                    "speedup": 1.55, "speedup_with_startup": 1.4,
                    "compute_scaling": {"rhs": {"iterations": 10, "alone_s": 1.0,
                                                "pair_s": [1.2, 1.25], "speedup_2": 1.6}}}}
    t = bench.targets(r)
    assert t["make_run_s"]["met"] and "dynamic_design_s" not in t          # it failed: no value
    assert t["studies_speedup_2_workers"] == {"value": 1.55, "limit": 1.6, "met": False,
                                              "at_least": True}
    assert t["two_processes_rhs_speedup"]["met"]
    d = t["default_method_fastest_accurate"]       # IDAS is faster but outside the VAL bound
    assert d["fastest_accurate"] == "zhai" and d["met"] == (d["default"] == "zhai")
    r["targets"] = t
    page = bench.performance_markdown(r)
    assert "| study on the default model: 2 workers / serial, runs per minute | 1.550 | ≥ 1.6 | no |" in page
    assert "## `make run` after the install" in page and "generated ... in 14.0 s" in page
    # the bound on the studies' speedup: the pair's 1.6 over the serial runs' 1.25 cores
    r["studies"]["serial"].update(cpu_s=35.0, cores_used=1.25)
    assert abs(bench_commands.speedup_bound(r["studies"]) - 1.28) < 1e-12
    r["studies"]["speedup_bound"] = bench_commands.speedup_bound(r["studies"])
    assert "kept 1.25 cores busy" in bench.performance_markdown(r)
    assert "at most 1.28×" in bench.performance_markdown(r)
    r["studies"]["speedups"] = [1.3, 1.55, 1.7]
    assert "1.55× (1.40× with the start-up), the median of 3 rounds" in bench.performance_markdown(r)
    assert "every round: 1.30, 1.55, 1.70" in bench.performance_markdown(r)
