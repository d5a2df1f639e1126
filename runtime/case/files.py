"""Case definitions for `fstdyn simulate` / `fstdyn compare`: shipped names and TOML case files.

A CASE is a shipped isolator group (Table 4: case1..case5, or any name or alias of
runtime/data/groups.toml) or a TOML case file. Every table of a case file is optional except
[isolator]; units are in the key names and converted to SI here, once:

    name = "my-design"          # optional: results folder name (default: the file's stem)

    [isolator]                  # required: the QZS law's parameters (alpha = 0: steel spring)
    Kv_kN_per_mm = 15.0         # > 0
    alpha = 0.8                 # >= 0
    L_mm = 10.0                 # > 0   (may be left out when alpha = 0)
    l_hat = 0.6                 # 0 < l_hat < 1 (may be left out when alpha = 0)

    [model.rail]                # model spec tables, as in `fstdyn generate SPEC.toml`
    n_modes = 130               # ([model.slab], [model.train], [model.output], ...)

    [run]
    speed_kmh = 80.0            # > 0
    duration_s = 6.5            # > 0
                                # (margin_m: optimisation files only)

    [irregularity]              # FRA class sample ...
    class = 5                   # 1..6
    seed = 1981                 # integer >= 0
    band_m = [0.1, 30.0]        # shortest, longest wavelength
    k = 0.25                    # PSD factor
    # profile = "measured.csv"  # ... or a measured profile (relative to this file)

    [integrator]
    method = "zhai"             # cvodes | idas | zhai
    rtol = 1e-4
    atol = 1e-9
    atol_v = 1e-6               # m/s, IDAS velocity tolerance
    dt = 1e-4                   # s, Zhai step (left out: the model's stable step)
    dt_out = 5e-4               # s, output step (<= 5e-4: >= 2 kHz)

    [parameters]                # SI overrides of runtime/data/track.toml, by name
    Cv = 2400.0
    zeta_s = 0.02

Command-line flags override the file; `--spec` tables override the file's [model].

The tables [isolator], [model], [run], [irregularity], [integrator] and [parameters] have one
reader each here (read_isolator, read_model, read_run, ...), shared by case files, sweep files
(runtime/study/sweep.py) and optimisation files (runtime/optimize/files.py): the same bad value
gets the same one-line message whichever file it is in. A key of a table's schema that a kind
of file cannot use is refused by that file's reader with a line saying where it belongs.
"""
from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

from fstdyn.generated import spec as model_spec
from fstdyn.runtime.case.config import CaseConfig
from fstdyn.runtime.core import groups, integrate, irregularity
from fstdyn.runtime.core.groups import KN_PER_MM, MM
from fstdyn.runtime.core.isolator import PARAMETERS
from fstdyn.runtime.core.model import default_values
from fstdyn.runtime.errors import FileInputError, InputError

#: Finest output step: accelerations are stored at >= 2 kHz for the bands up to 200 Hz.
MAX_DT_OUT = 5e-4

_TOP = ("name", "isolator", "model", "run", "irregularity", "integrator", "parameters")
#: The keys of each shared table (one schema for every kind of file).
ISOLATOR_KEYS = ("Kv_kN_per_mm", "alpha", "L_mm", "l_hat")
RUN_KEYS = ("speed_kmh", "duration_s", "margin_m")
IRREGULARITY_KEYS = ("class", "seed", "band_m", "k", "profile")
INTEGRATOR_KEYS = ("method", "rtol", "atol", "atol_v", "dt", "dt_out")
#: Where a key a case or sweep file cannot use belongs instead.
MARGIN_ONLY = (f"only in an optimisation file (case and sweep runs keep a "
               f"{model_spec.RunSpec().margin:g} m margin)")
# physical parameters settable under [parameters], and where the others are set instead
_ELSEWHERE = {
    **{n: f"[isolator] {u} in a case file, [design] {u} in an optimisation file"
       for n, u in (("Kv", "Kv_kN_per_mm"), ("alpha", "alpha"), ("L", "L_mm"),
                    ("l_hat", "l_hat"))},
    "v": "[run] speed_kmh", "contact": "[parameters] wheel_radius"}
