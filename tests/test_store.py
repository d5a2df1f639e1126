"""The artefact store: keyed by the structural spec, generated once, stale artefacts refused."""
from __future__ import annotations

import json
from dataclasses import replace

import casadi as ca
import pytest

from fstdyn.generated import store
from fstdyn.generated.manifest import Manifest
from fstdyn.generated.spec import ModelSpec, RailSpec, SlabSpec, TrainSpec
from fstdyn.generator import emit

# SMALL is a deliberately coarse model (12 rail modes) so that generating it takes seconds
pytestmark = pytest.mark.filterwarnings("ignore:rail.n_modes = .* resolves:UserWarning")

SMALL = ModelSpec(rail=RailSpec(n_modes=12), slab=SlabSpec(n_slabs=3, n_bending=1),
                  train=TrainSpec(n_cars=0, n_moving_loads=1))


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
    assert a["ode"].size1_out(0) != b["ode"].size1_out(0) or a.manifest.model.layout != b.manifest.model.layout


def test_generator_change_changes_the_key(monkeypatch):
    k1 = store.artefact_key("model", SMALL.structural())
    monkeypatch.setattr(store, "generator_hash", lambda: "0" * 64)
    assert store.artefact_key("model", SMALL.structural()) != k1


def test_source_hash_covers_every_module_of_the_folders(tmp_path):
    """A new module, an edited one or one in a sub-folder changes the hash: no file list."""
    import shutil
    folders = []
    for src in store.SOURCE_FOLDERS:
        folders.append(tmp_path / src.name)
        shutil.copytree(src, folders[-1], ignore=shutil.ignore_patterns("__pycache__", "*-*"))
    h0 = store.generator_hash(tuple(folders))
    assert h0 == store.generator_hash()                       # same files, same hash
    (folders[0] / "law").mkdir()
    (folders[0] / "law" / "new.py").write_text("X = 1\n")
    h1 = store.generator_hash(tuple(folders))
    (folders[1] / "spec.py").write_text((folders[1] / "spec.py").read_text() + "\n# edited\n")
    h2 = store.generator_hash(tuple(folders))
    (folders[0] / "notes.txt").write_text("not code")
    assert len({h0, h1, h2}) == 3 and store.generator_hash(tuple(folders)) == h2


@pytest.fixture(scope="module")
def small_artefact(tmp_path_factory):
    """SMALL generated once for the manifest tests, in a store of its own; loaded twice, the
    builds counted in SMALL_BUILDS, so that test_same_spec_generates_once can check the second
    load reused the first."""
    real = emit.build

    def counting(kind, spec):
        SMALL_BUILDS.append(spec)
        return real(kind, spec)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FSTDYN_GENERATED", str(tmp_path_factory.mktemp("small")))
        mp.setattr(emit, "build", counting)
        a = store.load("model", SMALL.structural())
        b = store.load("model", SMALL.structural())
        assert a.path == b.path
        yield a


SMALL_BUILDS: list = []


def test_same_spec_generates_once(small_artefact):
    a = small_artefact
    assert len(SMALL_BUILDS) == 1
    assert a.manifest.key == store.artefact_key("model", SMALL.structural())
    assert set(a.manifest.functions) == {"ode", "dae", "outputs"}
    assert len(a.manifest.model.states) == a["ode"].size1_out(0)
    ode = a["ode"]
    x = ca.MX.sym("x", ode.sparsity_in(1))
    J = ca.jacobian(ode(ca.MX.sym("t"), x, ca.MX.sym("p", ode.sparsity_in(2))), x)
    assert a.manifest.model.jacobian_nnz.ode_jac == J.sparsity().nnz()
    assert "## Rail" in a.texts["equations.md"] and "## Car" in a.texts["equations.md"]


@pytest.fixture
def manifest_json(small_artefact):
    """(artefact, its manifest as parsed JSON); the file is restored afterwards."""
    path = small_artefact.path / "manifest.json"
    text = path.read_text()
    yield small_artefact, json.loads(text)
    path.write_text(text)


def test_manifest_round_trips_and_holds_the_knots(small_artefact):
    a = small_artefact
    m = a.manifest
    assert Manifest.from_json(m.to_json()) == m
    assert m.model.irregularity.knots == tuple(emit.assemble.irregularity_knots(SMALL))
    assert m.model.layout.n_states == a["ode"].size1_out(0)
    assert m.library.has("ode_jvp") and (a.path / m.library.library).is_file()
    assert "dae_idas" in m.deferred.functions and m.deferred.sources
    assert all(s in m.files for s in m.deferred.sources)


@pytest.mark.parametrize("spoil, match", [
    (lambda m: m.update(schema=1), "schema 1"),                       # an older fstdyn's
    (lambda m: m.pop("schema"), "schema None"),
    (lambda m: m["model"]["layout"].pop("n_dof"), "missing field 'n_dof'"),
    (lambda m: m["model"]["layout"].update(n_dof="685"), "n_dof: expected int"),
    (lambda m: m.update(build={}), "unknown field 'build'"),
    (lambda m: m["model"]["irregularity"].update(knots=None), "knots: expected a list"),
])
def test_old_or_malformed_manifest_is_stale_not_a_keyerror(manifest_json, spoil, match):
    a, raw = manifest_json
    spoil(raw)
    (a.path / "manifest.json").write_text(json.dumps(raw))
    with pytest.raises(store.StaleArtefactError, match=match):    # where nothing generates
        store.load("model", SMALL.structural(), generate=False)


def test_unparsable_manifest_is_stale_and_listed_so(manifest_json):
    a, _ = manifest_json
    assert [s.problem for s in store.list_artefacts()] == [""]
    (a.path / "manifest.json").write_text("{ not json")
    with pytest.raises(store.StaleArtefactError, match="not JSON"):
        store.load("model", SMALL.structural(), generate=False)
    assert [s.problem.startswith("stale") for s in store.list_artefacts()] == [True]


def test_the_deferred_library_is_compiled_on_first_use_and_rebuilt_when_damaged(small_artefact):
    """The IDAS functions and fwd1_ode come from a library compiled from the artefact's own C
    units on first use (store.deferred_library), with a note; later uses find it by its stamp,
    and a damaged copy (here truncated) is compiled again, never loaded."""
    a = small_artefact
    notes = []
    so = store.deferred_library(a, note=notes.append)
    assert so.name == a.manifest.deferred.library and so.is_file()
    assert len(notes) == 1 and "compiling" in notes[0]
    assert store.deferred_library(a, note=notes.append) == so and len(notes) == 1   # found
    good = so.read_bytes()
    damaged = so.with_name("damaged.so")
    damaged.write_bytes(good[:1000])
    damaged.replace(so)           # a new file: a process keeps its mapping of the old one
    assert store.deferred_library(a, note=notes.append) == so and len(notes) == 2
    assert so.read_bytes() == good and so.with_name(so.name + ".json").is_file()
    f = ca.external("fwd1_ode", str(so))                 # and it holds what it says
    assert f.name() == "fwd1_ode"
