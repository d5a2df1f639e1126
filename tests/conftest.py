"""Shared fixtures: a private artefact store per test session, and small model specs."""
from __future__ import annotations

import os

import pytest

from fstdyn.generated.spec import ModelSpec, RailSpec, SlabSpec, TrainSpec


# Test files whose tests run on the same generated model share an xdist group (one process, one
# generation of that model); every other file is a group of its own (`make test` runs pytest
# with -n 2 --dist loadgroup).
SHARED_MODEL = {**dict.fromkeys(("test_api.py", "test_examples.py", "test_simulate_cli.py",
                                  "test_integrators.py", "test_study.py", "test_modes.py",
                                  "test_frf.py", "test_reliability.py"),
                                 "reduced-model"),
                **dict.fromkeys(("test_compile.py", "test_compiled.py", "test_model_dynamics.py",
                                  "test_model_statics.py", "test_newton.py", "test_screening.py"),
                                 "one-car-model")}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            name = item.path.name
            item.add_marker(pytest.mark.xdist_group(SHARED_MODEL.get(name, name)))


@pytest.fixture(scope="session", autouse=True)
def _artefact_store(tmp_path_factory):
    """Generate into a fresh folder: tests never reuse artefacts from the working tree."""
    old = os.environ.get("FSTDYN_GENERATED")
    os.environ["FSTDYN_GENERATED"] = str(tmp_path_factory.mktemp("generated"))
    yield
    if old is None:
        os.environ.pop("FSTDYN_GENERATED", None)
    else:
        os.environ["FSTDYN_GENERATED"] = old


def one_car_spec(**rail) -> ModelSpec:
    """One type A car on 8 slabs (48 m of rail), 80 rail modes."""
    return ModelSpec(rail=RailSpec(**{"n_modes": 80, **rail}), slab=SlabSpec(n_slabs=8),
                     train=TrainSpec(n_cars=1))


def load_spec(n_modes: int, n_slabs: int = 5, n_bending: int = 3) -> ModelSpec:
    """A track with one constant moving load and no car."""
    return ModelSpec(rail=RailSpec(n_modes=n_modes), slab=SlabSpec(n_slabs=n_slabs, n_bending=n_bending),
                     train=TrainSpec(n_cars=0, n_moving_loads=1))


@pytest.fixture(scope="session")
def one_car_model():
    from fstdyn.runtime.core.model import Model
    return Model.load(one_car_spec())


def reduced_run():
    """The reduced end-to-end model: one car over 13 slabs (78 m), 130 rail modes, 1.75 s."""
    from fstdyn.generated.spec import RunSpec
    spec = ModelSpec(rail=RailSpec(n_modes=130), slab=SlabSpec(n_slabs=13), train=TrainSpec(n_cars=1))
    return spec, RunSpec(duration=1.75)


def interpreted_jacobian(f, out: int, wrt: tuple[str, ...]):
    """d(output `out`)/d(inputs `wrt`, stacked) of the interpreted CasADi function f, built by
    CasADi's own AD on f's graph (the artefact holds no Jacobian functions): a reference for the
    runtime's derivatives from the compiled directional derivatives. Returns a function of f's
    inputs giving a dense NumPy array."""
    import casadi as ca
    import numpy as np
    ins = [ca.MX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    y = f.call(ins)[out]
    J = ca.Function("J", ins, [ca.jacobian(y, ca.vertcat(*(ins[f.index_in(n)] for n in wrt)))])
    return lambda *args: np.array(J(*args))
