"""The model spec: the structural choices that define one generated model (the artefact key's input).

Only structure lives here (mode counts, layout, geometry, contact law, output points); every
physical value is a runtime parameter of the generated graph (docs/model.md). Lengths in m.
Defaults reproduce the default run (docs/model.md, "The default run"): 43 slabs of 6 m
(258 m of rail), 10 fasteners per slab at 0.6 m, 430 rail modes, 5 isolators per slab, four
type A cars.

The fastener layout of a slab is `slab.fastener_positions` (local x in m), either a list or
the name of a shipped layout (FASTENER_LAYOUTS): "uniform" (the default, 0.6 m apart) or
"table3" (Table 3's 0.625 m spacing, 0.375 m across each joint).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib


class SpecError(ValueError):
    """A model spec that cannot define a model; the message names the field and its value."""


@dataclass(frozen=True)
class RailSpec:
    """Rail: simply supported at both ends of the modelled length (Eq. 12 modes)."""
    n_modes: int = 430             # Ritz modes kept (Eq. 11)


#: The shipped fastener layouts of a 6 m slab: local positions (m) of its 10 fasteners.
#: "uniform": (i + 1/2) 0.6 m, the default (equally spaced along the whole rail, 0.6 m across
#: the joints too); "table3": Table 3's spacing of 0.625 m, 0.1875 + 0.625 i m, which leaves
#: 0.375 m across each joint (0.625 m does not divide a 6 m slab).
FASTENER_LAYOUTS = {
    "uniform": tuple(round(0.3 + 0.6 * i, 12) for i in range(10)),
    "table3": tuple(0.1875 + 0.625 * i for i in range(10)),
}

#: How the right-hand side's products with the rail modes are evaluated (the same numbers, to
#: round-off): "factored" (the default) — with the fasteners slab by slab
#: (generator/fasteners.py), with the wheels from blocked multiple-angle sines — or "dense",
#: the formulation before it, kept for comparison: the N × n_T matrix A = Phi^T S_f (and
#: Phi^T Phi for an uneven layout), the wheels' N × n_w sine matrix from 2N sines and cosines.
RAIL_PRODUCTS = ("factored", "dense")


@dataclass(frozen=True)
class SlabSpec:
    """Floating slabs: independent free–free beams, laid end to end from x = 0."""
    n_slabs: int = 43
    length: float = 6.0                                    # L_s (m)
    n_bending: int = 3                                     # free–free modes beyond bounce, pitch
    fasteners_per_slab: int = 10                           # at (i + 1/2) L_s / n, i.e. 0.6 m
    fastener_positions: tuple[float, ...] = ()             # local x (m); () = uniform, as above
    isolator_positions: tuple[float, ...] = (0.5, 1.75, 3.0, 4.25, 5.5)   # local x (m)


@dataclass(frozen=True)
class TrainSpec:
    """Cars of one type, coupled only through the track (Zhai's vertical model)."""
    n_cars: int = 4
    car_length: float = 22.8       # m, distance between the centres of consecutive cars
    bogie_spacing: float = 15.7    # m, 2 l_c
    wheelbase: float = 2.5         # m, 2 l_t
    n_moving_loads: int = 0        # constant point loads besides the cars (verification, load tests)


@dataclass(frozen=True)
class IrregularitySpec:
    """Knots of the cubic B-spline that carries the vertical profile eta(x) (m)."""
    knot_spacing: float = 0.02     # m; 5 knots per 0.1 m wavelength


@dataclass(frozen=True)
class OutputSpec:
    """Output points on the observed slab (default the middle slab), local x in m."""
    observed_slab: int = -1        # -1: the middle slab
    slab_points: tuple[float, ...] = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0)


