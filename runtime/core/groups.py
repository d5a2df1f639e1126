"""QZS isolator parameter groups: the shipped ones (paper Tables 1 and 4) and the user's.

A group is (Kv, alpha, L, l_hat) of the isolator law Eq. 4, held in SI (N/m, -, m, -). Files
and flags are in user units (kN/mm and mm), converted here, once. The file format (the
shipped `data/groups.toml` uses it too):

    [groups.NAME]
    Kv_kN_per_mm = 15.0        # PSE stiffness, kN/mm, > 0
    alpha = 0.8                # nKh / Kv, >= 0; 0 = linear steel spring
    L_mm = 10.0                # NSE free length, mm, > 0   (may be omitted when alpha = 0)
    l_hat = 0.6                # l / L, 0 < l_hat < 1       (may be omitted when alpha = 0)
    source = "where it is from"        # optional
    aliases = ["other", "names"]       # optional

Names are matched case-insensitively, aliases included.
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, replace
from functools import lru_cache
from importlib import resources
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:                                              # pragma: no cover
    import tomli as tomllib

from fstdyn.runtime.errors import FileInputError, InputError

KN_PER_MM = 1.0e6          # N/m per kN/mm
MM = 1.0e-3                # m per mm

# Geometry used for a linear spring whose file entry leaves L and l_hat out (Table 3's NSE
# values). With alpha = 0 the law is F = Kv x and they have no effect.
PLACEHOLDER_L = 10.0 * MM
PLACEHOLDER_L_HAT = 0.6

FIELDS = ("Kv_kN_per_mm", "alpha", "L_mm", "l_hat", "source", "aliases")

# Named selections accepted wherever a group name is.
SETS = {
    "table1": tuple(f"T1-{i}" for i in range(1, 11)),
    "table4": tuple(f"case{i}" for i in range(1, 6)),
}
SETS["all"] = SETS["table1"] + SETS["table4"]

REFERENCE_GROUP = "case1"  # Table 4 case 1, the 10 kN/mm steel spring: frequency ratios refer to it


class _Missing:
    def __str__(self) -> str:
        return "(missing)"


MISSING = _Missing()


@dataclass(frozen=True)
class Group:
    """One isolator parameter group, in SI."""
    name: str
    Kv: float                      # N/m
    alpha: float                   # -
    L: float                       # m
    l_hat: float                   # -
    source: str = ""
    aliases: tuple[str, ...] = field(default_factory=tuple)
    geometry_given: bool = True    # False: a linear spring with placeholder L, l_hat

    @property
    def is_linear(self) -> bool:
        return self.alpha == 0.0

    @property
    def params(self) -> tuple[float, float, float, float]:
        """Arguments after x of the generated functions: (Kv, alpha, L, l_hat) in SI."""
        return (self.Kv, self.alpha, self.L, self.l_hat)

    @property
    def Kv_kN_per_mm(self) -> float:
        return self.Kv / KN_PER_MM

    @property
    def L_mm(self) -> float:
        return self.L / MM

    def with_(self, **changes) -> "Group":
        """A copy with fields changed (SI values), validated like any other group."""
        g = replace(self, **changes)
        _check_si(g, where=f"group {g.name!r}")
        return g


def _number(label: str, value, allowed: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(label, value, allowed + " (a number)", where)
    v = float(value)
    if not math.isfinite(v):
        raise InputError(label, v, allowed + " (a finite number)", where)
    return v


def _check_si(g: Group, where: str) -> None:
    if not (math.isfinite(g.Kv) and g.Kv > 0):
        raise InputError("Kv", g.Kv / KN_PER_MM, "Kv > 0 kN/mm", where)
    if not (math.isfinite(g.alpha) and g.alpha >= 0):
        raise InputError("alpha", g.alpha, "alpha >= 0", where)
    if not (math.isfinite(g.L) and g.L > 0):
        raise InputError("L", g.L / MM, "L > 0 mm", where)
    if not (math.isfinite(g.l_hat) and 0 < g.l_hat < 1):
        raise InputError("l_hat", g.l_hat, "0 < l_hat < 1", where)


def make_group(name: str, Kv_kN_per_mm, alpha, L_mm=None, l_hat=None, *, source: str = "",
               aliases=(), where: str | None = None, labels: dict | None = None) -> Group:
    """Validate user-unit values and build a Group in SI.

    `labels` renames the parameters in error messages (e.g. the CLI's "--l-hat").
    L_mm and l_hat are required unless alpha == 0.
    """
    lab = {"Kv": "Kv_kN_per_mm", "alpha": "alpha", "L": "L_mm", "l_hat": "l_hat", **(labels or {})}
    where = where or f"group {name!r}"
    if Kv_kN_per_mm is None:
        raise InputError(lab["Kv"], MISSING, "a number > 0 (kN/mm), required", where)
    if alpha is None:
        raise InputError(lab["alpha"], MISSING, "a number >= 0 (0 = linear spring), required", where)
    Kv = _number(lab["Kv"], Kv_kN_per_mm, f"{lab['Kv']} > 0 kN/mm", where)
    if Kv <= 0:
        raise InputError(lab["Kv"], Kv, f"{lab['Kv']} > 0 kN/mm", where)
    a = _number(lab["alpha"], alpha, f"{lab['alpha']} >= 0", where)
    if a < 0:
        raise InputError(lab["alpha"], a, f"{lab['alpha']} >= 0 (0 = linear spring)", where)
    geometry_given = L_mm is not None or l_hat is not None
    if a > 0 or geometry_given:
        if L_mm is None:
            raise InputError(lab["L"], MISSING, "a number > 0 (mm), required when alpha > 0 "
                             "or l_hat is given", where)
        if l_hat is None:
            raise InputError(lab["l_hat"], MISSING, "0 < l_hat < 1, required when alpha > 0 "
                             "or L is given", where)
        L = _number(lab["L"], L_mm, f"{lab['L']} > 0 mm", where)
        if L <= 0:
            raise InputError(lab["L"], L, f"{lab['L']} > 0 mm", where)
        lh = _number(lab["l_hat"], l_hat, f"0 < {lab['l_hat']} < 1", where)
        if not 0 < lh < 1:
            raise InputError(lab["l_hat"], lh, f"0 < {lab['l_hat']} < 1 (open interval)", where)
        L_si = L * MM
    else:
        L_si, lh = PLACEHOLDER_L, PLACEHOLDER_L_HAT
    return Group(name=name, Kv=Kv * KN_PER_MM, alpha=a, L=L_si, l_hat=lh, source=source,
                 aliases=tuple(aliases), geometry_given=geometry_given)


class GroupSet:
    """Ordered groups with case-insensitive lookup by name or alias."""

    def __init__(self, groups=(), origin: str = "shipped groups"):
        self.groups: dict[str, Group] = {}
        self._index: dict[str, str] = {}
        self.origin = origin
        for g in groups:
            self.add(g)

    def add(self, g: Group, where: str | None = None) -> None:
        for key in (g.name, *g.aliases):
            k = key.casefold()
            if k in self._index or k in SETS:
                taken = self._index.get(k)
                what = f"already names group {taken!r}" if taken else "is a set name"
                raise InputError("group name", key, f"a name not already in use ({key!r} {what})",
                                 where or f"group {g.name!r}")
            self._index[k] = g.name
        self.groups[g.name] = g

    def merged(self, other: "GroupSet") -> "GroupSet":
        out = GroupSet(self.groups.values(), origin=self.origin)
        for g in other.groups.values():
            out.add(g, where=f"group {g.name!r} in {other.origin}")
        return out

    def __contains__(self, name: str) -> bool:
        return name.casefold() in self._index or name.casefold() in SETS

    def __iter__(self):
        return iter(self.groups.values())

    def __len__(self) -> int:
        return len(self.groups)

    def names(self) -> list[str]:
        return list(self.groups)

    def resolve(self, name: str) -> list[Group]:
        """The group(s) a name stands for: a group, an alias, or a set (table1, table4, all)."""
        k = name.casefold()
        if k in SETS:
            return [self.get(n) for n in SETS[k]]
        try:
            return [self.groups[self._index[k]]]
        except KeyError:
            known = ", ".join(self.names())
            raise InputError("group", name, f"a known group name or alias ({known}) or a set "
                             f"({', '.join(SETS)})") from None

    def get(self, name: str) -> Group:
        return self.resolve(name)[0]


def parse_groups(data: dict, origin: str) -> GroupSet:
    """Groups from a parsed TOML document (user units), validated."""
    extra = set(data) - {"groups"}
    if extra:
        bad = sorted(extra)[0]
        raise InputError("top-level key", bad, "only the table [groups.NAME] ...", origin)
    groups = data.get("groups")
    if not isinstance(groups, dict) or not groups:
        raise InputError("groups", groups if groups is not None else MISSING,
                         "a table of at least one group, [groups.NAME] with Kv_kN_per_mm, alpha, "
                         "L_mm, l_hat", origin)
    out = GroupSet(origin=origin)
    for name, entry in groups.items():
        where = f"group {name!r} in {origin}"
        if not isinstance(entry, dict):
            raise InputError(f"groups.{name}", entry, "a table with Kv_kN_per_mm, alpha, L_mm, "
                             "l_hat", origin)
        unknown = [k for k in entry if k not in FIELDS]
        if unknown:
            raise InputError("field", unknown[0], f"one of {', '.join(FIELDS)}", where)
        source = entry.get("source", "")
        if not isinstance(source, str):
            raise InputError("source", source, "a string", where)
        aliases = entry.get("aliases", [])
        if not (isinstance(aliases, list) and all(isinstance(a, str) and a for a in aliases)):
            raise InputError("aliases", aliases, "a list of non-empty strings", where)
        g = make_group(name, entry.get("Kv_kN_per_mm"), entry.get("alpha"), entry.get("L_mm"),
                       entry.get("l_hat"), source=source, aliases=aliases, where=where)
        out.add(g, where=where)
    return out


def read_toml(path) -> dict:
    """A user TOML file as a dict; unreadable, non-UTF-8 or malformed → FileInputError."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except OSError as exc:
        raise FileInputError(p, f"cannot be read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise FileInputError(p, "is not UTF-8 text") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FileInputError(p, f"malformed TOML: {exc}") from None


def load_file(path) -> GroupSet:
    """Groups from a user TOML file; any problem is an InputError/FileInputError."""
    return parse_groups(read_toml(path), origin=f"file {str(Path(path))!r}")


@lru_cache(maxsize=1)
def shipped() -> GroupSet:
    """The groups of Tables 1 and 4, from the package's data/groups.toml."""
    text = resources.files("fstdyn.runtime").joinpath("data/groups.toml").read_text("utf-8")
    return parse_groups(tomllib.loads(text), origin="shipped groups")
