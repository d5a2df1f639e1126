"""The artefact store: keyed by the structural spec, generated once, stale artefacts refused."""
from __future__ import annotations

import json
from dataclasses import replace

import pytest

from fstdyn.generated import store
from fstdyn.generated.spec import ModelSpec, RailSpec, SlabSpec, TrainSpec
from fstdyn.generator import emit

SMALL = ModelSpec(rail=RailSpec(n_modes=12), slab=SlabSpec(n_slabs=3, n_bending=1),
                  train=TrainSpec(n_cars=0, n_moving_loads=1))
# SMALL has too few rail modes for its fasteners, on purpose: it is generated many times
pytestmark = pytest.mark.filterwarnings("ignore:rail.n_modes = .* resolves:UserWarning")


@pytest.fixture
def fresh_store(tmp_path, monkeypatch):
    monkeypatch.setenv("FSTDYN_GENERATED", str(tmp_path))
    calls = []
    real = emit.build

    def counting(kind, spec):
        calls.append(spec)
        return real(kind, spec)
    monkeypatch.setattr(emit, "build", counting)
    return tmp_path, calls


def test_same_spec_generates_once(fresh_store):
    root, calls = fresh_store
    a = store.load("model", SMALL.structural())
    b = store.load("model", SMALL.structural())
    assert len(calls) == 1 and a.path == b.path
    assert a.manifest["key"] == store.artefact_key("model", SMALL.structural())
    assert set(a.manifest["functions"]) == {"ode", "ode_jac", "dae", "dae_jac", "outputs"}
    assert len(a.manifest["states"]) == a["ode"].size1_out(0)
    assert a.manifest["jacobian_nnz"]["ode_jac"] == a["ode_jac"].sparsity_out(0).nnz()
    assert "## Rail" in a.texts["equations.md"] and "## Car" in a.texts["equations.md"]


@pytest.mark.slow
@pytest.mark.parametrize("change", [
    lambda s: replace(s, rail=replace(s.rail, n_modes=13)),
    lambda s: replace(s, slab=replace(s.slab, n_bending=2)),
    lambda s: replace(s, slab=replace(s.slab, isolator_positions=(1.0, 3.0, 5.0))),
])
def test_structural_change_makes_a_new_artefact(fresh_store, change):
    root, calls = fresh_store
    a = store.load("model", SMALL.structural())
    b = store.load("model", change(SMALL).structural())
    assert len(calls) == 2 and a.path != b.path
    assert a["ode"].size1_out(0) != b["ode"].size1_out(0) or a.manifest["layout"] != b.manifest["layout"]


def test_generator_change_changes_the_key(monkeypatch):
    k1 = store.artefact_key("model", SMALL.structural())
    monkeypatch.setattr(store, "generator_hash", lambda kind=None: "0" * 64)
    assert store.artefact_key("model", SMALL.structural()) != k1


def test_isolator_key_ignores_the_track_model_sources():
    assert store.generator_hash("isolator") != store.generator_hash("model")


def test_tampered_manifest_is_refused(fresh_store):
    a = store.load("model", SMALL.structural())
    m = json.loads((a.path / "manifest.json").read_text())
    m["spec"]["rail"]["n_modes"] = 99
    (a.path / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(store.StaleArtefactError, match="spec"):
        store.load("model", SMALL.structural())


@pytest.mark.slow
def test_modified_function_file_is_refused(fresh_store):
    a = store.load("model", SMALL.structural())
    f = a.path / f"ode{store.FUNCTION_SUFFIX}"
    f.write_bytes(f.read_bytes()[:-10])
    with pytest.raises(store.StaleArtefactError, match="modified"):
        store.load("model", SMALL.structural())


def test_miss_without_generation_is_an_error(fresh_store):
    with pytest.raises(FileNotFoundError):
        store.load("model", SMALL.structural(), generate=False)
