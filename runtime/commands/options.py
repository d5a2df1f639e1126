"""Command-line flags shared by simulate, compare and the studies.
"""
from __future__ import annotations

from fstdyn.runtime.case.files import MAX_DT_OUT
from fstdyn.runtime.core import integrate


# ------------------------------------------------------------------------------ CLI overrides
def add_run_flags(p) -> None:
    """The integrator, model and run flags that apply_flags reads (simulate, compare, studies)."""
    p.add_argument("--method", default=None, metavar="|".join(integrate.METHODS),
                   help=f"integrator (default: {integrate.Options().method})")
    p.add_argument("--rtol", type=float, default=None, help="relative tolerance (CVODES/IDAS)")
    p.add_argument("--atol", type=float, default=None, help="absolute tolerance, m (CVODES/IDAS)")
    p.add_argument("--atol-v", type=float, default=None, dest="atol_v",
                   help=f"IDAS velocity tolerance, m/s (default {integrate.Options().atol_v:g})")
    p.add_argument("--dt", type=float, default=None, help="time step of Zhai's method, s")
    p.add_argument("--dt-out", type=float, default=None, dest="dt_out",
                   help=f"output step, s (<= {MAX_DT_OUT:g}: accelerations at >= 2 kHz)")
    p.add_argument("--class", type=int, default=None, dest="track_class", metavar="1..6",
                   help="FRA track class of the irregularity (default 5)")
    p.add_argument("--spec", default=None, metavar="SPEC.toml",
                   help="model spec tables ([model.rail] n_modes, [model.slab] n_slabs, ...)")
    add_reduced_flag(p, "the reduced model and run: one car over 13 slabs, 130 rail modes, "
                        "1.75 s (a quick look in seconds; not the paper's run)")
    p.add_argument("--duration", type=float, default=None, metavar="s",
                   help="simulated time, s (default 6.5)")
    p.add_argument("--speed", type=float, default=None, metavar="km/h",
                   help="train speed, km/h (default 80)")


def add_reduced_flag(p, help: str = "the reduced model: one car over 13 slabs, 130 rail "
                                    "modes (a quick look in seconds; not the paper's model)"):
    """--reduced (case.files.apply_flags reads it)."""
    p.add_argument("--reduced", action="store_true", help=help)


def add_output_flags(p, out_help: str = "results folder (default: results)",
                     plots_help: str = "tables and data files only",
                     quiet_help: str = "no stage lines or progress bar") -> None:
    """--out DIR, --no-plots and --quiet, as every command that writes results has them."""
    p.add_argument("--out", default="results", metavar="DIR", help=out_help)
    p.add_argument("--no-plots", action="store_true", help=plots_help)
    p.add_argument("--quiet", action="store_true", help=quiet_help)


def add_spec_command(sub, name: str, help: str, description: str, spec_help: str):
    """The parser of a command driven by one TOML spec file (positional SPEC.toml)."""
    p = sub.add_parser(name, help=help, description=description)
    p.add_argument("spec", metavar="SPEC.toml", help=spec_help)
    return p