@dataclass(frozen=True)
class ModelSpec:
    rail: RailSpec = field(default_factory=RailSpec)
    slab: SlabSpec = field(default_factory=SlabSpec)
    train: TrainSpec = field(default_factory=TrainSpec)
    irregularity: IrregularitySpec = field(default_factory=IrregularitySpec)
    output: OutputSpec = field(default_factory=OutputSpec)
    contact: str = "hertz"         # "hertz" (p = (dz/G)^1.5) or "linear" (p = k_H dz, tests)
    rail_products: str = "factored"   # RAIL_PRODUCTS: "factored" or "dense"

    # --- derived layout (not part of the hash: it follows from the fields above) ---
    @property
    def rail_length(self) -> float:
        return self.slab.n_slabs * self.slab.length

    @property
    def n_fasteners(self) -> int:
        return self.slab.n_slabs * self.slab.fasteners_per_slab

    @property
    def fastener_local(self) -> tuple[float, ...]:
        """Local positions (m) of the fasteners on each slab: slab.fastener_positions, or
        (i + 1/2) L_s / n when it is empty."""
        sl = self.slab
        if sl.fastener_positions:
            return tuple(sl.fastener_positions)
        d = self.fastener_spacing
        return tuple((i + 0.5) * d for i in range(sl.fasteners_per_slab))

    @property
    def fastener_spacing(self) -> float:
        """The mean fastener spacing L_s / n (m); the layout's shortest span is shortest_span."""
        return self.slab.length / self.slab.fasteners_per_slab

    @property
    def shortest_span(self) -> float:
        """The shortest distance (m) between neighbouring fasteners along the rail, across the
        slab joints included (0.6 m uniform, 0.375 m for "table3")."""
        x = np.asarray(self.fastener_local)
        gaps = list(np.diff(x))
        if self.slab.n_slabs > 1:
            gaps.append(self.slab.length - x[-1] + x[0])
        return float(min(gaps)) if gaps else float(self.slab.length)

    @property
    def uniform_fasteners(self) -> bool:
        """True if the fasteners are equally spaced along the whole rail at L_s / n, half a
        spacing from each slab end: then Phi^T Phi is diagonal (discrete orthogonality)."""
        d = self.fastener_spacing
        return bool(np.allclose(self.fastener_local, (np.arange(self.slab.fasteners_per_slab) + 0.5) * d,
                                rtol=0, atol=1e-12 * self.slab.length))

    @property
    def observed_slab(self) -> int:
        o = self.output.observed_slab
        return self.slab.n_slabs // 2 if o < 0 else o

    @property
    def n_wheels(self) -> int:
        return 4 * self.train.n_cars

    def structural(self) -> dict:
        """Canonical, JSON-ready dict of the structure: the only thing hashed into the key."""
        d = asdict(self)
        d["slab"]["isolator_positions"] = list(self.slab.isolator_positions)
        d["slab"]["fastener_positions"] = list(self.slab.fastener_positions)
        d["output"]["slab_points"] = list(self.output.slab_points)
        return d

    def wheel_offsets(self) -> list[float]:
        """Wheel positions relative to the first (front) wheel, m (≤ 0, front to back)."""
        t = self.train
        car = [0.0, -t.wheelbase, -t.bogie_spacing, -t.bogie_spacing - t.wheelbase]
        return [c - k * t.car_length for k in range(t.n_cars) for c in car]

    def train_span(self) -> float:
        """Distance from the first to the last wheel (m); 86.6 m for four type A cars."""
        return -min(self.wheel_offsets()) if self.train.n_cars else 0.0

    def modes_needed(self) -> int:
        """Rail modes for a half-wavelength down to the shortest fastener span (the spacing,
        for equally spaced fasteners): l_r / shortest_span, rounded up (to 1e-9, so that
        258 / 0.6 gives 430)."""
        return math.ceil(self.rail_length / self.shortest_span - 1e-9)


def _positive(name: str, value, integer: bool = False, allow_zero: bool = False) -> None:
    ok = isinstance(value, int) if integer else isinstance(value, (int, float))
    if not ok or isinstance(value, bool) or not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        kind = "an integer" if integer else "a number"
        rng = "≥ 0" if allow_zero else "> 0"
        raise SpecError(f"{name} = {value!r}: must be {kind} {rng}")


