"""`fstdyn generate [SPEC.toml]`: write (or find) the generated model of a spec;
`fstdyn generate --list`: the artefacts in the store."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from fstdyn.generated import spec as model_spec
from fstdyn.runtime.core.model import Model, artefact_path, is_stored, store_location, stored_artefacts
from fstdyn.runtime.errors import FileInputError


def load_spec(path: str | None) -> model_spec.ModelSpec:
    """The model spec of a TOML file ([model] table or top level), or the default run's,
    validated; its notes (a weak spec: too few rail modes, say) as "note:" lines on stderr."""
    if path is None:
        spec = model_spec.ModelSpec()
    elif not Path(path).is_file():
        raise FileInputError(path, "no such spec file")
    else:
        spec = model_spec.load_toml(path)
    for note in model_spec.validate(spec):
        print(f"note: {note}", file=sys.stderr)
    return spec


def _size(path: Path) -> int:
    return sum(f.stat().st_size for f in path.iterdir())


def register(sub) -> None:
    p = sub.add_parser("generate", help="generate the CasADi model of a model spec",
                       description="Generate (or find) the model artefact of SPEC.toml "
                                   "(default: the default run's spec) and describe it.")
    p.add_argument("spec", nargs="?", help="model spec TOML file ([model] table); default: the default run")
    p.add_argument("--bench", action="store_true", help="also time one ODE and one Jacobian evaluation")
    p.add_argument("--list", action="store_true",
                   help="list the artefacts in the store (size in MB, and which are stale or "
                        "outdated) instead of generating")
    p.set_defaults(func=run)


def list_store() -> int:
    """One line per artefact folder: name, size (MB), what it holds, and whether it is usable."""
    arts = stored_artefacts()
    print(f"artefact store: {store_location()}  ({len(arts)} artefact(s))")
    for a in arts:
        m = a.manifest
        what = ""
        if m is not None and m.model is not None:
            lay = m.model.layout
            what = (f"{lay.n_rail_modes} rail modes, {lay.n_slabs} slabs, {lay.n_cars} car(s), "
                    f"{lay.n_states} states")
        elif m is not None:
            what = "isolator law"
        when = m.generated_at if m is not None else "-"
        print(f"  {a.path.name:24s} {_size(a.path) / 1e6:8.1f} MB  {when:20s}  {what}"
              + (f"  [{a.problem}]" if a.problem else ""))
    return 0


def run(args) -> int:
    if args.list:
        return list_store()
    spec = load_spec(args.spec)
    existed = is_stored("model", spec)
    t0 = time.perf_counter()
    model = Model.load(spec)
    dt = time.perf_counter() - t0
    m, lay = model.manifest, model.layout
    path = artefact_path("model", spec)
    print(f"model artefact: {path}  ({'found' if existed else 'generated'} in {dt:.1f} s)")
    print(f"  derivation         {m.generation_seconds:.1f} s when generated (SymPy and CasADi; "
          f"the rest of a generation compiles the C)")
    print(f"  size on disk       {_size(path) / 1e6:.1f} MB")
    print(f"  states             {lay.n_states} ({lay.n_rail_modes} rail modes, "
          f"{lay.n_slabs} slabs × {lay.modes_per_slab} modes, {lay.n_cars} cars × 10 DOF) "
          f"+ {lay.n_algebraic} algebraic (contact forces)")
    print(f"  parameters         {model.n_p}")
    nnz = m.model.jacobian_nnz
    print(f"  Jacobian nnz       ode {nnz.ode_jac}, dae {nnz.dae_jac_ode} + {nnz.dae_jac_alg}")
    lib = m.library
    if lib is not None:
        patches = ", ".join(f"{p.name}{'' if p.applied else ' (NOT applied)'}" for p in lib.patches)
        print(f"  compiled library   {lib.library or 'none: ' + (lib.error or '?')}"
              + (f"; C patches: {patches}" if patches else ""))
    later = m.deferred
    if later is not None and later.library:
        built = (path / later.library).is_file()
        print(f"  on first use       {later.library} (IDAS, CVODES's fwd1_ode): "
              + ("compiled" if built else "not compiled yet"))
    if args.bench:
        p = model.parameters(x_front0=lay.rail_length / 2 + lay.train_span / 2)
        x = np.full(model.n_x, 1e-5)
        calls = {"ode (interpreted)": (lambda: model["ode"](0.0, x, p), 50),
                 "ode (fast path)": (lambda: model.fast("ode")(0.0, x, p), 200),
                 "ode Jacobian": (lambda: model.ode_jacobian(0.0, x, p), 3)}
        for name, (call, n) in calls.items():
            call()
            t0 = time.perf_counter()
            for _ in range(n):
                call()
            print(f"  one {name:18s} call {(time.perf_counter() - t0) / n * 1e3:8.3f} ms")
    return 0
