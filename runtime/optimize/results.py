"""An optimisation's files: result.json (the result and its provenance), report.txt and the
sensitivity check's gradient_check.json.

Every JSON file carries :func:`fstdyn.runtime.provenance.provenance` of the full configuration
(:func:`configuration`): the spec file, the problem with its model spec, run and integrator
(SI), so that an optimum can be traced to the code and the inputs that produced it.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path

from fstdyn.generated import atomic
from fstdyn.generated.spec import ModelSpec
from fstdyn.runtime import provenance
from fstdyn.runtime.core import metrics
from fstdyn.runtime.core import model as core_model
from fstdyn.runtime.optimize.dynamic import DynamicProblem
from fstdyn.runtime.optimize.static import StaticProblem


def _file_sha256(path) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def problem_record(prob: StaticProblem | DynamicProblem) -> dict:
    """Every field of the problem (SI, JSON-ready), model specs as their structural dicts."""
    d = asdict(prob)
    d["design_user"] = prob.design.to_dict()          # kN/mm, mm beside the SI values
    if isinstance(prob, StaticProblem):
        # the model of the design-load static solve (used when F_op is not given)
        d["F_op_spec"] = None if prob.F_op is not None else \
            (prob.F_op_spec or ModelSpec()).structural()
    else:
        d["spec"] = prob.spec.structural()
    return metrics.jsonable(d)


def configuration(kind: str, name: str, prob: StaticProblem | DynamicProblem,
                  extras: dict) -> dict:
    """The full configuration of an optimisation (what its provenance records): the spec file
    and its SHA-256, the problem, and for a dynamic one the generated model's key, the
    integrator of the forward sensitivities (Zhai's method with its step dt in s, None for
    the model's stable step, or CasADi CVODES with rtol and atol in m; dt_out in s) and the
    full-model check (cases, integrator)."""
    spec_file = extras.get("spec_file")
    rec = {"optimisation": kind, "name": name, "file": spec_file,
           "file_sha256": _file_sha256(spec_file) if spec_file else None,
           "problem": problem_record(prob)}
    if isinstance(prob, DynamicProblem):
        rec["model_key"] = core_model.artefact_key("model", prob.spec)[:16]
        rec["run"] = {"duration_s": prob.run.duration, "speed_kmh": prob.run.speed * 3.6}
        rec["integrator"] = {"method": prob.method, "sensitivities": "forward",
                             "dt_out": prob.dt_out,
                             **({"dt": prob.dt} if prob.method == "zhai" else
                                {"rtol": prob.rtol, "atol": prob.atol})}
        rec["full_model_check"] = {"enabled": extras.get("full_model", True),
                                   "method": extras.get("method"),
                                   "cases": list(extras.get("cases", ()))}
    return metrics.jsonable(rec)


def _write_json(path: Path, obj: dict) -> Path:
    """JSON written atomically: a reader never sees half of it."""
    return atomic.write_file(path, json.dumps(metrics.jsonable(obj), indent=2, allow_nan=False))


def write_result(folder: Path, res, config: dict, report: str) -> list[Path]:
    """result.json (the result's to_dict() and its provenance) and report.txt (`report`)."""
    folder = Path(folder)
    out = [_write_json(folder / "result.json",
                       {**res.to_dict(), "provenance": provenance.provenance(config)})]
    atomic.write_file(folder / "report.txt", report + "\n")
    return out + [folder / "report.txt"]


def write_gradient_check(folder: Path, check: dict, config: dict) -> Path:
    """gradient_check.json: the sensitivity check and its provenance."""
    return _write_json(Path(folder) / "gradient_check.json",
                       {**check, "provenance": provenance.provenance(config)})
