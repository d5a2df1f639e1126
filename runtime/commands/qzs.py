"""`fstdyn qzs`: static mechanics of QZS isolator parameter groups (paper Section 2.2).

Per group, over the displacement range |x| <= limit (default 3 mm, the FST's dynamic limit):
K at equilibrium, the stiffness range (dense sampling, extrema refined on dK/dx = 0), the
bearing capacity F(+limit), whether K > 0 on the whole range, and the natural-frequency range
f = sqrt(K/m)/(2 pi) of a supported mass, with its ratio to Table 4 case 1 (10 kN/mm steel
spring). A group whose stiffness is not positive at x = 0 or somewhere on the range is
reported as UNUSABLE with the reason (and, for a bistable one, its stable rests, F = 0).

The isolator law comes from the generated artefact (core/model.py `isolator_law`), never from
SymPy: F_qzs, K_qzs = dF/dx and dK_qzs of (x, Kv, alpha, L, l_hat) in SI.
"""
from __future__ import annotations

import math
from pathlib import Path

from fstdyn.runtime.core.groups import MM, Group, GroupSet, load_file, make_group, shipped
from fstdyn.runtime.core.isolator import DEFAULT_LIMIT, DEFAULT_MASS, evaluate, reference_stiffness
from fstdyn.runtime.errors import FileInputError, InputError
from fstdyn.runtime.report.qzs import curves, format_markdown, format_table, write_csv

# ---------------------------------------------------------------------------------------------
# The subcommand

HELP = "static mechanics of QZS isolator parameter groups (paper Section 2.2)"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "qzs", help=HELP, description=HELP + ". Default: every shipped group (Tables 1 and 4).")
    p.add_argument("groups", nargs="*", metavar="GROUP",
                   help="group names or aliases (T1-1..T1-10, case1..case5, ...) or sets "
                        "(table1, table4, all)")
    p.add_argument("--groups-file", metavar="FILE.toml",
                   help="user groups in TOML ([groups.NAME] with Kv_kN_per_mm, alpha, L_mm, l_hat)")
    u = p.add_argument_group("a user group from flags")
    u.add_argument("--Kv", type=float, metavar="kN/mm", help="PSE stiffness, kN/mm (> 0)")
    u.add_argument("--alpha", type=float, metavar="-", help="stiffness ratio nKh/Kv (>= 0; 0 = linear)")
    u.add_argument("--L", type=float, metavar="mm", help="NSE free length, mm (> 0)")
    u.add_argument("--l-hat", type=float, metavar="-", dest="l_hat", help="length ratio l/L, 0 < l_hat < 1")
    u.add_argument("--name", default="user", help="name of the flag group (default: user)")
    p.add_argument("--limit", type=float, default=DEFAULT_LIMIT / MM, metavar="mm",
                   help="displacement limit, mm (default 3)")
    p.add_argument("--mass", type=float, default=DEFAULT_MASS, metavar="kg",
                   help=f"supported mass per isolator, kg (default {DEFAULT_MASS:g}: half slab "
                        f"1.6 x 0.5 x 6 m at 2500 kg/m^3 over 5 isolators)")
    p.add_argument("--out", default="results", metavar="DIR",
                   help="results folder (default: results); written to DIR/qzs/<key>/")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.set_defaults(func=run)


def select(args) -> list[Group]:
    """The groups the command line asks for (InputError on anything invalid).

    Named groups (shipped or from --groups-file) if any are named; else all groups of the
    file if one is given; else, without file or flag group, all shipped groups. A group given
    by flags is always evaluated, last.
    """
    base = shipped()
    allg = base
    file_groups = GroupSet(origin="user")
    if args.groups_file:
        file_groups = load_file(args.groups_file)
        allg = allg.merged(file_groups)
    flag_vals = (args.Kv, args.alpha, args.L, args.l_hat)
    flag_group = None
    if any(v is not None for v in flag_vals):
        flag_group = make_group(
            args.name, *flag_vals, source="command-line flags", where="command-line flags",
            labels={"Kv": "--Kv", "alpha": "--alpha", "L": "--L", "l_hat": "--l-hat"})
        from fstdyn.runtime.case.files import plausible        # as a case file's values are
        for key, flag, v in (("Kv_kN_per_mm", "--Kv", args.Kv), ("L_mm", "--L", args.L)):
            if v is not None:
                plausible(key, v, flag, "command-line flags")
        allg = allg.merged(GroupSet([flag_group], origin="command-line flags"))
    if args.groups:
        chosen = [g for name in args.groups for g in allg.resolve(name)]
    elif args.groups_file:
        chosen = list(file_groups)
    elif flag_group is None:
        chosen = list(base)
    else:
        chosen = []
    if flag_group is not None:
        chosen.append(flag_group)
    seen, out = set(), []
    for g in chosen:
        if g.name not in seen:
            seen.add(g.name)
            out.append(g)
    return out


def run(args) -> int:
    if not (math.isfinite(args.limit) and args.limit > 0):
        raise InputError("--limit", args.limit, "--limit > 0 mm (a finite number)")
    if not (math.isfinite(args.mass) and args.mass > 0):
        raise InputError("--mass", args.mass, "--mass > 0 kg (a finite number)")
    groups = select(args)
    limit, mass = args.limit * MM, args.mass
    K_ref = reference_stiffness()
    evs = [evaluate(g, limit, mass, K_ref) for g in groups]
    print(format_table(evs))

    from fstdyn.runtime.case.results import check_output
    from fstdyn.running import comparison_key, write_keyed
    check_output(Path(args.out))
    record = {g.name: {"Kv_N_per_m": g.Kv, "alpha": g.alpha, "L_m": g.L, "l_hat": g.l_hat,
                       "source": g.source} for g in groups}
    key = comparison_key([repr(list(record.items())), repr((limit, mass))])
    written: list[str] = []

    def write(tmp: Path) -> None:
        files = [write_csv(evs, tmp / "qzs_groups.csv"), tmp / "qzs_groups.md"]
        files[1].write_text(format_markdown(evs), encoding="utf-8")
        if not args.no_plots:
            from fstdyn.runtime.report.qzs_figures import write_figures
            files += write_figures(evs, curves(evs), tmp)
        written.extend(Path(f).name for f in files)
    try:                    # DIR/qzs/<key>/: another selection never mixes with this one
        folder = write_keyed(args.out, "qzs", key, write, record, limit_m=limit, mass_kg=mass)
    except OSError as exc:
        raise FileInputError(args.out, f"cannot write output ({exc.strerror or exc})") from None
    written = [str(folder / name) for name in written]
    print("\nWrote:\n" + "\n".join(f"  {p}" for p in written))
    return 0
