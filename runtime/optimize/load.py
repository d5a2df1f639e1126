"""The design load of the isolator optimisation: the largest static isolator force under the
train, from the coupled model's static solve (cached on disk).

The isolator forces come from the generated isolator law (core/isolator.py `force`), derived
from the same SymPy expression as the model's isolators that gave the displacements: a result
is never computed with the NumPy closed form, which is kept as an independent check only.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Callable

import numpy as np

from fstdyn.generated import spec as generated_spec
from fstdyn.generated.spec import ModelSpec
from fstdyn.runtime.case import config as case_config
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.core import statics
from fstdyn.runtime.core.isolator import force
from fstdyn.runtime.core.model import artefact_key
from fstdyn.runtime.core.sources import source_hash
from fstdyn.runtime.optimize.design import OptimizeError, group_values


# ============================================================================== design load
def _cache_dir() -> Path:
    """$FSTDYN_CACHE, else $XDG_CACHE_HOME/fstdyn, else ~/.cache/fstdyn: never the package's
    folder (an installed package must not change at run time)."""
    env = os.environ.get("FSTDYN_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "fstdyn"


def _runtime_hash() -> str:
    """What a cached design load depends on besides its inputs: the core numerics and the data."""
    return source_hash("core", "data")[:16]


def design_load(case: str = "case4", spec: ModelSpec | None = None, t0: float = 0.0,
                cache: bool = True, log: Callable[[str], None] | None = None) -> dict:
    """The largest static isolator force under the train (N), from the coupled model's static
    solve with the isolators of `case` (a shipped group), the train at its start position
    (t0 = 0: the last wheel 10 m from the rail start), on a smooth rail (no irregularity: the
    design load does not depend on a seed).

    Returns {F_op_N, x_op_m (that isolator's static displacement), slab, isolator, case,
    model, t0_s, cached}. Cached on disk ($FSTDYN_CACHE, else $XDG_CACHE_HOME/fstdyn or
    ~/.cache/fstdyn) by the model's artefact key, the group's values and the static solver's
    sources.
    """
    spec = spec or ModelSpec()
    vals = group_values(case)
    key_src = {"model": artefact_key("model", spec), "iso": vals,
               "t0": t0, "code": _runtime_hash(), "v": 1}
    key = hashlib.sha256(json.dumps(key_src, sort_keys=True).encode()).hexdigest()[:16]
    path = _cache_dir() / f"design_load-{key}.json"
    if cache and path.is_file():
        try:
            rec = json.loads(path.read_text())
            rec["cached"] = True
            return rec
        except (OSError, ValueError):
            pass
    if log:
        log(f"design load: static solve of the coupled model ({case}, "
            f"{spec.rail.n_modes} rail modes, {spec.slab.n_slabs} slabs, "
            f"{spec.train.n_cars} car(s)) ...")
    model, _ = case_run.load_model(spec, log)
    cfg = case_config.CaseConfig(case=case, spec=spec)
    p = model.parameters({**case_run.parameter_values(cfg),
                          "x_front0": generated_spec.run_start(spec, cfg.run),
                          "eta_coef": np.zeros(model.parameter_blocks["eta_coef"].stop
                                               - model.parameter_blocks["eta_coef"].start)})
    P0 = model.static_wheel_load(case_run.parameter_values(cfg))
    try:
        st = statics.solve(model, p, t0=t0, P0=P0)
    except statics.StaticError as exc:
        raise OptimizeError(f"design load: {exc}") from None
    z = statics.isolator_displacements(model, st.x[:model.n_dof])
    F = force(vals, z)
    i = int(np.argmax(F))
    n_iso = model.layout.isolators_per_slab
    rec = {"F_op_N": float(F[i]), "x_op_m": float(z[i]), "slab": i // n_iso,
           "isolator": i % n_iso, "isolator_x_m": float(model.layout.isolator_positions[i % n_iso]),
           "case": case, "t0_s": t0, "model": model.artefact.path.name,
           "n_rail_modes": spec.rail.n_modes, "n_slabs": spec.slab.n_slabs,
           "n_cars": spec.train.n_cars, "F_sorted_top5_N": np.sort(F)[-5:][::-1].tolist()}
    if cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(rec, indent=2))
        except OSError:
            pass
    rec["cached"] = False
    return rec
