"""fstdyn: vertical vehicle-track dynamics of floating slab tracks on quasi-zero-stiffness isolators.

The Python API. A :class:`Case` is an isolator design on a track, run and irregularity;
:func:`simulate` runs it and returns a :class:`Result` (summary with units, time series by name,
figures, files, xarray export); :func:`compare`, :func:`ensemble`, :func:`sweep` and
:func:`optimize` do what the commands of the same names do; :func:`modes` and
:func:`modes_vs_load` give the loaded track's natural frequencies, :func:`frf` its frequency
response; :mod:`fstdyn.qzs` is the isolator
law. SI units inside; user units (mm, kN/mm, km/h) only in names that say so. What the user
can get wrong or what cannot run raises a :class:`FstdynError` with a one-line message:
:class:`InputError` (a value out of range), :class:`FileInputError`, :class:`OutputError` (a
results folder that cannot be used), :class:`RunError` (no usable static equilibrium).

Examples
--------
>>> import fstdyn
>>> case = fstdyn.Case.table4("case4").with_isolator(Kv_kN_per_mm=18.0)
>>> result = fstdyn.simulate(case)                                  # doctest: +SKIP
>>> result.summary["max_slab_mid_mm"], result.units["max_slab_mid_mm"]   # doctest: +SKIP
>>> result.plot("slab_displacement")                                # doctest: +SKIP

The names are loaded on first use, so ``import fstdyn`` is quick and importing the generator
(``fstdyn.generator``) does not load the runtime.
"""
from __future__ import annotations

import importlib

from fstdyn.runtime.provenance import version as _version

__version__ = _version()

#: public name -> module of the package that defines it
_EXPORTS = {
    "Case": "cases", "Result": "results", "load": "results",
    "simulate": "running", "compare": "running", "generate": "running",
    "ensemble": "studies", "sweep": "studies", "optimize": "studies",
    "modes": "dynamics", "modes_vs_load": "dynamics", "frf": "dynamics",
    "design": "design", "tradeoff": "design", "write_design": "design",
    "write_tradeoff": "design",
    # what the API raises and warns (errors: every FstdynError is one line the user can act on)
    "FstdynError": "fstdyn.runtime.errors", "InputError": "fstdyn.runtime.errors",
    "FileInputError": "fstdyn.runtime.errors", "OutputError": "fstdyn.runtime.errors",
    "RunError": "fstdyn.runtime.case.config", "SpecError": "fstdyn.generated.spec",
    "IncompleteRunWarning": "fstdyn.runtime.errors",
}
__all__ = ["__version__", "qzs", *_EXPORTS]


def __getattr__(name: str):
    if name == "qzs":
        return importlib.import_module(".qzs", __name__)
    if name in _EXPORTS:
        where = _EXPORTS[name]
        value = getattr(importlib.import_module(where if where.startswith("fstdyn.")
                                                else f".{where}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'fstdyn' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
