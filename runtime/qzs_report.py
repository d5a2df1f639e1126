"""`fstdyn qzs`: static mechanics of QZS isolator parameter groups (paper Section 2.2).

Per group, over the displacement range |x| <= limit (default 3 mm, the FST's dynamic limit):
K at equilibrium, the stiffness range (dense sampling, extrema refined on dK/dx = 0), the
bearing capacity F(+limit), whether K > 0 on the whole range, and the natural-frequency range
f = sqrt(K/m)/(2 pi) of a supported mass, with its ratio to Table 4 case 1 (10 kN/mm steel
spring). A group whose stiffness is not positive at x = 0 or somewhere on the range is
reported as UNUSABLE with the reason (and, for a bistable one, its stable rests, F = 0).

The isolator law comes from the generated artefact (`fstdyn.generated.store.load`), never from
SymPy: F_qzs, K_qzs = dF/dx and dK_qzs of (x, Kv, alpha, L, l_hat) in SI.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from fstdyn.generated import store

from .errors import FileInputError, InputError
from .groups import (KN_PER_MM, MM, REFERENCE_GROUP, Group, GroupSet, load_file, make_group,
                     shipped)

# Default supported mass: the half slab of DESIGN.md's track over its isolators.
HALF_SLAB_WIDTH = 1.6        # m (half of Table 3's 3.2 m: one rail's share)
SLAB_THICKNESS = 0.5         # m
SLAB_LENGTH = 6.0            # m
SLAB_DENSITY = 2500.0        # kg/m^3
ISOLATORS_PER_HALF_SLAB = 5  # at 1.25 m spacing
DEFAULT_MASS = (HALF_SLAB_WIDTH * SLAB_THICKNESS * SLAB_LENGTH * SLAB_DENSITY
                / ISOLATORS_PER_HALF_SLAB)          # 2400 kg per isolator
DEFAULT_LIMIT = 3.0 * MM

SAMPLES = 2001               # odd: x = 0 and +-limit are samples


@lru_cache(maxsize=1)
def isolator():
    """The generated isolator functions (F_qzs, K_qzs, dK_qzs)."""
    art = store.load("isolator", {})
    return art["F_qzs"], art["K_qzs"], art["dK_qzs"]


def _eval(fn, x, g: Group) -> np.ndarray:
    x = np.atleast_1d(np.asarray(x, dtype=float))
    return np.asarray(fn(x[None, :], *g.params), dtype=float).ravel()


def force(g: Group, x) -> np.ndarray:
    """F(x) of Eq. 4 (N) at displacements x (m)."""
    return _eval(isolator()[0], x, g)


def stiffness(g: Group, x) -> np.ndarray:
    """K(x) = dF/dx (N/m) at displacements x (m)."""
    return _eval(isolator()[1], x, g)


def stiffness_slope(g: Group, x) -> np.ndarray:
    """dK/dx (N/m^2)."""
    return _eval(isolator()[2], x, g)


def _scalar(fn, g: Group):
    return lambda x: float(fn(float(x), *g.params))


def _bisect(f, a: float, b: float, fa: float | None = None) -> float:
    """A root of f in [a, b] where f(a), f(b) have opposite signs, to machine precision."""
    fa = f(a) if fa is None else fa
    for _ in range(200):
        m = 0.5 * (a + b)
        if m <= min(a, b) or m >= max(a, b):
            break
        fm = f(m)
        if fm == 0.0:
            return m
        if (fm < 0) == (fa < 0):
            a, fa = m, fm
        else:
            b = m
    return 0.5 * (a + b)


def _roots(f, xs: np.ndarray, ys: np.ndarray) -> list[float]:
    """Roots of f: exact zeros among the samples, and refined sign changes between them."""
    out = [float(x) for x, y in zip(xs, ys) if y == 0.0]
    s = np.sign(ys)
    for i in np.nonzero(s[:-1] * s[1:] < 0)[0]:
        out.append(_bisect(f, float(xs[i]), float(xs[i + 1]), float(ys[i])))
    return sorted(out)


@dataclass
class Evaluation:
    """Results for one group (SI inside; `row()` gives user units)."""
    group: Group
    limit: float                   # m
    mass: float                    # kg
    K0: float                      # N/m, at x = 0
    K_min: float
    x_K_min: float
    K_max: float
    x_K_max: float
    F_limit: float                 # N, at x = +limit (the bearing capacity)
    positive: bool                 # K > 0 on the whole range
    equilibria: list = field(default_factory=list)   # [(x, K)] with F(x) = 0
    f_min: float | None = None     # Hz
    f_max: float | None = None
    ratio_min: float | None = None  # f / f(case 1) = sqrt(K / K_case1)
    ratio_max: float | None = None
    reason: str = ""
    notes: list = field(default_factory=list)

    @property
    def usable(self) -> bool:
        return self.positive

    @property
    def status(self) -> str:
        return "usable" if self.usable else "UNUSABLE"

    @property
    def stable_rests(self) -> list[float]:
        return [x for x, k in self.equilibria if k > 0]


def reference_stiffness() -> float:
    """K of Table 4 case 1 (the 10 kN/mm steel spring) at x = 0, N/m."""
    return float(stiffness(shipped().get(REFERENCE_GROUP), 0.0)[0])


def evaluate(g: Group, limit: float = DEFAULT_LIMIT, mass: float = DEFAULT_MASS,
             K_ref: float | None = None, samples: int = SAMPLES) -> Evaluation:
    """Evaluate one group over |x| <= limit (m) for a supported mass (kg)."""
    if not (math.isfinite(limit) and limit > 0):
        raise InputError("limit", limit / MM, "limit > 0 mm")
    if not (math.isfinite(mass) and mass > 0):
        raise InputError("mass", mass, "mass > 0 kg")
    F_fn, K_fn, dK_fn = isolator()
    xs = np.linspace(-limit, limit, samples | 1)
    xs[samples // 2] = 0.0
    Ks = stiffness(g, xs)
    dKs = stiffness_slope(g, xs)
    # Extrema of K: the ends, and the stationary points of K refined on dK/dx = 0.
    cand = [-limit, 0.0, limit, *_roots(_scalar(dK_fn, g), xs, dKs)]
    cand = np.array(sorted(set(cand)))
    Kc = stiffness(g, cand)
    allx, allK = np.concatenate([xs, cand]), np.concatenate([Ks, Kc])
    # K is even: of equal extrema report the one at the largest x (x >= 0, i.e. downward)
    i_min = int(np.lexsort((-allx, allK))[0])
    i_max = int(np.lexsort((-allx, -allK))[0])
    K0 = float(stiffness(g, 0.0)[0])
    F_limit = float(force(g, limit)[0])
    K_min, K_max = float(allK[i_min]), float(allK[i_max])
    positive = K_min > 0 and K0 > 0

    # Equilibria F = 0: every non-zero one of Eq. 4 lies inside |x| < L; search a bit wider.
    X = max(1.05 * g.L, 1.05 * limit)
    xe = np.linspace(-X, X, 4001)
    xe[2000] = 0.0
    eq = _roots(_scalar(F_fn, g), xe, force(g, xe))
    equilibria = [(x, float(stiffness(g, x)[0])) for x in eq]

    ev = Evaluation(group=g, limit=limit, mass=mass, K0=K0, K_min=K_min,
                    x_K_min=float(allx[i_min]), K_max=K_max, x_K_max=float(allx[i_max]),
                    F_limit=F_limit, positive=positive, equilibria=equilibria)
    if positive:
        K_ref = reference_stiffness() if K_ref is None else K_ref
        ev.f_min = math.sqrt(K_min / mass) / (2 * math.pi)
        ev.f_max = math.sqrt(K_max / mass) / (2 * math.pi)
        ev.ratio_min = math.sqrt(K_min / K_ref)
        ev.ratio_max = math.sqrt(K_max / K_ref)
    else:
        ev.reason = _reason(ev)
    if g.alpha > 0:
        x_free = g.L * math.sqrt(1.0 - g.l_hat**2)
        if x_free < limit:
            ev.notes.append(f"NSEs pass their free length at |x| = {x_free / MM:.2f} mm, inside "
                            f"the limit: beyond it they are in tension")
    return ev


def _reason(ev: Evaluation) -> str:
    kmm = ev.K0 / KN_PER_MM
    tol = 1e-12 * ev.group.Kv
    if ev.K0 < -tol:
        rests = [(x, k) for x, k in ev.equilibria if k > 0]
        if rests:
            xr = max(abs(x) for x, _ in rests)
            kr = min(k for _, k in rests) / KN_PER_MM
            where = (f"stable rests at x = ±{xr / MM:.2f} mm (F = 0, K = {kr:.2f} kN/mm), so the "
                     f"slab would snap away from its design position")
        else:
            where = "no stable rest found"
        return (f"negative stiffness at equilibrium, K(0) = {kmm:.2f} kN/mm: x = 0 is an unstable "
                f"equilibrium (bistable, snap-through); {where}")
    if ev.K0 <= tol:
        return f"zero stiffness at equilibrium, K(0) = {kmm:.3g} kN/mm: marginally stable"
    return (f"stiffness not positive on |x| <= {ev.limit / MM:g} mm: K = "
            f"{ev.K_min / KN_PER_MM:.2f} kN/mm at x = {ev.x_K_min / MM:.2f} mm")


# ---------------------------------------------------------------------------------------------
# Output: terminal table, CSV, Markdown

def _f(v, fmt=".2f", none="—"):
    return none if v is None else format(v, fmt)


def _geom(g: Group):
    """(L mm, l_hat) as shown: a linear spring has no NSE geometry."""
    if g.is_linear and not g.geometry_given:
        return None, None
    return g.L_mm, g.l_hat


def row(ev: Evaluation) -> dict:
    """One CSV row, user units in the headers."""
    g = ev.group
    L_mm, lh = _geom(g)
    rests = " ".join(f"{x / MM:+.4f}" for x in ev.stable_rests) if not ev.usable else ""
    return {
        "group": g.name, "source": g.source,
        "Kv [kN/mm]": f"{g.Kv_kN_per_mm:.6g}", "alpha [-]": f"{g.alpha:.6g}",
        "L [mm]": "" if L_mm is None else f"{L_mm:.6g}", "l_hat [-]": "" if lh is None else f"{lh:.6g}",
        "limit [mm]": f"{ev.limit / MM:.6g}", "mass [kg]": f"{ev.mass:.6g}",
        "K(0) [kN/mm]": f"{ev.K0 / KN_PER_MM:.6f}",
        "K_min [kN/mm]": f"{ev.K_min / KN_PER_MM:.6f}", "x at K_min [mm]": f"{ev.x_K_min / MM:.6f}",
        "K_max [kN/mm]": f"{ev.K_max / KN_PER_MM:.6f}", "x at K_max [mm]": f"{ev.x_K_max / MM:.6f}",
        "F(+limit) [kN]": f"{ev.F_limit / 1e3:.6f}",
        "K>0 on range": "yes" if ev.positive else "no",
        "f_min [Hz]": _f(ev.f_min, ".6f", ""), "f_max [Hz]": _f(ev.f_max, ".6f", ""),
        "f_min/f_case1 [-]": _f(ev.ratio_min, ".6f", ""), "f_max/f_case1 [-]": _f(ev.ratio_max, ".6f", ""),
        "status": ev.status, "stable rests [mm]": rests,
        "reason": ev.reason, "notes": "; ".join(ev.notes),
    }


def write_csv(evs: list[Evaluation], path: Path) -> Path:
    rows = [row(e) for e in evs]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


_USABLE_COLS = [("group", "", "l"), ("Kv", "kN/mm", "r"), ("alpha", "-", "r"), ("L", "mm", "r"),
                ("l_hat", "-", "r"), ("K(0)", "kN/mm", "r"), ("K min–max", "kN/mm", "r"),
                ("F(+limit)", "kN", "r"), ("K>0", "", "l"), ("f min–max", "Hz", "r"),
                ("f/f(case1)", "-", "r"), ("source", "", "l")]
_UNUSABLE_COLS = [("group", "", "l"), ("Kv", "kN/mm", "r"), ("alpha", "-", "r"), ("L", "mm", "r"),
                  ("l_hat", "-", "r"), ("K(0)", "kN/mm", "r"), ("K min", "kN/mm", "r"),
                  ("F(+limit)", "kN", "r"), ("reason", "", "l")]


def _params(g: Group) -> list[str]:
    L_mm, lh = _geom(g)
    return [g.name, f"{g.Kv_kN_per_mm:g}", f"{g.alpha:g}", _f(L_mm, "g"), _f(lh, "g")]


def _usable_cells(e: Evaluation) -> list[str]:
    return [*_params(e.group), f"{e.K0 / KN_PER_MM:.2f}",
            f"{e.K_min / KN_PER_MM:.2f}–{e.K_max / KN_PER_MM:.2f}", f"{e.F_limit / 1e3:.2f}",
            "yes", f"{e.f_min:.2f}–{e.f_max:.2f}", f"{e.ratio_min:.3f}–{e.ratio_max:.3f}",
            e.group.source]


def _unusable_cells(e: Evaluation) -> list[str]:
    return [*_params(e.group), f"{e.K0 / KN_PER_MM:.2f}", f"{e.K_min / KN_PER_MM:.2f}",
            f"{e.F_limit / 1e3:.2f}", e.reason]


def _heading(evs: list[Evaluation]) -> str:
    e = evs[0]
    return (f"QZS isolator groups over |x| <= {e.limit / MM:g} mm; supported mass {e.mass:g} kg "
            f"per isolator; F(+limit) = bearing capacity; f = sqrt(K/m)/(2 pi); "
            f"f/f(case1) = sqrt(K / 10 kN/mm) (Table 4 case 1)")


def _text_table(cols, rows) -> list[str]:
    heads = [c[0] for c in cols]
    units = [f"[{c[1]}]" if c[1] else "" for c in cols]
    widths = [max(len(h), len(u), *(len(r[i]) for r in rows)) for i, (h, u) in
              enumerate(zip(heads, units))]

    def line(cells):
        out = [(c.ljust(w) if col[2] == "l" else c.rjust(w))
               for c, w, col in zip(cells, widths, cols)]
        return "  ".join(out).rstrip()

    return [line(heads), line(units), "  ".join("-" * w for w in widths), *map(line, rows)]


def format_table(evs: list[Evaluation]) -> str:
    """The terminal table: usable groups, then the unusable ones with their reasons."""
    ok = [e for e in evs if e.usable]
    bad = [e for e in evs if not e.usable]
    out = [_heading(evs), ""]
    if ok:
        out += _text_table(_USABLE_COLS, [_usable_cells(e) for e in ok])
    else:
        out.append("(no usable group)")
    if bad:
        out += ["", "UNUSABLE (stiffness not positive on the range; not tabulated above):"]
        for e in bad:
            out.append(f"  {e.group.name}: {e.reason}")
    notes = [(e.group.name, n) for e in evs for n in e.notes]
    if notes:
        out += ["", "Notes:"] + [f"  {name}: {n}" for name, n in notes]
    return "\n".join(out)


def _md_table(cols, rows) -> list[str]:
    head = "| " + " | ".join(f"{c[0]} [{c[1]}]" if c[1] else c[0] for c in cols) + " |"
    sep = "|" + "|".join(":---" if c[2] == "l" else "---:" for c in cols) + "|"
    return [head, sep] + ["| " + " | ".join(r) + " |" for r in rows]


def format_markdown(evs: list[Evaluation]) -> str:
    ok = [e for e in evs if e.usable]
    bad = [e for e in evs if not e.usable]
    out = ["# QZS isolator parameter groups", "", _heading(evs) + ".", ""]
    if ok:
        out += ["## Usable groups", ""] + _md_table(_USABLE_COLS, [_usable_cells(e) for e in ok])
    if bad:
        out += ["", "## UNUSABLE groups", "",
                "Stiffness not positive at equilibrium or on the range; no frequency is given.", ""]
        out += _md_table(_UNUSABLE_COLS, [_unusable_cells(e) for e in bad])
    notes = [(e.group.name, n) for e in evs for n in e.notes]
    if notes:
        out += ["", "## Notes", ""] + [f"- {name}: {n}" for name, n in notes]
    return "\n".join(out) + "\n"


def curves(evs: list[Evaluation], span: float = 4.0 / 3.0, n: int = 801) -> dict:
    """x (m), K (N/m), F (N) of each group over |x| <= span * limit, for the plots."""
    out = {}
    for e in evs:
        x = np.linspace(-span * e.limit, span * e.limit, n)
        out[e.group.name] = (x, stiffness(e.group, x), force(e.group, x))
    return out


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
    p.add_argument("--out", default="results/qzs", metavar="DIR", help="output folder (default results/qzs)")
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

    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        written = [write_csv(evs, out / "qzs_groups.csv")]
        md = out / "qzs_groups.md"
        md.write_text(format_markdown(evs), encoding="utf-8")
        written.append(md)
        if not args.no_plots:
            from .plots_qzs import write_figures
            written += write_figures(evs, curves(evs), out)
    except OSError as exc:
        raise FileInputError(out, f"cannot write output ({exc.strerror or exc})") from None
    print("\nWrote:\n" + "\n".join(f"  {p}" for p in written))
    return 0