#: The isolator law's range of each parameter, in user units (as groups.make_group checks it).
ISOLATOR_RULES = {"Kv_kN_per_mm": ("Kv_kN_per_mm > 0 kN/mm", lambda v: v > 0),
                  "alpha": ("alpha >= 0 (0 = linear spring)", lambda v: v >= 0),
                  "L_mm": ("L_mm > 0 mm", lambda v: v > 0),
                  "l_hat": ("0 < l_hat < 1 (open interval)", lambda v: 0 < v < 1)}

#: Plausibility: the values beyond which a physical input is refused as a unit mistake rather
#: than computed (docs/user-guide.md, "Plausible inputs", says where each bound comes from):
#: name -> (least, largest, the mistake it most likely is).
PLAUSIBLE = {
    "Kv_kN_per_mm": (0.01, 1000.0, "a stiffness in N/m or kN/m where kN/mm is asked"),
    "L_mm": (0.1, 1000.0, "a length in m where mm is asked, or in µm"),
    "speed_kmh": (1.0, 600.0, "a speed in m/s or km/h mistyped; no wheel-rail vehicle "
                              "has run faster than 575 km/h"),
}


#: Legal and computed, but beyond the usual: a note says so (name -> (least, largest, why)).
USUAL = {
    "Kv_kN_per_mm": (1.0, 100.0, "steel-spring isolators of floating slab tracks are a few to "
                                 "a few tens of kN/mm"),
    "L_mm": (2.0, 100.0, "the negative-stiffness elements of Table 4 are 10 mm long"),
    "speed_kmh": (10.0, 350.0, "no scheduled service runs faster than 350 km/h"),
    "rtol": (1e-8, 1e-3, "CVODES and IDAS meet the accuracy bounds of docs/integrators.md at "
                         "the default 1e-4, and were measured to 1e-3"),
}
_UNITS = {"Kv_kN_per_mm": "kN/mm", "L_mm": "mm", "speed_kmh": "km/h", "rtol": ""}


def unusual(values: dict) -> list[str]:
    """Notes on values (user units, keys of USUAL) outside the usual ranges."""
    out = []
    for key, v in values.items():
        lo, hi, why = USUAL[key]
        unit = f" {_UNITS[key]}" if _UNITS[key] else ""
        if v is not None and not lo <= v <= hi:
            out.append(f"{key} = {v:g}{unit} is outside the usual {lo:g}-{hi:g}{unit} ({why}): "
                       f"computed as given")
    return out


def profile_coverage(path, spec: model_spec.ModelSpec, run: model_spec.RunSpec,
                     label: str = "profile") -> list[str]:
    """Notes on a measured profile that covers only part of the wheels' path (the irregularity
    is 0 outside it); InputError if it misses the path altogether."""
    xs, _ = irregularity.load_csv(path)
    x0 = model_spec.run_start(spec, run)
    back, front = x0 - spec.train_span(), x0 + run.speed * run.duration
    lo, hi = max(back, float(xs[0])), min(front, float(xs[-1]))
    if hi <= lo:
        raise InputError(label, str(path), f"a profile over the wheels' path, {back:.1f}-"
                         f"{front:.1f} m along the rail (it covers {xs[0]:.1f}-{xs[-1]:.1f} m: "
                         "the run would see no irregularity; x is in m unless the header says "
                         "otherwise)")
    share = (hi - lo) / max(front - back, 1e-12)
    if share < 0.999:
        return [f"the profile {str(path)!r} covers {xs[0]:.1f}-{xs[-1]:.1f} m, {100 * share:.0f} "
                f"% of the wheels' path {back:.1f}-{front:.1f} m; elsewhere the irregularity "
                "is 0"]
    return []


def plausible(key: str, v: float, label: str, where: str | None = None) -> float:
    """`v` if within PLAUSIBLE[key]; else InputError naming the range and the likely mistake."""
    lo, hi, mistake = PLAUSIBLE[key]
    if not lo <= v <= hi:
        unit = {"Kv_kN_per_mm": " kN/mm", "L_mm": " mm", "speed_kmh": " km/h"}[key]
        raise InputError(label, v, f"{lo:g}{unit} <= {label} <= {hi:g}{unit} (a plausible "
                         f"value: is it {mistake}?)", where)
    return v


def parameter_names() -> list[str]:
    names = [k for k in default_values() if k not in _ELSEWHERE]
    return sorted(names + ["wheel_radius"])


