"""`fstdyn modes CASE...` and `fstdyn frf CASE`: natural frequencies and damping ratios, and
the frequency response, of the loaded coupled track.

The argparse face of :mod:`fstdyn.dynamics`: per case, the modes at the operating point (the
train standing, its leading bogie over the observed slab, `--load` x its static load), the
paper's single-mass Eq. 5 frequency and the paper's printed value beside the coupled one; then
the fundamental slab mode against the static load (0 = empty track to 1.5 x nominal) for all
the cases, as a table and one figure, written to DIR/modes_<names>/<key>/. frf: the response
to a rail force and to a wheel roughness beside the reference track's (slabs held to the
invert), spectra and 1/3-octave bands, written to DIR/frf_<case>/<key>/.

Exit status: 0 done; 2 bad input (one line); 1 no usable static equilibrium (one line).
"""
from __future__ import annotations

import sys

from fstdyn.runtime.case import files as case_files
from fstdyn.runtime.commands import options as commands_options

HELP = "natural frequencies of the loaded track (modes, damping, against the static load)"


def register(sub) -> None:
    p = sub.add_parser(
        "modes", help=HELP,
        description="Linearise the coupled model at the static equilibrium of the standing "
                    "train (exact Jacobian) and list the natural frequencies, damping ratios "
                    "and energy shares of the modes of the observed slab, the band of slab "
                    "modes and the car's modes, beside the paper's single-mass Eq. 5 "
                    "frequency; then the fundamental slab mode against the static load "
                    "(see docs/user-guide.md, 'fstdyn modes').")
    p.add_argument("cases", nargs="+", metavar="CASE",
                   help="case1..case5 (Table 4), another shipped group, or a TOML case file")
    p.add_argument("--load", type=float, default=1.0, metavar="FACTOR",
                   help="static wheel load / nominal for the mode list (default 1; 0 = empty track)")
    p.add_argument("--loads", default=None, metavar="F1,F2,...",
                   help="load factors of the sweep (default 0,0.25,...,1.5); 'none' for no sweep")
    p.add_argument("--x-front", type=float, default=None, dest="x_front", metavar="m",
                   help="first wheel's position along the rail, m (default: the leading bogie "
                        "centred on the observed slab)")
    p.add_argument("--spec", default=None, metavar="SPEC.toml",
                   help="model spec tables ([model.rail] n_modes, [model.slab] n_slabs, ...)")
    commands_options.add_reduced_flag(p)
    commands_options.add_output_flags(
        p, out_help="results folder (default: results); written to DIR/modes_<names>/<key>/")
    p.set_defaults(func=run)
    r = sub.add_parser(
        "frf", help="frequency response of the loaded track and its insertion loss",
        description="The frequency response of the loaded coupled track (linearised at the "
                    "standing train's static equilibrium) to a harmonic force on the rail above "
                    "the observed slab and to a harmonic roughness under a wheel: receptance, "
                    "contact force and the force into the invert (observed slab, all "
                    "isolators), beside the reference track with the slabs held to the invert "
                    "(insertion loss), as spectra and 1/3-octave bands (see "
                    "docs/user-guide.md, 'fstdyn frf').")
    r.add_argument("case", metavar="CASE",
                   help="case1..case5 (Table 4), another shipped group, or a TOML case file")
    r.add_argument("--load", type=float, default=1.0, metavar="FACTOR",
                   help="static wheel load / nominal (default 1; 0 = empty track, force input only)")
    r.add_argument("--x-front", type=float, default=None, dest="x_front", metavar="m",
                   help="first wheel's position along the rail, m (default: the leading bogie "
                        "centred on the observed slab)")
    r.add_argument("--f-min", type=float, default=1.0, dest="f_min", metavar="Hz",
                   help="lowest band centre, Hz (default 1)")
    r.add_argument("--f-max", type=float, default=200.0, dest="f_max", metavar="Hz",
                   help="highest band centre, Hz (default 200)")
    r.add_argument("--spec", default=None, metavar="SPEC.toml",
                   help="model spec tables ([model.rail] n_modes, [model.slab] n_slabs, ...)")
    commands_options.add_reduced_flag(r)
    commands_options.add_output_flags(
        r, out_help="results folder (default: results); written to DIR/frf_<case>/<key>/")
    r.set_defaults(func=run_frf)


def run_frf(args) -> int:
    from fstdyn import dynamics
    from fstdyn.cases import Case
    from fstdyn.runtime.report import frf as report_frf
    case = Case.from_settings(case_files.apply_flags(case_files.resolve(args.case), args))
    _check_flags(args, [case])
    if not args.quiet:
        print(f"{case.name}: linearising at load factor {args.load:g} ({case.isolator_text()}; "
              f"{case.model_text()})", file=sys.stderr, flush=True)
    r = dynamics.frf(case, load_factor=args.load, x_front_m=args.x_front, f_min_hz=args.f_min,
                     f_max_hz=args.f_max)
    print(report_frf.frf_text(r))
    folder = dynamics.write_frf(r, case, args.out, figures=not args.no_plots)
    print(f"\nresults in {folder}/")
    return 0


def _check_flags(args, cases) -> None:
    """--load and --x-front checked before any work, named as the user typed them."""
    from fstdyn import dynamics
    from fstdyn.runtime.errors import InputError
    try:
        dynamics.check_load(args.load)
        for case in cases:
            dynamics.check_x_front(case, args.x_front)
    except InputError as exc:
        flag = {"x_front_m": "--x-front"}.get(exc.parameter, "--load")
        raise InputError(flag, exc.value, exc.allowed) from None


def _loads(text: str | None) -> list[float]:
    from fstdyn import dynamics
    if text is None:
        return list(dynamics.LOAD_FACTORS)
    if text.strip().lower() == "none":
        return []
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        from fstdyn.runtime.errors import InputError
        raise InputError("--loads", text, "comma-separated load factors, e.g. 0,0.5,1,1.5") from None


def run(args) -> int:
    from fstdyn import dynamics
    from fstdyn.cases import Case
    from fstdyn.runtime.report import modes as report_modes
    log = (lambda msg: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    cases = [Case.from_settings(case_files.apply_flags(case_files.resolve(c), args))
             for c in args.cases]
    _check_flags(args, cases)
    loads = [dynamics.check_load(k) for k in _loads(args.loads)]
    reports, sweeps = {}, {}
    for case in cases:
        log(f"{case.name}: linearising at load factor {args.load:g} ({case.isolator_text()}; "
            f"{case.model_text()})")
        reports[case.name] = dynamics.modes(case, load_factor=args.load, x_front_m=args.x_front)
        print(report_modes.modes_text(reports[case.name]) + "\n")
        if loads:
            log(f"{case.name}: load sweep {', '.join(f'{k:g}' for k in loads)}")
            sweeps[case.name] = dynamics.modes_vs_load([case], load_factors=loads,
                                                       x_front_m=args.x_front)[case.name]
    if sweeps:
        print("Fundamental slab mode against the static load (coupled model; Eq. 5: the slab "
              "alone on its isolators at the same stiffness):")
        print(report_modes.sweep_text([r for rs in sweeps.values() for r in rs]))
    folder = dynamics.write_modes(reports, sweeps, cases, args.out, figures=not args.no_plots)
    print(f"\nresults in {folder}/")
    return 0
