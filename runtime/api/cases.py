"""`fstdyn.Case`: one isolator design on one track, run and irregularity, ready to simulate.

A case is built from a Table 4 name, a shipped group, a TOML case file or keywords in user units,
and changed with ``with_*`` methods that each return a new case. Every change goes through the
same validation as a case file, and the physical values are settled in SI once, when the case is
built (:attr:`Case.config`).
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from fstdyn.runtime.case import files as case_files
from fstdyn.runtime.case.config import CaseConfig
from fstdyn.runtime.core import groups
from fstdyn.runtime.core.groups import KN_PER_MM, MM
from fstdyn.runtime.errors import InputError

TABLE4 = ("case1", "case2", "case3", "case4", "case5")

#: The reduced model used for quick looks, examples and tests: one car over 13 slabs (78 m of
#: rail), 130 rail modes, 1.75 s simulated.
REDUCED = case_files.REDUCED

_MODEL_KEYS = {"n_modes": "rail", "n_slabs": "slab", "n_bending": "slab", "n_cars": "train"}


class Case:
    """One case: an isolator design on a model spec, run, irregularity and integrator.

    Parameters (user units; the isolator's keywords as in a case file's ``[isolator]`` table)
    ----------
    name : str
        Results folder name and label.
    Kv_kN_per_mm : float
        Vertical stiffness of the positive-stiffness element, kN/mm (> 0).
    alpha : float
        Stiffness ratio of the negative-stiffness elements, - (>= 0; 0 is a steel spring).
    L_mm : float, optional
        Length of a negative-stiffness element, mm (needed when alpha > 0).
    l_hat : float, optional
        Its pre-compression ratio l/L, - (0 < l_hat < 1; needed when alpha > 0).

    Everything else (model, run, irregularity, integrator) takes the defaults of the paper's
    default run; change it with the ``with_*`` methods.

    Examples
    --------
    >>> import fstdyn
    >>> fstdyn.Case("soft", Kv_kN_per_mm=8.0).isolator
    {'Kv_kN_per_mm': 8.0, 'alpha': 0.0, 'L_mm': 10.0, 'l_hat': 0.6}
    >>> case = fstdyn.Case.table4("case4").with_isolator(Kv_kN_per_mm=18.0)
    >>> case.isolator["Kv_kN_per_mm"]
    18.0
    """

    def __init__(self, name: str = "custom", *, Kv_kN_per_mm: float | None = None,
                 alpha: float = 0.0, L_mm: float | None = None, l_hat: float | None = None):
        if Kv_kN_per_mm is None:
            raise InputError("Kv_kN_per_mm", None, "a stiffness in kN/mm > 0 (or build the case "
                             "with Case.table4, Case.shipped or Case.from_toml)")
        vals = _isolator_values(Kv_kN_per_mm=Kv_kN_per_mm, alpha=alpha, L_mm=L_mm, l_hat=l_hat)
        g = groups.make_group(str(name), *vals, source="Python API")
        Kv, a, L, lh = g.params
        self._init(case_files.Settings(name=case_files.safe_name(str(name)), source="Python API",
                                       isolator={"Kv": Kv, "alpha": a, "L": L, "l_hat": lh},
                                       origin=f"case {name!r}"))

    def _init(self, settings: case_files.Settings) -> None:
        cfg, notes = case_files.to_config(settings, progress=False)
        self._settings, self._config, self._notes = settings, cfg, tuple(notes)

    @classmethod
    def from_settings(cls, settings: case_files.Settings) -> "Case":
        """A case from settings in user units as the case-file reader and the command line
        produce them (:class:`fstdyn.runtime.case.files.Settings`)."""
        case = cls.__new__(cls)
        case._init(settings)
        return case

    # ---------------------------------------------------------------- construction
    @classmethod
    def table4(cls, name: str) -> "Case":
        """A case of the paper's Table 4: ``'case1'`` (10 kN/mm steel spring) to ``'case5'``.

        >>> Case.table4("case1").isolator["alpha"]
        0.0
        """
        if name not in TABLE4:
            raise InputError("Table 4 case", name, f"one of {', '.join(TABLE4)}")
        return cls.from_settings(case_files.from_name(name))

    @classmethod
    def shipped(cls, name: str) -> "Case":
        """Any shipped isolator group by name or alias (Table 1: ``'T1-1'`` ... ``'T1-10'``,
        Table 4: ``'case1'`` ... ``'case5'`` or ``'T4-1'`` ...).

        >>> Case.shipped("T4-4").name
        'case4'
        """
        return cls.from_settings(case_files.from_name(name))

    @classmethod
    def from_toml(cls, path: str | Path) -> "Case":
        """A case from a TOML case file (format: docs/user-guide.md, "Case files").

        >>> Case.from_toml("my-design.toml")          # doctest: +SKIP
        """
        p = Path(path)
        if not p.is_file():
            from fstdyn.runtime.errors import FileInputError
            raise FileInputError(p, "no such case file")
        return cls.from_settings(case_files.from_file(p))

    @classmethod
    def resolve(cls, case: "Case | str | Path") -> "Case":
        """A Case as given, or built from a name (any shipped group) or a TOML file path, as
        the command line reads a CASE argument."""
        if isinstance(case, Case):
            return case
        return cls.from_settings(case_files.resolve(str(case)))

    # ---------------------------------------------------------------- what it is
    @property
    def name(self) -> str:
        """The case's name (its results folder)."""
        return self._config.case

    @property
    def config(self) -> CaseConfig:
        """The validated configuration in SI (what the runtime simulates)."""
        return self._config

    @property
    def notes(self) -> tuple[str, ...]:
        """Warnings about the model spec (for example, few rail modes for the fastener spacing)."""
        return self._notes

    @property
    def key(self) -> str:
        """The configuration key: two cases with the same key give the same result."""
        return self._config.key()

    @property
    def isolator(self) -> dict:
        """The isolator in user units: Kv_kN_per_mm, alpha, L_mm, l_hat."""
        v = self._config.isolator_values()
        return {"Kv_kN_per_mm": v["Kv"] / KN_PER_MM, "alpha": v["alpha"], "L_mm": v["L"] / MM,
                "l_hat": v["l_hat"]}

    def isolator_text(self) -> str:
        """The isolator in words, e.g. 'QZS Kv 15 kN/mm, alpha 0.8, L 10 mm, l_hat 0.6'."""
        iso = self.isolator
        if iso["alpha"] == 0:
            return f"steel spring {iso['Kv_kN_per_mm']:g} kN/mm"
        return (f"QZS Kv {iso['Kv_kN_per_mm']:g} kN/mm, alpha {iso['alpha']:g}, "
                f"L {iso['L_mm']:g} mm, l_hat {iso['l_hat']:g}")

    def model_text(self) -> str:
        """The model in words, e.g. '4 car(s), 43 slabs, 430 rail modes'."""
        s = self._config.spec
        return f"{s.train.n_cars} car(s), {s.slab.n_slabs} slabs, {s.rail.n_modes} rail modes"

    def describe(self) -> str:
        """One line: isolator, model, run and irregularity."""
        c = self._config
        what = self.isolator_text()
        irr = (f"profile {c.profile_csv}" if c.profile_csv else
               f"FRA class {c.track_class}, seed {c.seed}")
        return (f"{self.name}: {what}; {self.model_text()}; {c.run.speed * 3.6:g} km/h, "
                f"{c.run.duration:g} s; {irr}; {c.integrator.method}")

    def __repr__(self) -> str:
        return f"<fstdyn.Case {self.describe()}>"

    # ---------------------------------------------------------------- changes
    def _with(self, **changes) -> "Case":
        s = self._settings
        s = replace(s, model={k: dict(v) for k, v in s.model.items()},
                    integrator=dict(s.integrator), parameters=dict(s.parameters))
        for k, v in changes.items():
            setattr(s, k, v)
        return type(self).from_settings(s)

    def renamed(self, name: str) -> "Case":
        """The same case under another name (results folder, labels)."""
        return self._with(name=case_files.safe_name(str(name)))

    def with_isolator(self, *, Kv_kN_per_mm: float | None = None, alpha: float | None = None,
                      L_mm: float | None = None, l_hat: float | None = None,
                      name: str | None = None) -> "Case":
        """The case with some isolator parameters changed (user units: kN/mm, -, mm, -).

        A shipped case with another isolator is no longer that case: unless `name` is given it
        is renamed ``<name>-custom`` (``case4-custom``), so that its results never sit in, or
        are labelled as, the shipped case's.

        >>> c = Case.table4("case4").with_isolator(alpha=0.0)
        >>> c.isolator["alpha"], c.name
        (0.0, 'case4-custom')
        """
        now = self.isolator
        new = {"Kv_kN_per_mm": Kv_kN_per_mm, "alpha": alpha, "L_mm": L_mm, "l_hat": l_hat}
        vals = {k: (now[k] if v is None else v) for k, v in new.items()}
        g = groups.make_group(self.name, *_isolator_values(**vals), source="Python API")
        Kv, a, L, lh = g.params
        if name is None:
            name = f"{self.name}-custom" if self._settings.group == self.name else self.name
        return self._with(isolator={"Kv": Kv, "alpha": a, "L": L, "l_hat": lh}, group=None,
                          name=case_files.safe_name(str(name)))

    def with_model(self, *, n_modes: int | None = None, n_slabs: int | None = None,
                   n_bending: int | None = None, n_cars: int | None = None,
                   tables: dict | None = None) -> "Case":
        """The case on another model spec: rail modes, slabs, slab bending modes, cars, or any
        model spec tables as in a case file's ``[model.*]`` (``tables={"rail": {...}}``).

        A new spec means a new generated model (generated on first use).

        >>> Case.table4("case1").with_model(n_slabs=13, n_cars=1).config.spec.slab.n_slabs
        13
        """
        model = {k: dict(v) for k, v in self._settings.model.items()}
        for key, value in (("n_modes", n_modes), ("n_slabs", n_slabs), ("n_bending", n_bending),
                           ("n_cars", n_cars)):
            if value is not None:
                model.setdefault(_MODEL_KEYS[key], {})[key] = value
        for table, values in (tables or {}).items():
            model.setdefault(table, {}).update(values)
        return self._with(model=model)

    def with_run(self, *, speed_kmh: float | None = None, duration_s: float | None = None) -> "Case":
        """The case at another train speed (km/h) or simulated time (s). Another speed without a
        duration keeps the run's distance (the duration scales with 1 / speed), as --speed does.

        >>> Case.table4("case1").with_run(speed_kmh=120.0).config.run.speed
        33.333333333333336
        """
        out = {}
        s = self._settings
        if speed_kmh is not None:
            out["speed_kmh"] = case_files.speed_kmh("speed_kmh", speed_kmh)
            if duration_s is None and s.duration_s is not None:
                was = s.speed_kmh if s.speed_kmh is not None else self.config.run.speed * 3.6
                out["duration_s"] = case_files.same_distance_duration(s.duration_s, was,
                                                                      out["speed_kmh"])
        if duration_s is not None:
            out["duration_s"] = case_files.positive("duration_s", duration_s, unit="s")
        return self._with(**out)

    def with_irregularity(self, *, track_class: int | None = None, seed: int | None = None,
                          band_m: tuple[float, float] | None = None, k: float | None = None,
                          profile: str | Path | None = None) -> "Case":
        """The case on another irregularity: an FRA class sample (class 1-6, seed, wavelength band
        in m, PSD factor k) or a measured profile (CSV with x_m, eta_mm columns).

        >>> Case.table4("case1").with_irregularity(seed=7).config.seed
        7
        """
        if profile is not None:
            if any(v is not None for v in (track_class, seed, band_m, k)):
                raise InputError("profile", str(profile), "either a profile or an FRA sample "
                                 "(track_class, seed, band_m, k), not both")
            return self._with(profile=str(profile), track_class=None, seed=None, band_m=None, k=None)
        out = {"profile": None}
        if track_class is not None:
            out["track_class"] = case_files.track_class("track_class", track_class)
        if seed is not None:
            out["seed"] = case_files.seed("seed", seed)
        if band_m is not None:
            out["band_m"] = case_files.band("band_m", band_m)
        if k is not None:
            out["k"] = case_files.positive("k", k)
        return self._with(**out)

    def with_integrator(self, *, method: str | None = None, rtol: float | None = None,
                        atol: float | None = None, atol_v: float | None = None,
                        dt: float | None = None, dt_out: float | None = None) -> "Case":
        """The case with another integrator: ``'zhai'`` (default), ``'cvodes'`` or ``'idas'``;
        tolerances rtol (-), atol (m), atol_v (m/s); Zhai's step dt (s; default: the model's
        stable step, 1e-4 s on the default model); output step dt_out (s).

        >>> Case.table4("case1").with_integrator(method="cvodes").config.integrator.method
        'cvodes'
        """
        integ = dict(self._settings.integrator)
        if method is not None:
            integ["method"] = case_files.method("method", method)
        for key, v in (("rtol", rtol), ("atol", atol), ("atol_v", atol_v), ("dt", dt),
                       ("dt_out", dt_out)):
            if v is not None:
                integ[key] = case_files.positive(key, v, unit="s" if key.startswith("dt") else "")
        return self._with(integrator=integ)

    def with_parameters(self, **values: float) -> "Case":
        """The case with track or vehicle parameters changed, by name, in SI (the names of
        runtime/data/track.toml, e.g. ``Cv`` in N s/m, ``zeta_s`` -). Any finite positive value
        (dampings also 0), unlike a case file's, which must lie within 300 times the default:
        a script may decouple a part on purpose (``K_f=1e-6``: the slab alone).

        >>> Case.table4("case1").with_parameters(Cv=2400.0).config.overrides["Cv"]
        2400.0
        """
        params = dict(self._settings.parameters)
        known = case_files.parameter_names()
        for name, v in values.items():
            if name not in known:
                raise InputError("parameter", name, f"one of {', '.join(known)}")
            params[name] = case_files.parameter_value(name, v, "Case.with_parameters",
                                                      plausible_only=False)
        return self._with(parameters=params)

    def reduced(self) -> "Case":
        """The case on the reduced model: one car over 13 slabs, 130 rail modes, 1.75 s — for
        quick looks and tests (seconds instead of a minute; not the paper's run).

        >>> Case.table4("case4").reduced().config.spec.train.n_cars
        1
        """
        r = REDUCED
        return self.with_model(n_modes=r["n_modes"], n_slabs=r["n_slabs"],
                               n_cars=r["n_cars"]).with_run(duration_s=r["duration_s"])


def _isolator_values(**values) -> list:
    """The isolator parameters (user units, None where left out) checked as a case file's are:
    the law's range and the plausible one (case_files.isolator_value)."""
    return [None if v is None else case_files.isolator_value(k, v) for k, v in values.items()]