def validate(spec: ModelSpec) -> list[str]:
    """Raise SpecError for a spec that cannot define a model; return warnings for weak ones."""
    r, s, t = spec.rail, spec.slab, spec.train
    _positive("rail.n_modes", r.n_modes, integer=True)
    _positive("slab.n_slabs", s.n_slabs, integer=True)
    _positive("slab.length", s.length)
    _positive("slab.n_bending", s.n_bending, integer=True, allow_zero=True)
    _positive("slab.fasteners_per_slab", s.fasteners_per_slab, integer=True)
    if s.fastener_positions:
        if len(s.fastener_positions) != s.fasteners_per_slab:
            raise SpecError(f"slab.fastener_positions has {len(s.fastener_positions)} positions but "
                            f"slab.fasteners_per_slab = {s.fasteners_per_slab}: set it to "
                            f"{len(s.fastener_positions)}")
        for i, xf in enumerate(s.fastener_positions):
            if not 0.0 < xf < s.length:
                raise SpecError(f"slab.fastener_positions[{i}] = {xf!r} m: outside the slab "
                                f"(0, {s.length}) m")
        if any(b <= a for a, b in zip(s.fastener_positions, s.fastener_positions[1:])):
            raise SpecError(f"slab.fastener_positions = {list(s.fastener_positions)}: must "
                            f"increase along the slab")
    if spec.rail_products not in RAIL_PRODUCTS:
        raise SpecError(f"rail_products = {spec.rail_products!r}: must be one of "
                        f"{', '.join(repr(n) for n in RAIL_PRODUCTS)}")
    if not s.isolator_positions:
        raise SpecError("slab.isolator_positions is empty: a slab needs at least one isolator")
    for i, xg in enumerate(s.isolator_positions):
        if not (isinstance(xg, (int, float)) and 0.0 <= xg <= s.length):
            raise SpecError(f"slab.isolator_positions[{i}] = {xg!r} m: outside the slab [0, {s.length}] m")
    _positive("train.n_cars", t.n_cars, integer=True, allow_zero=True)
    _positive("train.n_moving_loads", t.n_moving_loads, integer=True, allow_zero=True)
    if t.n_cars == 0 and t.n_moving_loads == 0:
        raise SpecError("train: n_cars = 0 and n_moving_loads = 0: nothing loads the track")
    for name in ("car_length", "bogie_spacing", "wheelbase"):
        _positive(f"train.{name}", getattr(t, name))
    if t.wheelbase >= t.bogie_spacing:
        raise SpecError(f"train.wheelbase = {t.wheelbase} m: must be < bogie_spacing = {t.bogie_spacing} m")
    if t.bogie_spacing + t.wheelbase > t.car_length:
        raise SpecError(f"train.bogie_spacing + wheelbase = {t.bogie_spacing + t.wheelbase} m: "
                        f"longer than car_length = {t.car_length} m")
    if t.n_cars and spec.train_span() >= spec.rail_length:
        raise SpecError(f"the train is longer than the track: its wheels span "
                        f"{spec.train_span():.1f} m, the modelled rail is {spec.rail_length:.1f} "
                        f"m (slab.n_slabs x slab.length); raise slab.n_slabs or lower "
                        f"train.n_cars")
    _positive("irregularity.knot_spacing", spec.irregularity.knot_spacing)
    if spec.contact not in ("hertz", "linear"):
        raise SpecError(f"contact = {spec.contact!r}: must be 'hertz' or 'linear'")
    if not -1 <= spec.output.observed_slab < s.n_slabs:
        raise SpecError(f"output.observed_slab = {spec.output.observed_slab}: must be -1 (middle) "
                        f"or in [0, {s.n_slabs - 1}]")
    for i, xo in enumerate(spec.output.slab_points):
        if not 0.0 <= xo <= s.length:
            raise SpecError(f"output.slab_points[{i}] = {xo} m: outside the slab [0, {s.length}] m")
    notes = []
    if r.n_modes < spec.modes_needed():
        notes.append(f"rail.n_modes = {r.n_modes} resolves half-wavelengths down to "
                     f"{spec.rail_length / r.n_modes:.3f} m, longer than the shortest fastener "
                     f"span {spec.shortest_span:.3f} m: {spec.modes_needed()} modes are needed")
    if r.n_modes > spec.n_fasteners and spec.uniform_fasteners:
        notes.append(f"rail.n_modes = {r.n_modes} exceeds the {spec.n_fasteners} fasteners: modes "
                     f"above it alias at the fasteners (the rail–fastener block is no longer diagonal)")
    return notes


def check(spec: ModelSpec) -> ModelSpec:
    """Validate, emit the warnings, and return the spec."""
    for note in validate(spec):
        warnings.warn(note, stacklevel=2)
    return spec


@dataclass(frozen=True)
class RunSpec:
    """A run over a model: not structural (speed and start are parameters), validated against it."""
    speed: float = 80 / 3.6        # v (m/s)
    duration: float = 6.5          # s
    x_front0: float | None = None  # first wheel at t = 0 (m); None: last wheel at `margin`
    margin: float = 10.0           # m, least distance of every wheel from the rail ends


def run_start(model: ModelSpec, run: RunSpec) -> float:
    """First-wheel position at t = 0 (m), default: the last wheel `margin` from the rail start."""
    return run.x_front0 if run.x_front0 is not None else run.margin + model.train_span()


def validate_run(model: ModelSpec, run: RunSpec) -> None:
    """Refuse a run whose wheels would come closer than `margin` to the rail ends."""
    _positive("run.speed", run.speed, allow_zero=True)
    _positive("run.duration", run.duration)
    x0 = run_start(model, run)
    back = x0 - model.train_span()
    front_end = x0 + run.speed * run.duration
    lo, hi = run.margin, model.rail_length - run.margin
    if back < lo or front_end > hi:
        longest = (f" (at {run.speed * 3.6:g} km/h at most {(hi - x0) / run.speed:.2f} s)"
                   if back >= lo and run.speed > 0 and hi > x0 else "")
        raise SpecError(
            f"wheels leave the modelled rail: they span [{back:.1f}, {front_end:.1f}] m during the "
            f"run but must stay within [{lo:.1f}, {hi:.1f}] m (rail {model.rail_length:.1f} m, "
            f"margin {run.margin} m); lengthen the track (slab.n_slabs) or shorten the "
            f"run{longest}")


