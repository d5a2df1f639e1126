"""`fstdyn design SPEC.toml`: the isolator that lets the least force into the tunnel invert,
screened in the frequency domain from several starts and verified in the time domain.

The argparse face of :func:`fstdyn.design`. The spec (every key optional):

    case = "case4"          # shipped case whose track, car and isolator damping are used
    limit_mm = 3.0          # slab deflection limit, mm (the time-domain check's)
    static_limit_mm = 3.0   # the screening's static deflection limit (default limit_mm)
    isolator = "qzs"        # "qzs" (Kv, alpha, l_hat free; alpha = 0 included) or "steel"
    starts = 5              # multi-start: number of starts
    screen_on = "reduced"   # "reduced" (one car over 13 slabs) or "case" (the case's model)
    verify = true           # simulate the best design on the case's (default) model

Exit status: 0 a best design found (and, verified, safe); 1 no start converged, or the
verified design exceeds a safety limit; 2 bad input.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from fstdyn.runtime.case.files import check_table, safe_name
from fstdyn.runtime.core import groups
from fstdyn.runtime.errors import FileInputError, InputError

_KEYS = ("name", "case", "limit_mm", "static_limit_mm", "isolator", "starts", "screen_on",
         "verify")


def register(sub) -> None:
    p = sub.add_parser(
        "design", help="isolator design for the force into the invert (TOML spec)",
        description="Minimise the force into the tunnel invert (1/3-octave bands 5-80 Hz, train "
                    "standing over the slab) under the deflection limit, from several starts, "
                    "then simulate the best design. See docs/user-guide.md ('fstdyn design').")
    p.add_argument("spec", metavar="SPEC.toml", help="design spec (case, limit_mm, ...)")
    p.add_argument("--out", default="results", metavar="DIR",
                   help="results folder (default: results); writes DIR/<name>/design.json")
    p.add_argument("--no-verify", action="store_true", help="skip the time-domain check")
    p.set_defaults(func=run)


def read(path) -> dict:
    """The spec's keyword arguments for fstdyn.design, checked (user units)."""
    p = Path(path)
    if not p.is_file():
        raise FileInputError(p, "no such design spec")
    where = f"file {str(p)!r}"
    d = check_table("design spec", groups.read_toml(p), _KEYS, where)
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
    verify = d.get("verify", True)
    if not isinstance(verify, bool):
        raise InputError("verify", verify, "true or false", where)
    case = groups.shipped().get(d.get("case", "case4")).name
    return {"name": safe_name(d.get("name", p.stem)), "case": case, "limit_mm": float(lim),
            "static_limit_mm": float(st),
            "qzs": iso == "qzs", "n_starts": n, "screen_on": on, "verify": verify}


def report(r) -> str:
    """The starts, the distinct minima and the best design, its robustness and its check."""
    s = r.screening
    lines = [f"{r.kind} design, static deflection <= {r.static_limit_mm:g} mm (slab limit "
             f"{r.limit_mm:g} mm); objective: force into "
             f"the invert, 1/3-octave bands 5-80 Hz, dB re 1 (N/N)^2 Hz", "starts:"]
    for k, st in enumerate(s.starts, 1):
        end = ", ".join(f"{n} {v:.4g}" for n, v in st.end.items())
        lines.append(f"  {k}. {end}: J {st.objective_dB:.3f} dB, deflection "
                     f"{st.deflection_mm:.3f} mm, {st.point} ({st.status}, {st.iterations} it)")
    lines.append(f"distinct local minima: {len(s.minima)}")
    if s.best is None:
        return "\n".join(lines + ["no start converged: no design to report"])
    end = ", ".join(f"{n} {v:.4g}" for n, v in s.best.end.items())
    lines.append(f"best: {end}, J {s.best.objective_dB:.3f} dB")
    for d in r.sensitivity["damping"]:
        lines.append(f"  isolator damping x{d['factor']:g}: J {d['objective_dB']:.3f} dB")
    for d in r.sensitivity["load"]:
        lines.append(f"  static load x{d['factor']:g}: J {d['objective_dB']:.3f} dB, deflection "
                     f"{d['deflection_mm']:.3f} mm")
    v = r.verification
    if v:
        lines.append(f"time domain ({v['design']}): slab {v['max_slab_mm']:.3f} mm, rail "
                     f"{v['max_rail_mm']:.3f} mm, wheel-load reduction "
                     f"{v['wheel_load_reduction']:.3f}: {'safe' if v['safe'] else 'NOT SAFE'}")
        lines.append("  isolator force per band (RMS, kN): " + ", ".join(
            f"{b:g} Hz {F / 1e3:.3g}" for b, F in zip(v["bands_hz"], v["isolator_force_band_N"])))
    return "\n".join(lines)


def run(args) -> int:
    import fstdyn
    from fstdyn.runtime.core import metrics
    kw = read(args.spec)
    name = kw.pop("name")
    if args.no_verify:
        kw["verify"] = False
    t0 = time.perf_counter()
    r = fstdyn.design(kw.pop("case"), **kw, log=print)
    print(report(r))
    folder = Path(args.out) / name
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "design.json").write_text(json.dumps(metrics.jsonable(r.to_dict()), indent=2))
    print(f"\nresults in {folder}/design.json ({time.perf_counter() - t0:.0f} s)")
    ok = r.best is not None and (r.verification is None or r.verification["safe"])
    return 0 if ok else 1
