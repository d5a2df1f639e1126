"""A generated model at run time, and the runtime's one door into the artefact store.

The runtime never imports SymPy: it gets the CasADi functions from the artefact store
(fstdyn.generated.store), which generates them on a miss. This module is the only runtime
module that imports the store: every loaded artefact (a model, the isolator law) comes from
one process-wide cache, keyed by the store's folder, the kind and the structural spec, so each
is read from disk once per process; others ask here for keys, paths and listings.
"""
from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from fstdyn.generated import spec as model_spec
from fstdyn.generated import store
from fstdyn.generated.manifest import Layout, Manifest
from fstdyn.runtime.core.buffers import BufferCall

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

DATA = Path(__file__).resolve().parent.parent / "data"

#: The artefact errors a caller may catch (re-exported: callers never import the store).
StaleArtefactError = store.StaleArtefactError
StoredArtefact = store.StoredArtefact


def hertz_constant(wheel_radius: float) -> float:
    """G_H = 4.57e-8 R^-0.149 (m/N^(2/3)), R the wheel radius in m."""
    return 4.57e-8 * wheel_radius ** -0.149


def default_values() -> dict[str, float]:
    """The default physical parameters (SI) of runtime/data/track.toml, flattened (a new dict
    each call; the file is read once per process)."""
    return dict(_track_values())


@lru_cache(maxsize=1)
def _track_values() -> dict[str, float]:
    with open(DATA / "track.toml", "rb") as f:
        d = tomllib.load(f)
    vals = {k: float(v) for section in d.values() for k, v in section.items()}
    vals["contact"] = hertz_constant(vals.pop("wheel_radius"))
    return vals