@dataclass
class Settings:
    """A case's settings in user units, before defaults: None means not set."""
    name: str
    source: str = ""
    group: str | None = None                # shipped group name
    isolator: dict | None = None            # SI {Kv, alpha, L, l_hat}
    model: dict = field(default_factory=dict)
    speed_kmh: float | None = None
    duration_s: float | None = None
    track_class: int | None = None
    seed: int | None = None
    band_m: tuple | None = None
    k: float | None = None
    profile: str | None = None
    integrator: dict = field(default_factory=dict)
    parameters: dict = field(default_factory=dict)
    origin: str = ""                        # for messages
    notes: tuple = ()                       # what the command line changed, to show the user


# ------------------------------------------------------------------------------ checks
def positive(name: str, value, where: str | None = None, unit: str = "") -> float:
    u = f" {unit}" if unit else ""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(name, value, f"a number > 0{u}", where)
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise InputError(name, v, f"{name} > 0{u} (finite)", where)
    return v


def same_distance_duration(duration: float, speed: float, new_speed: float) -> float:
    """The simulated time (s) that covers the travel distance of `duration` (s) at `speed` at
    `new_speed` instead (the speeds in the same unit): a run at another speed keeps the track
    it runs over and its analysis window.

    >>> same_distance_duration(6.5, 80.0, 100.0)
    5.2
    """
    return duration * speed / new_speed


def speed_kmh(name: str, value, where: str | None = None) -> float:
    """A train speed in km/h: a positive number within the plausible range."""
    return plausible("speed_kmh", positive(name, value, where, "km/h"), name, where)


