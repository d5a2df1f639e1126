"""A generated model at run time: loading by spec, the parameter vector, named slices.

The runtime never imports SymPy: it gets the CasADi functions from the artefact store, which
generates them on a miss (fstdyn.generated.store.load).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

from fstdyn.generated import store

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

DATA = Path(__file__).resolve().parent.parent / "data"


def hertz_constant(wheel_radius: float) -> float:
    """G_H = 4.57e-8 R^-0.149 (m/N^(2/3)), R the wheel radius in m."""
    return 4.57e-8 * wheel_radius ** -0.149


def default_values() -> dict[str, float]:
    """The default physical parameters (SI) of runtime/data/track.toml, flattened."""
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
        """Load the model of a ModelSpec (or its structural dict), generating it on a miss."""
        d = spec if isinstance(spec, dict) else spec.structural()
        return cls(store.load("model", d, generate=generate))

    # --- sizes and names --------------------------------------------------------------
    @property
    def manifest(self) -> dict:
        return self.artefact.manifest

    @property
    def layout(self) -> dict:
        return self.manifest["layout"]

    @property
    def n_dof(self) -> int:
        return self.layout["n_dof"]

    @property
    def n_x(self) -> int:
        return 2 * self.n_dof

    @property
    def n_z(self) -> int:
        return self.layout["n_algebraic"]

    def __getitem__(self, name: str) -> ca.Function:
        return self.artefact.functions[name]

    def fast(self, name: str) -> ca.Function:
        """The compiled version of `name` ("ode" or "dae") if the artefact has a usable one,
        else the interpreted function (with a warning saying why)."""
        if name not in self._fast:
            self._fast[name] = self._load_compiled(name)
        return self._fast[name]

    def idas_oracle(self) -> ca.Function | None:
        """The compiled IDAS oracle dae_idas(t, x, z, [p; t_chunk], u) whose Jacobian is the sparse
        Newton-matrix approximation jac_dae_idas (generator/newton.py); None without one.

        CasADi is told to take all its derivatives from that Jacobian (enable_forward False):
        it then builds the Newton matrix with one call instead of colouring through forward
        AD. The Jacobian is approximate, so this function is for the integrator only."""
        rec = self.manifest.get("build") or {}
        if not rec.get("library") or "jac_dae_idas" not in rec.get("functions", []) \
                or rec.get("cpu") != store.cpu_id():
            return None
        if "dae_idas" not in self._fast:
            self._fast["dae_idas"] = ca.external("dae_idas", str(self.artefact.path / rec["library"]),
                                                 {"enable_forward": False, "max_num_dir": 4096})
        return self._fast["dae_idas"]

    def idas_jacobian(self) -> ca.Function | None:
        """The compiled Newton-matrix approximation jac_dae_idas of the IDAS oracle (its blocks
        jac_ode_x, jac_ode_z, jac_alg_x, jac_alg_z); None without a compiled library."""
        oracle = self.idas_oracle()
        return None if oracle is None else oracle.jacobian()

    def dof_scale(self, p: np.ndarray) -> np.ndarray:
        """Metres per unit of each displacement coordinate: c_r = sqrt(2 / (m_r l_r)) for the
        mass-normalised rail modes (Eq. 12), 1 for slab and car coordinates (m or rad)."""
        c_r = np.sqrt(2.0 / (p[self.parameter_blocks["m_r"]][0] * self.layout["rail_length"]))
        s = np.ones(self.n_dof)
        s[self.dof_slices["q"]] = c_r
        return s

    @cached_property
    def _fast(self) -> dict:
        return {}

    def compiled_functions(self) -> list[str]:
        """Names of the functions in the artefact's compiled library ([] without one); the
        library also holds fwd1_<name>, the forward derivative, of those that are also
        interpreted functions of the artefact (ode, dae, outputs)."""
        rec = self.manifest.get("build") or {}
        return list(rec.get("functions", [])) if rec.get("library") else []

    def compiled(self, name: str) -> ca.Function:
        """The function `name` (one of compiled_functions(), or fwd1_ of one) from the compiled
        library, never the interpreted fallback; LookupError saying why it is unavailable.
        For checks of the compiled code against the interpreted functions; the integrators
        use fast(), which falls back."""
        rec = self.manifest.get("build") or {}
        base = name[len("fwd1_"):] if name.startswith("fwd1_") else name
        if base not in self.compiled_functions():
            raise LookupError(f"no compiled {name}: "
                              f"{rec.get('error', 'not in the compiled library of this artefact')}")
        if rec.get("cpu") != store.cpu_id():
            raise LookupError(f"no compiled {name}: compiled for another CPU "
                              f"({rec.get('cpu')}, this is {store.cpu_id()})")
        try:
            return ca.external(name, str(self.artefact.path / rec["library"]))
        except RuntimeError as exc:
            raise LookupError(f"cannot load {name} from {rec['library']}: "
                              f"{str(exc).splitlines()[-1][:200]}") from None

    def _load_compiled(self, name: str) -> ca.Function:
        try:
            return self.compiled(name)
        except LookupError as exc:
            warnings.warn(f"using the interpreted {name} function ({exc}); it is several times slower",
                          stacklevel=3)
        return self[name]

    @cached_property
    def dof_slices(self) -> dict[str, slice]:
        """Index ranges of rail modes q, slab modes T and car coordinates u in the displacements."""
        N = self.layout["n_rail_modes"]
        nT = self.layout["n_slabs"] * self.layout["modes_per_slab"]
        return {"q": slice(0, N), "T": slice(N, N + nT), "u": slice(N + nT, self.n_dof)}

    # --- parameters ---------------------------------------------------------------------
    @cached_property
    def parameter_blocks(self) -> dict[str, slice]:
        out, i = {}, 0
        for b in self.manifest["parameters"]:
            out[b["name"]] = slice(i, i + b["size"])
            i += b["size"]
        return out

    @property
    def n_p(self) -> int:
        return sum(b["size"] for b in self.manifest["parameters"])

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
        """The irregularity B-spline's clamped cubic knot vector (m)."""
        irr = self.manifest["irregularity"]
        inner = np.linspace(irr["x0"], irr["x1"], irr["n_intervals"] + 1)
        return np.concatenate([[irr["x0"]] * 3, inner, [irr["x1"]] * 3])

    def wheel_positions(self, p: np.ndarray, t: float) -> np.ndarray:
        """x_w(t) = x_front0 + a_j + v t (m)."""
        sl = self.parameter_blocks
        return p[sl["x_front0"]][0] + np.asarray(self.layout["wheel_offsets"]) + p[sl["v"]][0] * t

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

