"""`fstdyn design SPEC.toml`: the isolator that lets the least force into the tunnel invert,
screened in the frequency domain from several starts and verified in the time domain; or, with
``limits_mm``, the trade-off of the best steel spring and the best QZS isolator per limit.

The argparse face of :func:`fstdyn.design` and :func:`fstdyn.tradeoff`. The spec (every key
optional):

    case = "case4"          # shipped case whose track, car and isolator damping are used
    limit_mm = 3.0          # slab deflection limit, mm (the time-domain check's)
    static_limit_mm = 3.0   # the screening's static deflection limit (default limit_mm)
    fit_static_limit = false  # lower the static limit until the simulated design is safe
    isolator = "qzs"        # "qzs" (Kv, alpha, l_hat free; alpha = 0 included) or "steel"
    starts = 5              # multi-start: number of starts
    screen_on = "reduced"   # "reduced" (one car over 13 slabs) or "case" (the case's model)
    verify = true           # simulate the best design on the case's (default) model
    limits_mm = [2, 3, 4, 5]  # a trade-off instead: static limits, steel and QZS at each

Exit status: 0 a best design found (and, verified, safe; a trade-off: every design found);
1 no start converged, or the verified design exceeds a safety limit; 2 bad input.
"""
from __future__ import annotations

import time
from pathlib import Path

from fstdyn.runtime.case.files import read_named, safe_name
from fstdyn.runtime.commands import options as commands_options
from fstdyn.runtime.core import groups
from fstdyn.runtime.errors import FileInputError, InputError

_KEYS = ("name", "case", "limit_mm", "static_limit_mm", "fit_static_limit", "isolator",
         "starts", "screen_on", "verify", "limits_mm")


HELP = "isolator design for the force into the invert (TOML spec)"
DESCRIPTION = ("Minimise the force into the tunnel invert (1/3-octave bands 5-80 Hz, train "
               "standing over the slab) under the deflection limit, from several starts, then "
               "simulate the best design; with limits_mm, the trade-off of the best steel "
               "spring and QZS isolator per limit. See docs/user-guide.md ('fstdyn design').")


def register(sub) -> None:
    p = commands_options.add_spec_command(sub, "design", HELP, DESCRIPTION,
                                          "design spec (case, limit_mm, ...)")
    p.add_argument("--no-verify", action="store_true", help="skip the time-domain check")
    commands_options.add_output_flags(
        p, out_help="results folder (default: results); writes DIR/design_<name>/<key>/",
        plots_help="tables only", quiet_help="no progress lines")
    p.set_defaults(func=run)


def read(path) -> dict:
    """The spec's keyword arguments for fstdyn.design, checked (user units)."""
    p = Path(path)
    if not p.is_file():
        raise FileInputError(p, "no such design spec")
    d, where, name = read_named(p, _KEYS)
    case = d.get("case", "case4")
    if not isinstance(case, str):
        raise InputError("case", case, "the name of a shipped case (a string)", where)
    lim = d.get("limit_mm", 3.0)
    if isinstance(lim, bool) or not isinstance(lim, (int, float)) or not 0 < lim < 50:
        raise InputError("limit_mm", lim, "a number of mm, 0 < limit_mm < 50", where)
    st = d.get("static_limit_mm", lim)
    if isinstance(st, bool) or not isinstance(st, (int, float)) or not 0 < st <= lim:
        raise InputError("static_limit_mm", st, f"a number of mm, 0 < static_limit_mm <= "
                         f"limit_mm = {lim:g}", where)
    iso = d.get("isolator", "qzs")
    if iso not in ("qzs", "steel"):
        raise InputError("isolator", iso, "\"qzs\" or \"steel\"", where)
    n = d.get("starts", 5)
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 7:
        raise InputError("starts", n, "an integer from 1 to 7", where)
    on = d.get("screen_on", "reduced")
    if on not in ("reduced", "case"):
        raise InputError("screen_on", on, "\"reduced\" or \"case\"", where)
    flags = {k: d.get(k, default) for k, default in (("verify", True),
                                                       ("fit_static_limit", False))}
    for k, v in flags.items():
        if not isinstance(v, bool):
            raise InputError(k, v, "true or false", where)
    kw = {"name": safe_name(name), "case": groups.shipped().get(case).name, "n_starts": n,
          "screen_on": on, "verify": flags["verify"]}
    if "limits_mm" in d:
        if "limit_mm" in d or "static_limit_mm" in d:
            raise InputError("limit_mm", d.get("limit_mm", d.get("static_limit_mm")),
                             "left out with limits_mm (the trade-off's limits are those)", where)
        lims = d["limits_mm"]
        if not isinstance(lims, list) or not lims or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v < 50
                for v in lims):
            raise InputError("limits_mm", lims, "a list of static limits in mm, each 0 < "
                             "limit < 50", where)
        return {**kw, "limits_mm": [float(v) for v in lims]}
    return {**kw, "limit_mm": float(lim), "static_limit_mm": float(st), "qzs": iso == "qzs",
            "fit_static_limit": flags["fit_static_limit"]}


def run(args) -> int:
    import fstdyn
    from fstdyn.runtime.case.results import check_output
    from fstdyn.runtime.report.design import design_text, tradeoff_markdown
    kw = read(args.spec)
    name = kw.pop("name")                     # design_...: never a case's folder
    name = name if name.startswith("design") else f"design_{name}"
    if args.no_verify:
        kw["verify"] = False
    check_output(Path(args.out) / name)
    log = None if args.quiet else print
    t0 = time.perf_counter()
    case = kw.pop("case")
    if "limits_mm" in kw:
        rows = fstdyn.tradeoff(case, kw.pop("limits_mm"), **kw, log=log)
        print(tradeoff_markdown([r.to_dict() for r in rows]))
        folder = fstdyn.write_tradeoff(rows, case, args.out, name, figures=not args.no_plots)
        ok = all(r.best is not None for r in rows)
    else:
        r = fstdyn.design(case, **kw, log=log)
        print(design_text(r.to_dict()))
        folder = fstdyn.write_design(r, case, args.out, name, figures=not args.no_plots)
        ok = r.best is not None and (r.verification is None or r.verification["safe"])
    print(f"\nresults in {folder} ({time.perf_counter() - t0:.0f} s)")
    return 0 if ok else 1
