"""`fstdyn.Result`: one simulated case — its summary with units, its time series by name, figures,
files and an xarray/NetCDF export.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fstdyn.runtime.case import results as case_results
from fstdyn.runtime.case.config import ARRAY_DESCRIPTIONS, ARRAY_UNITS, UNITS, CaseResult
from fstdyn.runtime.core import metrics
from fstdyn.runtime.errors import FileInputError, InputError
from fstdyn.runtime.provenance import provenance

#: Time series by name: (array in timeseries.npz, which column, unit, description). "mid" is the
#: observed slab's mid-point, "iso" the isolator nearest it, None all columns.
SERIES = {
    "rail_displacement": ("Z_r", "mid", "m", "rail displacement above the observed slab's "
                          "mid-point (positive downward)"),
    "slab_displacement": ("Z_s", "mid", "m", "slab displacement at the observed slab's mid-point "
                          "(positive downward)"),
    "slab_acceleration": ("A_s", "mid", "m/s^2", "slab acceleration at the observed slab's "
                          "mid-point"),
    "isolator_force": ("F_iso", "iso", "N", "vehicle-induced force of the isolator nearest the "
                       "mid-point (upward on the slab)"),
    "slab_support_force": ("F_iso_total", None, "N", "sum of the observed slab's isolator forces"),
    "wheel_rail_force": ("P_w", None, "N", "wheel-rail contact force of every wheel, front to "
                         "back (columns)"),
    "contact_compression": ("dz", None, "m", "Hertz compression of every wheel (columns)"),
    "wheel_position": ("x_w", None, "m", "position of every wheel along the rail (columns)"),
}


class Result:
    """A simulated (or loaded) case.

    Attributes
    ----------
    name : str
        The case's name.
    summary : dict
        Everything `summary.json` holds: the scalar results (units in :attr:`units`, e.g.
        ``summary["max_slab_mid_mm"]`` in mm), band levels, safety checks, settings.
    units : dict
        Unit of each scalar of the summary (``units["max_slab_mid_mm"] == "mm"``).
    t : numpy.ndarray
        Output times, s.
    folder : pathlib.Path or None
        Where the result is saved, if it is.

    Examples
    --------
    >>> import fstdyn
    >>> r = fstdyn.simulate(fstdyn.Case.table4("case4").reduced())     # doctest: +SKIP
    >>> r.summary["max_slab_mid_mm"], r.units["max_slab_mid_mm"]       # doctest: +SKIP
    (3.18, 'mm')
    >>> z = r.series("slab_displacement")        # m, one value per r.t  # doctest: +SKIP
    """

    def __init__(self, raw: CaseResult, folder: Path | None = None):
        self._raw = raw
        self.folder = Path(folder) if folder is not None else None

    # ---------------------------------------------------------------- what it holds
    @property
    def raw(self) -> CaseResult:
        """The runtime's record (configuration dict, outputs, summary, arrays, layout)."""
        return self._raw

    @property
    def name(self) -> str:
        return str(self._raw.config.get("case", self._raw.summary.get("case", "case")))

    @property
    def key(self) -> str:
        """The configuration key this result was computed for."""
        return str(self._raw.summary.get("key", ""))

    @property
    def complete(self) -> bool:
        """Whether the integration covered the whole analysis window."""
        return self._raw.complete

    @property
    def summary(self) -> dict:
        return self._raw.summary

    @property
    def units(self) -> dict:
        return dict(UNITS)

    @property
    def config(self) -> dict:
        """The configuration that produced the result (SI; model spec, run, integrator, ...)."""
        return self._raw.config

    @property
    def t(self) -> np.ndarray:
        return self._raw.t

    @property
    def failure(self) -> str | None:
        """Why the integration stopped early (None if it did not): the run then is not
        :attr:`complete`, and its safety checks are not passed."""
        return (self._raw.summary.get("integrator") or {}).get("failure")

    @property
    def safety(self) -> list[dict]:
        """The three safety checks (slab <= 3 mm, rail <= 4 mm, wheel-load reduction < 0.65) on
        the whole observed slab: each {quantity, value, limit, unit, ok}. A run that did not
        cover its analysis window passes none: each check then has value None, ok False and a
        note saying why.

        >>> all(c["ok"] for c in r.safety)          # doctest: +SKIP
        """
        checks = list(self._raw.summary.get("safety", []))
        if self.complete and checks:
            return checks
        why = self.failure or "the run did not cover its analysis window"
        return [{**c, "value": None, "ok": False, "note": f"not judged: {why}"}
                for c in metrics.safety_checks(np.nan, np.nan, np.nan)]

    def series(self, name: str) -> np.ndarray:
        """A time series by name (SI; one row per :attr:`t`): see :data:`SERIES` for the names,
        or give an array name of timeseries.npz (``Z_r``, ``Z_s``, ``A_s``, ``P_w``, ``dz``,
        ``F_iso``, ``F_iso_total``, ``x_w``) for all its columns.

        >>> r.series("slab_displacement").max()       # m           # doctest: +SKIP
        """
        raw = self._raw
        if name in SERIES:
            array, column, _, _ = SERIES[name]
            data = raw.outputs.get(array, raw.arrays.get(array))
            if data is None:
                raise InputError("series", name, f"one the result holds ({', '.join(self.names())})")
            if column == "mid":
                return np.asarray(data)[:, raw.meta["mid_index"]]
            if column == "iso":
                return np.asarray(data)[:, raw.meta["isolator_index"]]
            return np.asarray(data)
        if name in raw.outputs:
            return np.asarray(raw.outputs[name])
        if name in raw.arrays:
            return np.asarray(raw.arrays[name])
        raise InputError("series", name, f"one of {', '.join(self.names())}")

    def names(self) -> list[str]:
        """The series names this result holds."""
        have = set(self._raw.outputs) | set(self._raw.arrays)
        return [n for n, spec in SERIES.items() if spec[0] in have] + sorted(have)

    def unit(self, name: str) -> str:
        """The SI unit of a series or the unit of a summary scalar ('' for a dimensionless
        one); InputError for a name that is neither.

        >>> r.unit("slab_displacement"), r.unit("max_slab_mid_mm")        # doctest: +SKIP
        ('m', 'mm')
        """
        if name in SERIES:
            return SERIES[name][2]
        for table in (ARRAY_UNITS, UNITS):
            if name in table:
                return table[name]
        raise InputError("unit of", name, f"a series ({', '.join(self.names())}), an array of "
                         f"timeseries.npz or a summary scalar")

    def describe(self, name: str) -> str:
        """What a series holds."""
        return SERIES[name][3] if name in SERIES else ARRAY_DESCRIPTIONS.get(name, "")

    def table(self) -> str:
        """The result table as `fstdyn simulate` prints it (values beside the paper's)."""
        from fstdyn.runtime.report import case as case_report
        return case_report.case_table(self._raw)

    def __repr__(self) -> str:
        s = self.summary
        return (f"<fstdyn.Result {self.name}: max slab {s.get('max_slab_slab_mm', float('nan')):.2f} mm, "
                f"max rail {s.get('max_rail_slab_mm', float('nan')):.2f} mm, wheel-load reduction "
                f"{s.get('wheel_load_reduction', float('nan')):.3f}{'' if self.complete else ', INCOMPLETE'}>")

    # ---------------------------------------------------------------- figures
    def plot(self, name: str = "slab_displacement", ax=None):
        """Draw a series against time (mm for displacements, kN for forces) into `ax` (a new
        figure if None); returns the matplotlib Axes.

        >>> ax = r.plot("slab_displacement"); ax.figure.savefig("slab.png")   # doctest: +SKIP
        """
        from fstdyn.runtime.report import figures
        return figures.plot_series(self.t, self.series(name), name, self.unit(name),
                                   f"{self.name}: {self.describe(name) or name}", ax)

    def figures(self, folder: str | Path) -> list[Path]:
        """Write the paper-style figures of this case (PNG and PDF) into `folder`."""
        from fstdyn.runtime.report import case as case_report
        return case_report.case_figures({self.name: self._raw}, Path(folder))

    # ---------------------------------------------------------------- files
    def save(self, folder: str | Path) -> Path:
        """Write summary.json, timeseries.npz and the CSV tables into `folder`, atomically;
        returns it. A folder already there is replaced (only once the new one is whole) if it
        is empty or holds this configuration's saved result (same key) and nothing else; one
        holding anything else, another key's result or a link is refused (OutputError), never
        deleted.

        >>> r.save("results/case4-mine")          # doctest: +SKIP
        """
        case_results.check_replaceable(Path(folder), str(self.key))
        self.folder = case_results.save(self._raw, Path(folder))
        return self.folder

    def to_xarray(self):
        """The time series as an ``xarray.Dataset`` (needs the optional ``xarray`` package:
        ``pip install "fstdyn[xarray]"``): dimension ``t`` (s) and per-array point/wheel
        dimensions, units and descriptions as attributes, the summary scalars, the key and the
        provenance as dataset attributes.

        >>> ds = r.to_xarray(); ds["Z_s"].attrs["units"]          # doctest: +SKIP
        'm'
        """
        try:
            import xarray as xr
        except ImportError:
            raise InputError("to_xarray", "xarray", "installed (pip install xarray, or the "
                             "'xarray' extra of fstdyn)") from None
        raw = self._raw
        dims = {"Z_r": "slab_point", "Z_s": "slab_point", "A_s": "slab_point",
                "F_iso": "isolator", "P_w": "wheel", "dz": "wheel", "x_w": "wheel"}
        data = {}
        for name, arr in {**raw.outputs, **{k: v for k, v in raw.arrays.items() if k == "x_w"}}.items():
            arr = np.asarray(arr)
            d = ("t",) if arr.ndim == 1 else ("t", dims.get(name, f"{name}_column"))
            data[name] = xr.Variable(d, arr, attrs={"units": ARRAY_UNITS.get(name, ""),
                                                    "description": ARRAY_DESCRIPTIONS.get(name, "")})
        coords = {"t": ("t", raw.t, {"units": "s"})}
        if "slab_points_m" in raw.meta:
            coords["slab_point"] = ("slab_point", np.asarray(raw.meta["slab_points_m"]),
                                    {"units": "m", "description": "position along the observed slab"})
        if "isolator_positions_m" in raw.meta:
            coords["isolator"] = ("isolator", np.asarray(raw.meta["isolator_positions_m"]),
                                  {"units": "m", "description": "isolator position along the slab"})
        attrs = {"case": self.name, "key": self.key,
                 "provenance": json.dumps(provenance(self.config), default=str)}
        for k in UNITS:                                # the names carry their units
            v = raw.summary.get(k)
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                attrs[k] = float(v)
        return xr.Dataset(data, coords=coords, attrs=attrs)

    def to_netcdf(self, path: str | Path) -> Path:
        """Write :meth:`to_xarray` to a NetCDF file (needs xarray and a NetCDF backend such as
        scipy or netCDF4); returns the path."""
        path = Path(path)
        self.to_xarray().to_netcdf(path)
        return path


def load(folder: str | Path) -> Result:
    """A saved result: a case folder (summary.json, timeseries.npz), or a folder holding key
    folders and a ``latest`` link, as the command line writes them (``results/case4``).

    >>> r = fstdyn.load("results/case4")          # doctest: +SKIP
    """
    folder = Path(folder)
    if not (folder / "summary.json").is_file() and (folder / "latest").exists():
        folder = (folder / "latest").resolve()
    raw, problem = case_results.check_saved(folder)
    if raw is None:
        raise FileInputError(folder, f"a damaged saved result ({problem})" if problem else
                             "no complete saved result here (summary.json and timeseries.npz)")
    return Result(raw, folder)