@dataclass
class Model:
    """A loaded artefact plus the bookkeeping to build parameter vectors and read states."""
    artefact: store.Artefact

    @classmethod
    def load(cls, spec, generate: bool = True) -> "Model":
        """The model of a ModelSpec (or its structural dict), from the process-wide cache, loaded
        from the store on first use (generated there on a miss unless generate=False)."""
        return loaded("model", spec, generate)

    # --- sizes and names --------------------------------------------------------------
    @property
    def manifest(self) -> Manifest:
        return self.artefact.manifest

    @property
    def layout(self) -> Layout:
        return self.manifest.model.layout

    @property
    def n_dof(self) -> int:
        return self.layout.n_dof

    @property
    def n_x(self) -> int:
        return 2 * self.n_dof

    @property
    def n_z(self) -> int:
        return self.layout.n_algebraic

    def __getitem__(self, name: str) -> ca.Function:
        return self.artefact.functions[name]

    def dense(self, name: str, *args) -> list[np.ndarray]:
        """Every output of the function `name` at `args`, as dense NumPy arrays: the same values
        as ``np.array(model[name](*args)[i])``, without the conversion through CasADi's DM
        (a Python list of every element: seconds for a matrix of a million entries).

        >>> xdot, alg = model.dense("dae", 0.0, x, z, p)      # doctest: +SKIP
        """
        if name not in self._dense:
            f = self[name]
            call = BufferCall(f)
            where = [f.sparsity_out(i).get_triplet() + (f.size_out(i),) for i in range(f.n_out())]
            self._dense[name] = call, [(np.asarray(r, int), np.asarray(c, int), shape)
                                       for r, c, shape in where]
        call, where = self._dense[name]
        for a, v in zip(call.args.values(), args):
            a[:] = np.asarray(v, float).ravel()
        out = []
        for res, (rows, cols, shape) in zip(call(), where):
            m = np.zeros(shape)
            m[rows, cols] = res
            out.append(m)
        return out

    @cached_property
    def _dense(self) -> dict:
        return {}

    def jvp(self, name: str) -> ca.Function:
        """<name>_jvp(t, x, p, fwd_x, fwd_p) -> (the outputs of `name`, then fwd_<output> of
        each): `name` ("ode" or "outputs") and its exact derivative along the state direction
        fwd_x and the parameter direction fwd_p. The compiled one where the artefact has it
        (its fwd_p moves the scalar parameters only, not v, x_front0, the moving loads or the
        spline coefficients: generator/emit.py JVP_SCALARS); else built on the interpreted
        function (every parameter, several times slower), with a warning saying why.

        >>> xdot, dxdot = model.jvp("ode")(0.0, x, p, dx, np.zeros(model.n_p))   # doctest: +SKIP
        """
        key = f"{name}_jvp"
        if key not in self._fast:
            try:
                self._fast[key] = self.compiled(key)
            except LookupError as exc:
                warnings.warn(f"using the interpreted {key} ({exc}); it is several times slower",
                              stacklevel=2)
                self._fast[key] = _interpreted_jvp(self[name])
        return self._fast[key]

    def state_columns(self, name: str, t: float, x: np.ndarray, p: np.ndarray,
                      columns: np.ndarray) -> dict[str, np.ndarray]:
        """The exact derivatives of every output of `name` ("ode" or "outputs") with respect to
        the states `columns` at (t (s), x, p), by output name: dense arrays (the output's size ×
        the number of columns), from <name>_jvp (Model.jvp), one state direction per call.

        A few hundred columns take a tenth of a second on the default model: the artefact holds
        no Jacobian functions (the interpreted ones took seconds to load and to generate).

        >>> n = model.n_dof
        >>> K = model.state_columns("ode", 0.0, x, p, np.arange(n))["xdot"][n:]  # doctest: +SKIP
        """
        if name not in self._columns:
            self._columns[name] = BufferCall(self.jvp(name))
        call = self._columns[name]
        call.args["t"][:], call.args["x"][:], call.args["p"][:] = t, x, p
        seed = call.args["fwd_x"]
        n_out = len(call.res) // 2                  # the outputs, then their derivatives
        cols = np.asarray(columns, int)
        out = [np.empty((r.size, cols.size)) for r in call.res[n_out:]]
        seed[:] = 0.0
        for j, c in enumerate(cols):
            seed[c] = 1.0
            res = call()
            seed[c] = 0.0
            for o, r in zip(out, res[n_out:]):
                o[:, j] = r
        return dict(zip(call.names_out[:n_out], out))

    @cached_property
    def _columns(self) -> dict:
        return {}

    def ode_jacobian(self, t: float, x: np.ndarray, p: np.ndarray,
                     columns: np.ndarray | None = None) -> np.ndarray:
        """dxdot/dx at (t (s), x, p), exact and dense: every row, the state columns `columns`
        (all if None), by state_columns.

        >>> J = model.ode_jacobian(0.0, x, p)       # (n_x, n_x)   # doctest: +SKIP
        """
        cols = np.arange(self.n_x) if columns is None else columns
        return self.state_columns("ode", t, x, p, cols)["xdot"]

    def fast(self, name: str, derivatives: bool = False) -> ca.Function:
        """The compiled version of `name` ("ode" or "outputs") if the artefact has a usable one,
        else the interpreted function (with a warning saying why). derivatives=True takes it from
        the library that also holds its forward derivative fwd1_<name> (for CVODES and whatever
        else differentiates it through CasADi; compiled on first use, library_of).

        >>> xdot = model.fast("ode")(0.0, x, p)        # doctest: +SKIP
        """
        key = (name, derivatives)
        if key not in self._fast:
            try:                             # with derivatives: from the library with fwd1_
                self._fast[key] = _external(name, self.library_of(f"fwd1_{name}" if derivatives
                                                                  else name))
            except LookupError as exc:
                warnings.warn(f"using the interpreted {name} function ({exc}); it is several "
                              f"times slower", stacklevel=2)
                self._fast[key] = self[name]
        return self._fast[key]

    def idas_oracle(self) -> ca.Function | None:
        """The compiled IDAS oracle dae_idas(t, x, z, [p; t_chunk], u) whose Jacobian is the sparse
        Newton-matrix approximation jac_dae_idas (generator/newton.py); None without one (with a
        warning saying why when the artefact should have one).

        CasADi is told to take all its derivatives from that Jacobian (enable_forward False):
        it then builds the Newton matrix with one call instead of colouring through forward
        AD. The Jacobian is approximate, so this function is for the integrator only."""
        if "dae_idas" not in self._fast:
            try:
                self._fast["dae_idas"] = _external("dae_idas", self.library_of("dae_idas"),
                                                   {"enable_forward": False, "max_num_dir": 4096})
            except LookupError as exc:
                if self.compiled_functions():        # a library was built: this one failed
                    warnings.warn(f"IDAS without its compiled oracle ({exc})", stacklevel=2)
                self._fast["dae_idas"] = None
        return self._fast["dae_idas"]

    def idas_jacobian(self) -> ca.Function | None:
        """The compiled Newton-matrix approximation jac_dae_idas of the IDAS oracle (its blocks
        jac_ode_x, jac_ode_z, jac_alg_x, jac_alg_z); None without a compiled library."""
        oracle = self.idas_oracle()
        return None if oracle is None else oracle.jacobian()

    def library_of(self, name: str) -> Path:
        """The compiled library that holds the function `name`: compiled.so, built with the
        model, or the deferred library of the IDAS functions and the forward derivative fwd1_ode
        (CVODES), compiled on first use (generated/store.py deferred_library: about 10 s on the
        default model, once), which links compiled.so (so the ode is found through it too).
        LookupError saying why there is none.

        >>> model.library_of("dae_idas").name       # doctest: +SKIP
        'derivatives.so'
        """
        lib, later = self.manifest.library, self.manifest.deferred
        if lib is not None and lib.has(name) and lib.cpu == store.cpu_id():
            return self.artefact.path / lib.library
        if later is not None and name in later.functions:
            return store.deferred_library(self.artefact)
        if lib is not None and lib.cpu != store.cpu_id() and lib.has(name):
            raise LookupError(f"no compiled {name}: compiled for another CPU ({lib.cpu}, this is "
                              f"{store.cpu_id()})")
        why = (lib.error if lib is not None else None) or "not in the compiled libraries of this artefact"
        raise LookupError(f"no compiled {name}: {why}")

    def dof_scale(self, p: np.ndarray) -> np.ndarray:
        """Metres per unit of each displacement coordinate: c_r = sqrt(2 / (m_r l_r)) for the
        mass-normalised rail modes (Eq. 12), 1 for slab and car coordinates (m or rad)."""
        c_r = np.sqrt(2.0 / (p[self.parameter_blocks["m_r"]][0] * self.layout.rail_length))
        s = np.ones(self.n_dof)
        s[self.dof_slices["q"]] = c_r
        return s

    @cached_property
    def _fast(self) -> dict:
        return {}

    def compiled_functions(self) -> list[str]:
        """Names of the functions compiled with the model and of those compiled on first use
        (library_of), fwd1_ode among them; [] without a compiled library. <name>_jvp are the
        ode's and the outputs' directional derivatives along the states and scalar parameters."""
        lib, later = self.manifest.library, self.manifest.deferred
        if lib is None or lib.library is None:
            return []
        return sorted({*lib.functions, *(later.functions if later is not None else ())})

    def compiled(self, name: str) -> ca.Function:
        """The function `name` (one of compiled_functions()) from its compiled
        library (library_of), never the interpreted fallback; LookupError saying why it is
        unavailable. For checks of the compiled code against the interpreted functions; the
        integrators use fast(), which falls back.

        >>> model.compiled("zhai_steps")         # doctest: +SKIP
        """
        return _external(name, self.library_of(name))

    @cached_property
    def dof_slices(self) -> dict[str, slice]:
        """Index ranges of rail modes q, slab modes T and car coordinates u in the displacements."""
        N = self.layout.n_rail_modes
        nT = self.layout.n_slabs * self.layout.modes_per_slab
        return {"q": slice(0, N), "T": slice(N, N + nT), "u": slice(N + nT, self.n_dof)}

    # --- parameters ---------------------------------------------------------------------
    @cached_property
    def parameter_blocks(self) -> dict[str, slice]:
        out, i = {}, 0
        for b in self.manifest.model.parameters:
            out[b.name] = slice(i, i + b.size)
            i += b.size
        return out

    @property
    def n_p(self) -> int:
        return sum(b.size for b in self.manifest.model.parameters)

    def parameters(self, values: dict | None = None, **overrides) -> np.ndarray:
        """The p vector: track.toml defaults, then `values`, then keyword overrides (SI)."""
        vals = {**default_values(), **(values or {}), **overrides}
        p = np.zeros(self.n_p)
        for name, sl in self.parameter_blocks.items():
            if name in vals:
                v = np.atleast_1d(np.asarray(vals[name], dtype=float))
                if v.size != sl.stop - sl.start:
                    raise ValueError(f"parameter {name}: expected {sl.stop - sl.start} values, got {v.size}")
                p[sl] = v
            elif sl.stop - sl.start == 1 and name not in ("x_front0",):
                raise KeyError(f"no value for parameter {name}")
        bad = [n for n in self.parameter_blocks if not np.all(np.isfinite(p[self.parameter_blocks[n]]))]
        if bad:
            raise ValueError(f"non-finite values for parameters: {', '.join(bad)}")
        return p

    def knots(self) -> np.ndarray:
        """The irregularity B-spline's clamped cubic knot vector (m), as the generator built it."""
        return np.array(self.manifest.model.irregularity.knots, float)

    def wheel_positions(self, p: np.ndarray, t: float) -> np.ndarray:
        """x_w(t) = x_front0 + a_j + v t (m)."""
        sl = self.parameter_blocks
        return p[sl["x_front0"]][0] + np.asarray(self.layout.wheel_offsets) + p[sl["v"]][0] * t

    def static_wheel_load(self, values: dict | None = None) -> float:
        """P0 (N): the car's weight per rail shared by its four wheels."""
        v = {**default_values(), **(values or {})}
        return (v["M_c"] + 2 * v["M_t"] + 4 * v["M_w"]) * v["g"] / 4

    def states_of(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Named views of a state vector: q, T, u and their velocities."""
        d, v = x[:self.n_dof], x[self.n_dof:]
        out = {k: d[s] for k, s in self.dof_slices.items()}
        out.update({k + "_dot": v[s] for k, s in self.dof_slices.items()})
        return out



def _external(name: str, path: Path, options: dict | None = None) -> ca.Function:
    """The function `name` of the compiled library `path`; LookupError if it cannot be loaded."""
    try:
        return ca.external(name, str(path), options or {})
    except RuntimeError as exc:
        raise LookupError(f"cannot load {name} from {path.name}: "
                          f"{str(exc).splitlines()[-1][:200]}") from None


def _interpreted_jvp(f: ca.Function) -> ca.Function:
    """f(t, x, p) and its forward derivative along (fwd_x, fwd_p), with the signature of the
    compiled <name>_jvp (Model.jvp)."""
    t, x, p = ca.MX.sym("t"), ca.MX.sym("x", f.size1_in(1)), ca.MX.sym("p", f.size1_in(2))
    fwd_x, fwd_p = ca.MX.sym("fwd_x", x.numel()), ca.MX.sym("fwd_p", p.numel())
    out = f(t, x, p)
    out = list(out) if isinstance(out, (list, tuple)) else [out]
    xp, seed = ca.vertcat(x, p), ca.vertcat(fwd_x, fwd_p)
    return ca.Function(f"{f.name()}_jvp", [t, x, p, fwd_x, fwd_p],
                       [*out, *(ca.jtimes(o, xp, seed) for o in out)],
                       ["t", "x", "p", "fwd_x", "fwd_p"],
                       [*f.name_out(), *(f"fwd_{n}" for n in f.name_out())])


# ============================================================================ the one door
@dataclass(frozen=True)
class IsolatorLaw:
    """The generated QZS law (generator/qzs.py): F (N), K = dF/dx (N/m) and dK/dx (N/m^2) as
    CasADi functions of (x (m), Kv (N/m), alpha (-), L (m), l_hat (-)), SX-based."""
    artefact: store.Artefact

    @property
    def F(self) -> ca.Function:
        return self.artefact["F_qzs"]

    @property
    def K(self) -> ca.Function:
        return self.artefact["K_qzs"]

    @property
    def dK(self) -> ca.Function:
        return self.artefact["dK_qzs"]


#: What each kind of artefact is at run time.
RUNTIME_KINDS = {"model": Model, "isolator": IsolatorLaw}

#: Every artefact loaded in this process: (store folder, kind, canonical spec) -> Model or
#: IsolatorLaw. Study workers keep their model here between runs.
_LOADED: dict[tuple[str, str, str], object] = {}


def structural(spec) -> dict:
    """The structural dict of a ModelSpec (a dict is returned as it is)."""
    return spec if isinstance(spec, dict) else spec.structural()


def _cache_key(kind: str, spec) -> tuple[str, str, str]:
    return str(store.store_dir()), kind, store.canonical_json(structural(spec))


def loaded(kind: str, spec, generate: bool = True):
    """The runtime object of an artefact (Model or IsolatorLaw), loaded once per process.

    A miss in the store generates the artefact unless generate=False (then FileNotFoundError)."""
    k = _cache_key(kind, spec)
    if k not in _LOADED:
        with warnings.catch_warnings():
            # a generation warns the spec's notes again; the runtime shows them itself, once, as
            # notes (case/files.build_spec); any other warning of the generator passes
            for note in _spec_notes(spec):
                warnings.filterwarnings("ignore", message=re.escape(note))
            _LOADED[k] = RUNTIME_KINDS[kind](store.load(kind, structural(spec), generate=generate))
    return _LOADED[k]


def _spec_notes(spec) -> list[str]:
    if not isinstance(spec, model_spec.ModelSpec):
        return []
    try:
        return model_spec.validate(spec)
    except model_spec.SpecError:           # store.load raises it with its own message
        return []


def is_loaded(kind: str, spec) -> bool:
    """True if this process has the artefact in its cache (using it costs nothing)."""
    return _cache_key(kind, spec) in _LOADED


def forget_loaded() -> None:
    """Empty the process-wide cache (benchmarks that time a cold load)."""
    _LOADED.clear()


def isolator_law() -> IsolatorLaw:
    """The generated isolator law, the runtime's only source of it."""
    return loaded("isolator", {})


def artefact_key(kind: str, spec) -> str:
    """The artefact's key (SHA-256 hex): what a cache of results derived from it is keyed by."""
    return store.artefact_key(kind, structural(spec))


def artefact_path(kind: str, spec) -> Path:
    """Where the artefact of (kind, spec) lives (or will) in the store."""
    return store.artefact_path(kind, structural(spec))


def is_stored(kind: str, spec) -> bool:
    """True if the store holds the artefact (loading it then generates nothing)."""
    return artefact_path(kind, spec).exists()


def store_location() -> Path:
    """The store's folder (handed to worker processes so that they share it)."""
    return store.store_dir()


def stored_artefacts() -> list[StoredArtefact]:
    """Every artefact folder in the store with its manifest or why it is stale or outdated."""
    return store.list_artefacts()
