"""The manifest of a generated artefact as typed records: what the store writes as
`manifest.json` and what the runtime reads, by attribute.

`Manifest` holds what every artefact has (the key and what it hashes, the function and file
names, timings) and one record per kind: `ModelInfo` (layout, state and parameter names with
units, the irregularity's knot vector, Jacobian sizes) or `IsolatorInfo` (inputs, units), and,
when the generator compiled C, `CompiledLibrary` (the library's symbol names, flags, CPU and
the C patches, applied or not), and the record of the library compiled on first use from the C
units the artefact holds (`deferred`).

`Manifest.from_json` checks every field's presence and type and refuses unknown ones
(`ManifestError`): a manifest of another schema or a hand-edited one never reaches the runtime
as a half-read dict. Lengths in m, forces in N; each name carries its unit where it has one.
"""
from __future__ import annotations

import json
import types
import typing
from dataclasses import MISSING, asdict, dataclass, fields, is_dataclass


class ManifestError(ValueError):
    """A manifest that does not have this schema's fields and types; the message names the field."""


@dataclass(frozen=True)
class PatchRecord:
    """One patch of the generated C (generator/compile.py): its name and whether it applied."""
    name: str
    applied: bool


@dataclass(frozen=True)
class CompiledLibrary:
    """The compiled C library of an artefact, or why there is none (`library` None, `error`)."""
    functions: tuple[str, ...]         # symbol names of the functions in the library
    library: str | None                # file name in the artefact folder (e.g. compiled.so)
    cflags: tuple[str, ...]
    cpu: str                           # machine and CPU-flag hash the code was compiled for
    compile_seconds: float | None = None
    error: str | None = None
    patches: tuple[PatchRecord, ...] = ()
    sources: tuple[str, ...] = ()      # a library built on first use: its C units in the folder

    def has(self, name: str) -> bool:
        """True if the library exists and carries the function `name`."""
        return self.library is not None and name in self.functions


@dataclass(frozen=True)
class Layout:
    """Sizes of the state and parameter vectors and the structural geometry (lengths in m)."""
    n_rail_modes: int
    n_slabs: int
    modes_per_slab: int
    n_cars: int
    n_wheels: int
    n_moving_loads: int
    n_dof: int
    n_states: int
    n_algebraic: int
    rail_length: float
    slab_length: float
    fastener_spacing: float
    observed_slab: int
    isolators_per_slab: int
    isolator_positions: tuple[float, ...]    # local x on a slab
    slab_points: tuple[float, ...]           # output points, local x on the observed slab
    wheel_offsets: tuple[float, ...]         # relative to the first wheel (<= 0)
    train_span: float
    idas_quasi_static_from: int              # first rail mode IDAS treats without inertia


@dataclass(frozen=True)
class Named:
    """A state or algebraic variable: name and unit."""
    name: str
    unit: str


@dataclass(frozen=True)
class ParameterBlock:
    """One block of the parameter vector p, in order: name, length, unit, meaning."""
    name: str
    size: int
    unit: str
    meaning: str


@dataclass(frozen=True)
class Irregularity:
    """The cubic B-spline that carries the vertical profile eta(x): its clamped knot vector (m)."""
    degree: int
    knots: tuple[float, ...]
    n_coef: int


@dataclass(frozen=True)
class JacobianNnz:
    """Nonzeros of the exact Jacobians."""
    ode_jac: int
    dae_jac_ode: int
    dae_jac_alg: int


@dataclass(frozen=True)
class ModelInfo:
    """What the runtime needs to use a model artefact besides its functions."""
    layout: Layout
    states: tuple[Named, ...]
    algebraic: tuple[Named, ...]
    parameters: tuple[ParameterBlock, ...]
    irregularity: Irregularity
    outputs: dict[str, str]                  # output name -> "unit, meaning"
    jacobian_nnz: JacobianNnz
    constants: tuple[str, ...]               # constant-matrix inputs, stored in constants.npz


@dataclass(frozen=True)
class IsolatorInfo:
    """The isolator law's inputs, their units and its outputs."""
    inputs: tuple[str, ...]
    units: dict[str, str]
    outputs: dict[str, str]


@dataclass(frozen=True)
class Manifest:
    """Everything `manifest.json` holds. The first six fields are the key's inputs."""
    schema: int
    kind: str
    spec: dict                               # the structural spec, as hashed
    generator: str                           # hash of the generator's source folders
    sympy: str
    casadi: str
    key: str
    functions: tuple[str, ...]               # serialised functions, <name>.casadi.gz
    files: dict[str, str]                    # file name -> SHA-256
    generation_seconds: float
    generated_at: str                        # UTC, ISO 8601
    model: ModelInfo | None = None
    isolator: IsolatorInfo | None = None
    library: CompiledLibrary | None = None
    deferred: CompiledLibrary | None = None  # compiled on first use (store.deferred_library)

    KEY_FIELDS = ("schema", "kind", "spec", "generator", "sympy", "casadi")

    def key_inputs(self) -> dict:
        return {n: getattr(self, n) for n in self.KEY_FIELDS}

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, sort_keys=True, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> "Manifest":
        """Parse and check a manifest; ManifestError names the first field that is wrong."""
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise ManifestError(f"not JSON ({exc})") from None
        return cls.from_data(data)

    @classmethod
    def from_data(cls, data) -> "Manifest":
        """The manifest of parsed JSON `data`, checked (ManifestError)."""
        return decode(cls, data, "manifest")


def decode(tp, value, where: str):
    """`value` (parsed JSON) as an instance of type `tp`, checked all the way down."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return decode(inner, value, where)
    if is_dataclass(tp):
        if not isinstance(value, dict):
            raise ManifestError(f"{where}: expected a table, got {type(value).__name__}")
        hints = typing.get_type_hints(tp)
        names = {f.name for f in fields(tp)}
        unknown = sorted(set(value) - names)
        if unknown:
            raise ManifestError(f"{where}: unknown field '{unknown[0]}'")
        kw = {}
        for f in fields(tp):
            if f.name in value:
                kw[f.name] = decode(hints[f.name], value[f.name], f"{where}.{f.name}")
            elif f.default is MISSING and f.default_factory is MISSING:
                raise ManifestError(f"{where}: missing field '{f.name}'")
        return tp(**kw)
    if origin is tuple:
        if not isinstance(value, list):
            raise ManifestError(f"{where}: expected a list, got {type(value).__name__}")
        return tuple(decode(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ManifestError(f"{where}: expected a table, got {type(value).__name__}")
        if not args:
            return value
        return {k: decode(args[1], v, f"{where}.{k}") for k, v in value.items()}
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ManifestError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp in (int, str, bool):
        if not isinstance(value, tp) or (tp is int and isinstance(value, bool)):
            raise ManifestError(f"{where}: expected {tp.__name__}, got {value!r}")
        return value
    raise TypeError(f"{where}: no decoder for {tp!r}")