_SECTIONS = {"rail": RailSpec, "slab": SlabSpec, "train": TrainSpec,
             "irregularity": IrregularitySpec, "output": OutputSpec}


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _field_value(name: str, value, default):
    """A spec field's value of the type its default has (int, float or a list of numbers);
    the ranges are validate()'s. A wrong type is a SpecError naming the field, never a
    TypeError later."""
    if isinstance(default, tuple):
        if not (isinstance(value, (list, tuple)) and all(_is_number(x) for x in value)):
            raise SpecError(f"{name} = {value!r}: must be a list of numbers")
        return tuple(value)
    if isinstance(default, bool) or not isinstance(default, (int, float)):
        return value
    if isinstance(default, int) and not (isinstance(value, int) and not isinstance(value, bool)):
        raise SpecError(f"{name} = {value!r}: must be an integer")
    if isinstance(default, float) and not _is_number(value):
        raise SpecError(f"{name} = {value!r}: must be a number")
    return value


def layout_positions(name: str) -> tuple[float, ...]:
    """The local fastener positions (m) of a named layout (FASTENER_LAYOUTS)."""
    if name not in FASTENER_LAYOUTS:
        raise SpecError(f"slab.fastener_positions = {name!r}: not a shipped layout (known: "
                        f"{', '.join(FASTENER_LAYOUTS)}; or give a list of positions in m)")
    return FASTENER_LAYOUTS[name]


def from_dict(d: dict) -> ModelSpec:
    """Build a ModelSpec from nested dicts (e.g. TOML); unknown keys and wrong types are errors."""
    if not isinstance(d, dict):
        raise SpecError(f"model spec = {d!r}: must be a table of spec sections "
                        f"({', '.join([*_SECTIONS, 'contact'])})")
    spec = ModelSpec()
    for key, value in d.items():
        if key == "contact":
            if not isinstance(value, str):
                raise SpecError(f"contact = {value!r}: must be 'hertz' or 'linear'")
            spec = replace(spec, contact=value)
            continue
        if key == "rail_products":
            if not isinstance(value, str):
                raise SpecError(f"rail_products = {value!r}: must be one of "
                                f"{', '.join(repr(n) for n in RAIL_PRODUCTS)}")
            spec = replace(spec, rail_products=value)
            continue
        if key not in _SECTIONS:
            raise SpecError(f"unknown spec section '{key}' (known: {', '.join([*_SECTIONS, 'contact', 'rail_products'])})")
        cls = _SECTIONS[key]
        defaults = {f.name: getattr(cls(), f.name) for f in fields(cls)}
        if not isinstance(value, dict):
            raise SpecError(f"spec section '{key}' = {value!r}: must be a table")
        for k in value:
            if k not in defaults:
                raise SpecError(f"unknown field '{key}.{k}' (known: {', '.join(sorted(defaults))})")
        if key == "slab" and isinstance(value.get("fastener_positions"), str):
            value = {**value, "fastener_positions": layout_positions(value["fastener_positions"])}
        vals = {k: _field_value(f"{key}.{k}", v, defaults[k]) for k, v in value.items()}
        spec = replace(spec, **{key: replace(getattr(spec, key), **vals)})
    return spec


def spec_tables(d: dict, origin: str) -> dict:
    """The spec tables of a parsed spec file: its [model] table if it has one (then nothing
    else may stand beside it), else its top level ([rail], [slab], ..., contact)."""
    if "model" not in d:
        return d
    for key in d:
        if key != "model":
            raise SpecError(f"{origin}: unknown top-level key '{key}' beside [model] (a spec "
                            f"file holds either [model.*] tables or, without [model], the "
                            f"sections {', '.join([*_SECTIONS, 'contact'])})")
    return d["model"]


def load_toml(path: str | Path) -> ModelSpec:
    """Read a model spec from TOML ([rail], [slab], [train], [irregularity], [output], contact)."""
    try:
        with open(path, "rb") as f:
            d = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: malformed TOML ({exc})") from None
    except UnicodeDecodeError:
        raise SpecError(f"{path}: not UTF-8 text") from None
    return from_dict(spec_tables(d, f"file {str(path)!r}"))