def track_class(name: str, value, where: str | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value not in irregularity.A_V_CM2:
        whole = isinstance(value, float) and value.is_integer()      # 5.0: TOML's float
        raise InputError(name, value, "one of the FRA track classes 1, 2, 3, 4, 5, 6"
                         + (f", written as an integer ({int(value)}, not {value!r})" if whole else ""),
                         where)
    return int(value)


def seed(name: str, value, where: str | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise InputError(name, value, "an integer >= 0", where)
    return int(value)


def band(name: str, value, where: str | None = None) -> tuple[float, float]:
    """A wavelength band [shortest, longest] in m, 0 < shortest < longest."""
    b = list(value) if isinstance(value, (list, tuple)) else value
    ok = (isinstance(b, list) and len(b) == 2
          and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in b)
          and all(math.isfinite(x) for x in b) and 0 < b[0] < b[1])
    if not ok:
        raise InputError(name, value, "[shortest, longest] wavelength in m, "
                         "0 < shortest < longest", where)
    return (float(b[0]), float(b[1]))


def method(name: str, value, where: str | None = None) -> str:
    """An integrator's name, in any case (IDAS, Zhai)."""
    key = value.lower() if isinstance(value, str) else value
    if key not in integrate.METHODS:
        raise InputError(name, value, f"one of {', '.join(integrate.METHODS)}", where)
    return key


def non_negative(name: str, value, where: str | None = None, unit: str = "") -> float:
    u = f" {unit}" if unit else ""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(name, value, f"a number >= 0{u}", where)
    v = float(value)
    if not (math.isfinite(v) and v >= 0):
        raise InputError(name, v, f"{name} >= 0{u} (finite)", where)
    return v


def output_step(name: str, value, where: str | None = None) -> float:
    """The output step dt_out in s: > 0 and fine enough for the 1/3-octave bands."""
    v = positive(name, value, where, "s")
    if v > MAX_DT_OUT * (1 + 1e-9):
        raise InputError(name, v, f"0 < dt_out <= {MAX_DT_OUT:g} s (accelerations are stored "
                         "at >= 2 kHz for the 1/3-octave bands up to 200 Hz)", where)
    return v


def isolator_value(key: str, value, where: str | None = None, label: str | None = None) -> float:
    """An isolator parameter in user units (`key` one of ISOLATOR_KEYS) within the law's range;
    `label` names it in the message (default: the key)."""
    rule, ok = ISOLATOR_RULES[key]
    label = label or key
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(label, value, f"a number, {rule}", where)
    v = float(value)
    if not (math.isfinite(v) and ok(v)):
        raise InputError(label, v, rule, where)
    return plausible(key, v, label, where) if key in PLAUSIBLE else v


def parameter_value(name: str, value, where: str, label: str | None = None,
                    plausible_only: bool = True) -> float:
    """A physical parameter in SI: finite; >= 0 for dampings and damping ratios, else > 0; and,
    with plausible_only, within PARAMETER_FACTOR of its default (the typed inputs: case files,
    sweeps); `label` names it in the message (default: [parameters] name)."""
    label = label or f"[parameters] {name}"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(label, value, "a finite number (SI units)", where)
    v = float(value)
    damping = name.startswith(("C_", "Cv", "zeta"))
    if damping:
        if v < 0:
            raise InputError(label, v, f"{name} >= 0 (SI units)", where)
    elif v <= 0:
        raise InputError(label, v, f"{name} > 0 (SI units)", where)
    d = default_values().get(name, 0.0)
    if plausible_only and name.startswith("zeta") and v > 1:
        raise InputError(label, v, f"0 <= {name} <= 1 (a damping ratio: 0.02 for 2 %)", where)
    if (plausible_only and d > 0 and not (damping and v == 0)
            and not d / PARAMETER_FACTOR <= v <= d * PARAMETER_FACTOR):
        raise InputError(label, v, f"{'0 or ' if damping else ''}{d / PARAMETER_FACTOR:.4g} <= "
                         f"{name} <= {d * PARAMETER_FACTOR:.4g} (SI units: within "
                         f"{PARAMETER_FACTOR:g} times the default {d:g}; is it in another unit, "
                         f"t for kg, kN for N, GPa for Pa?)", where)
    return v


#: [parameters] values are refused beyond this factor of their default (a unit slip is 1000) and
#: noted beyond USUAL_FACTOR of it.
PARAMETER_FACTOR = 300.0
USUAL_FACTOR = 10.0


def unusual_parameters(values: dict) -> list[str]:
    """Notes on [parameters] values (SI) more than USUAL_FACTOR from their defaults."""
    out = []
    for name, v in values.items():
        d = default_values().get(name, 0.0)
        if d > 0 and v > 0 and not d / USUAL_FACTOR <= v <= d * USUAL_FACTOR:
            out.append(f"[parameters] {name} = {v:g} is {v / d:.3g} times its default {d:g} (SI "
                       f"units): computed as given")
    return out


def check_table(label: str, t, allowed, where: str | None) -> dict:
    """`t` as a table whose keys are among `allowed`; else InputError naming `label`."""
    if not isinstance(t, dict):
        raise InputError(label, t, "a table", where)
    for k in t:
        if k not in allowed:
            raise InputError(f"{label} key", k, f"one of {', '.join(allowed)}", where)
    return t


def toml_table(d, key: str, allowed, where: str) -> dict:
    """Table `key` of a parsed TOML dict (empty if absent); wrong type or unknown keys → InputError."""
    return check_table(f"[{key}]", d.get(key, {}), allowed, where)


def refuse(t, label: str, keys, allowed: str, where: str | None) -> None:
    """InputError for the first of `keys` in table `t`: keys of the table's shared schema that
    this kind of file cannot use (`allowed` says where they belong)."""
    if isinstance(t, dict):
        for k in keys:
            if k in t:
                raise InputError(f"{label} {k}", t[k], allowed, where)


def safe_name(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9._+-]+", "_", name).strip("._")
    return s or "case"


# ------------------------------------------------------------------------------ reading
read_toml = groups.read_toml


def read_named(path, top_keys) -> tuple[dict, str, str]:
    """A user TOML file whose top-level keys must be among `top_keys`: (dict, where, name),
    name from its `name` key or the file's stem."""
    p = Path(path)
    d = read_toml(p)
    where = f"file {str(p)!r}"
    for k in d:
        if k not in top_keys:
            raise InputError("top-level key", k, f"one of {', '.join(top_keys)}", where)
    name = d.get("name", p.stem)
    if not isinstance(name, str) or not name.strip():
        raise InputError("name", name, "a non-empty string", where)
    return d, where, name


# ------------------------------------------------------------------------------ tables
def read_isolator(table, where: str) -> dict:
    """[isolator]: the QZS law's parameters (user units) → SI {Kv, alpha, L, l_hat}; L_mm and
    l_hat may be left out when alpha = 0."""
    t = check_table("[isolator]", table, ISOLATOR_KEYS, where)
    v = {k: isolator_value(k, x, where, f"[isolator] {k}") for k, x in t.items()}
    labels = {"Kv": "[isolator] Kv_kN_per_mm", "alpha": "[isolator] alpha",
              "L": "[isolator] L_mm", "l_hat": "[isolator] l_hat"}
    g = groups.make_group("isolator", v.get("Kv_kN_per_mm"), v.get("alpha"), v.get("L_mm"),
                          v.get("l_hat"), where=where, labels=labels)
    return {"Kv": g.Kv, "alpha": g.alpha, "L": g.L, "l_hat": g.l_hat}


def read_model(table, where: str, label: str = "[model]") -> dict:
    """[model]: model spec tables ([model.rail], ...), checked for unknown keys and types (a
    SpecError naming the field and the file); the ranges are checked on the merged spec."""
    if not isinstance(table, dict):
        raise InputError(label, table, "a table of model spec tables ([model.rail], "
                         "[model.slab], ...)", where)
    try:
        model_spec.from_dict(table)
    except model_spec.SpecError as exc:
        raise model_spec.SpecError(f"{exc} ({label} in {where})") from None
    return table


def read_run(table, where: str) -> dict:
    """[run] → {speed_kmh (km/h), duration_s (s), margin_m (m)}, the keys given, validated."""
    t = check_table("[run]", table, RUN_KEYS, where)
    out = {}
    if "speed_kmh" in t:
        out["speed_kmh"] = speed_kmh("[run] speed_kmh", t["speed_kmh"], where)
    if "duration_s" in t:
        out["duration_s"] = positive("[run] duration_s", t["duration_s"], where, "s")
    if "margin_m" in t:
        out["margin_m"] = non_negative("[run] margin_m", t["margin_m"], where, "m")
    return out


def read_irregularity(table, where: str, folder=None) -> dict:
    """[irregularity] → Settings' {track_class, seed, band_m (m), k, profile}, the keys given;
    a relative profile path is taken from `folder` (the file's)."""
    t = check_table("[irregularity]", table, IRREGULARITY_KEYS, where)
    out = {}
    if "class" in t:
        out["track_class"] = track_class("[irregularity] class", t["class"], where)
    if "seed" in t:
        out["seed"] = seed("[irregularity] seed", t["seed"], where)
    if "band_m" in t:
        out["band_m"] = band("[irregularity] band_m", t["band_m"], where)
    if "k" in t:
        out["k"] = positive("[irregularity] k", t["k"], where)
    if "profile" in t:
        prof = t["profile"]
        if not isinstance(prof, str) or not prof.strip():
            raise InputError("[irregularity] profile", prof, "a CSV file path", where)
        if any(k in t for k in ("class", "seed", "band_m", "k")):
            raise InputError("[irregularity] profile", prof, "either a measured profile or "
                             "class/seed/band_m/k, not both", where)
        path = Path(prof)
        out["profile"] = str(path if path.is_absolute() or folder is None else Path(folder) / path)
    return out


def read_integrator(table, where: str) -> dict:
    """[integrator] → {method, rtol, atol, atol_v (m/s), dt (s), dt_out (s)}, the keys given."""
    t = check_table("[integrator]", table, INTEGRATOR_KEYS, where)
    out = {}
    for k, v in t.items():
        label = f"[integrator] {k}"
        if k == "method":
            out[k] = method(label, v, where)
        elif k == "dt_out":
            out[k] = output_step(label, v, where)
        else:
            out[k] = positive(label, v, where, "s" if k == "dt" else "m/s" if k == "atol_v" else "")
    return out


def read_parameters(table, where: str) -> dict:
    """[parameters] → SI overrides of runtime/data/track.toml by name (parameter_names())."""
    known = tuple(parameter_names())
    if isinstance(table, dict):
        for k in table:
            if k in _ELSEWHERE:
                raise InputError("[parameters] key", k, f"set it as {_ELSEWHERE[k]}", where)
    t = check_table("[parameters]", table, known, where)
    return {k: parameter_value(k, v, where) for k, v in t.items()}


# ------------------------------------------------------------------------------ case files
def from_file(path) -> Settings:
    """The settings of a TOML case file (validated, user units; isolator in SI)."""
    p = Path(path)
    d, where, name = read_named(p, _TOP)
    if "isolator" not in d:
        raise InputError("[isolator]", groups.MISSING, "a table with Kv_kN_per_mm, alpha "
                         "(and L_mm, l_hat when alpha > 0)", where)
    s = Settings(name=safe_name(name), source=f"case file {p}",
                 isolator=read_isolator(d["isolator"], where), origin=where)
    s.model = read_model(d.get("model", {}), where)
    refuse(d.get("run"), "[run]", ("margin_m",), MARGIN_ONLY, where)
    run = read_run(d.get("run", {}), where)
    s.speed_kmh, s.duration_s = run.get("speed_kmh"), run.get("duration_s")
    for k, v in read_irregularity(d.get("irregularity", {}), where, p.parent).items():
        setattr(s, k, v)
    s.integrator = read_integrator(d.get("integrator", {}), where)
    s.parameters = read_parameters(d.get("parameters", {}), where)
    return s


def from_name(name: str) -> Settings:
    """The settings of a shipped group (InputError naming the known ones if unknown)."""
    g = groups.shipped().get(name)
    return Settings(name=g.name, source=g.source, group=g.name, origin=f"shipped group {g.name!r}")


def resolve(case: str) -> Settings:
    """A CASE argument: a TOML case file (an existing file or a name ending in .toml), else a
    shipped group name or alias."""
    p = Path(case)
    if case.lower().endswith(".toml") or p.is_file():
        if not p.is_file():
            raise FileInputError(p, "no such case file")
        return from_file(p)
    try:
        return from_name(case)
    except InputError:
        known = ", ".join(f"case{i}" for i in range(1, 6))
        raise InputError("CASE", case, f"a Table 4 case ({known}), another shipped group name "
                         f"or alias (T1-1 ... T1-10, T4-1 ... T4-5), or a TOML case file") from None


#: The reduced model and run (--reduced, Case.reduced): one car over 13 slabs (78 m), 130 rail
#: modes, 1.75 s: the wheels stay on the modelled rail, the observed slab is passed
REDUCED = {"n_modes": 130, "n_slabs": 13, "n_cars": 1, "duration_s": 1.75}
REDUCED_MODEL = {"rail": {"n_modes": REDUCED["n_modes"]}, "slab": {"n_slabs": REDUCED["n_slabs"]},
                 "train": {"n_cars": REDUCED["n_cars"]}}


def apply_flags(s: Settings, args) -> Settings:
    """Command-line flags on top of the file's settings (validated)."""
    s = replace(s, model=dict(s.model), integrator=dict(s.integrator),
                parameters=dict(s.parameters))
    if getattr(args, "reduced", False):
        replaced = [f"[model.{t}] {k} = {s.model[t][k]!r}" for t, keys in REDUCED_MODEL.items()
                    for k in keys if k in s.model.get(t, {})]
        if s.duration_s is not None and s.duration_s != REDUCED["duration_s"]:
            replaced.append(f"[run] duration_s = {s.duration_s:g}")
        if replaced:
            s.notes += (f"--reduced replaces the file's {', '.join(replaced)} (the reduced "
                        f"model: {REDUCED['n_modes']} rail modes, {REDUCED['n_slabs']} slabs, "
                        f"{REDUCED['n_cars']} car, {REDUCED['duration_s']:g} s)",)
        s.model = merge_tables(s.model, REDUCED_MODEL)
        s.duration_s = REDUCED["duration_s"]
    default_kmh = model_spec.RunSpec().speed * 3.6
    if getattr(args, "speed", None) is not None:
        was = s.speed_kmh if s.speed_kmh is not None else default_kmh
        s.speed_kmh = speed_kmh("--speed", args.speed)
        if (s.duration_s is not None and getattr(args, "duration", None) is None
                and not getattr(args, "reduced", False)):      # the file's run, at that speed
            old = s.duration_s
            s.duration_s = same_distance_duration(old, was, s.speed_kmh)
            s.notes += (f"--speed {s.speed_kmh:g} km/h: the run covers the file's distance, "
                        f"{s.duration_s:.4g} s instead of its duration_s = {old:g} s at "
                        f"{was:g} km/h (--duration sets it)",)
    if getattr(args, "reduced", False) and s.speed_kmh is not None:   # its run, at that speed
        s.duration_s = same_distance_duration(REDUCED["duration_s"], default_kmh, s.speed_kmh)
    if getattr(args, "duration", None) is not None:
        s.duration_s = positive("--duration", args.duration, unit="s")
    cls, sd, prof = getattr(args, "track_class", None), getattr(args, "seed", None), \
        getattr(args, "profile", None)
    if prof is not None and (cls is not None or sd is not None):
        raise InputError("--profile", prof, "either --profile or --class/--seed, not both")
    if cls is not None:
        s.track_class, s.profile = track_class("--class", cls), None
    if sd is not None:
        s.seed, s.profile = seed("--seed", sd), None
    if prof is not None:
        s.profile = prof
        s.track_class = s.seed = s.band_m = s.k = None
    if getattr(args, "method", None) is not None:
        s.integrator["method"] = method("--method", args.method)
    for flag, key in (("rtol", "rtol"), ("atol", "atol"), ("atol_v", "atol_v"), ("dt", "dt"),
                      ("dt_out", "dt_out")):
        v = getattr(args, flag, None)
        if v is not None:
            s.integrator[key] = positive("--" + flag.replace("_", "-"), v,
                                         unit="s" if key.startswith("dt") else "")
    spec_file = getattr(args, "spec", None)
    if spec_file is not None:
        where = f"file {str(spec_file)!r}"
        tables = model_spec.spec_tables(read_toml(spec_file), where)
        s.model = merge_tables(s.model, read_model(tables, where, "--spec"))
    return s


def merge_tables(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = merge_tables(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def build_spec(model: dict) -> tuple[model_spec.ModelSpec, list[str]]:
    """A validated ModelSpec from [model] tables, and its notes (weak-spec warnings)."""
    spec = model_spec.from_dict(model)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model_spec.check(spec)
    return spec, [str(w.message) for w in caught]


def to_config(s: Settings, progress: bool = True) -> tuple[CaseConfig, list[str]]:
    """The CaseConfig of validated settings (defaults filled in) and notes to show the user."""
    spec, notes = build_spec(s.model)
    notes = list(s.notes) + list(notes)
    run = model_spec.RunSpec()
    if s.speed_kmh is not None:           # without a duration: the default run's distance
        run = replace(run, speed=s.speed_kmh / 3.6,
                      duration=same_distance_duration(run.duration, run.speed, s.speed_kmh / 3.6))
    if s.duration_s is not None:
        run = replace(run, duration=s.duration_s)
    base = integrate.Options()
    opt = replace(base, **s.integrator, progress=progress)
    output_step("dt_out", opt.dt_out)
    try:
        opt.check()
    except InputError as exc:
        raise InputError(f"[integrator] {exc.parameter}", exc.value, exc.allowed) from None
    if s.profile is not None:                     # a bad profile fails here, before any work
        notes += profile_coverage(s.profile, spec, run)
    usual = {"speed_kmh": run.speed * 3.6}
    if opt.method != "zhai":                      # Zhai's step is not set by a tolerance
        usual["rtol"] = opt.rtol
    if s.isolator is not None:                    # a shipped group is usual by definition
        usual.update(Kv_kN_per_mm=s.isolator["Kv"] / KN_PER_MM, L_mm=s.isolator["L"] / MM)
    notes += unusual(usual) + unusual_parameters(s.parameters)
    # the isolator settled in SI here, once: a shipped group is not looked up again per use
    iso = s.isolator if s.isolator is not None else dict(zip(PARAMETERS, groups.shipped().get(
        s.group or s.name).params))
    cfg = CaseConfig(case=s.name, isolator=iso, overrides=dict(s.parameters), spec=spec,
                     run=run, integrator=opt, source=s.source,
                     track_class=s.track_class if s.track_class is not None else 5,
                     seed=s.seed if s.seed is not None else irregularity.DEFAULT_SEED,
                     band=s.band_m if s.band_m is not None else irregularity.DEFAULT_BAND,
                     psd_k=s.k if s.k is not None else irregularity.DEFAULT_K,
                     profile_csv=s.profile)
    return cfg, notes
