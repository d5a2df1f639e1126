"""The `fstdyn` command: a dispatcher over subcommands, one module each.

A subcommand module has `register(subparsers)`, which adds its parser and sets
`func=<function(args) -> int>` as a default. To add one (generate, simulate, compare,
optimize, ...), write the module and add its name to SUBCOMMANDS; nothing else changes here.

Errors the user can cause (bad values, unknown names, unreadable or malformed files, bad
arguments) end as one line on stderr and exit status 2, never a traceback; which exceptions
end so, and with which status, is `fstdyn.runtime.errors.describe`.
"""
from __future__ import annotations

import argparse
import difflib
import importlib
import os
import re
import sys
import warnings

from fstdyn.runtime import provenance
from fstdyn.runtime.errors import (EXIT_INPUT, EXIT_INTERRUPTED, FstdynError, IncompleteRunWarning,
                                   describe)

SUBCOMMANDS = (
    "fstdyn.runtime.commands.qzs",        # fstdyn qzs
    "fstdyn.runtime.commands.generate",   # fstdyn generate
    "fstdyn.runtime.commands.simulate",   # fstdyn simulate, fstdyn compare
    "fstdyn.runtime.commands.study",      # fstdyn ensemble, fstdyn sweep
    "fstdyn.runtime.commands.optimize",   # fstdyn optimize
    "fstdyn.runtime.commands.dynamics",   # fstdyn modes, fstdyn frf
    "fstdyn.runtime.commands.design",     # fstdyn design
)


class _UsageError(FstdynError):
    """A bad command line (argparse's message), reported by the program that parsed it."""

    exit_status = EXIT_INPUT

    def __init__(self, prog: str, message: str):
        self.prog = prog
        super().__init__(message)


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (with a pointer to --help), not usage + exit."""

    def error(self, message):
        bad = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if bad:                                      # a mistyped command: name the closest
            choices = re.findall(r"'([^']*)'", bad.group(2))
            near = difflib.get_close_matches(bad.group(1), choices, n=1)
            message += f"; did you mean {near[0]}?" if near else ""
        raise _UsageError(self.prog, f"{message} (see '{self.prog} --help')")


#: The shell's status of a command whose output pipe closed (128 + SIGPIPE).
EXIT_BROKEN_PIPE = 141


def version_line() -> str:
    """What `fstdyn --version` prints: the version, the git commit when fstdyn runs from a
    checkout, and the versions that can change a result, e.g. ``fstdyn 0.2.0 (commit abc123,
    Python 3.11.7, CasADi 3.7.2, SymPy 1.14.0, NumPy 2.4.6, Matplotlib 3.10.0)``."""
    v = provenance.versions()
    commit = provenance.git_commit()
    parts = ([f"commit {commit[:12]}{'+dirty' if commit.endswith('+dirty') else ''}"]
             if commit else []) + [f"Python {v['python']}", f"CasADi {v['casadi']}",
                                   f"SymPy {v['sympy']}", f"NumPy {v['numpy']}",
                                   f"Matplotlib {v['matplotlib']}"]
    return f"fstdyn {provenance.version()} ({', '.join(parts)})"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="fstdyn", description="Vehicle–floating-slab-track dynamics on "
                     "nonlinear quasi-zero-stiffness isolators (Zhao et al.).")
    parser.add_argument("--version", action="store_true",
                        help="print the fstdyn, Python and dependency versions and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in SUBCOMMANDS:
        importlib.import_module(name).register(sub)
    parser.commands = sub.choices                   # name -> the command's parser
    return parser


def _unrecognized(parser: argparse.ArgumentParser, extra: list[str]) -> _UsageError:
    """The usage error for arguments `parser` does not know, naming its closest option."""
    options = [o for a in parser._actions for o in a.option_strings]
    near = [m for e in extra if e.startswith("--")
            for m in difflib.get_close_matches(e.split("=")[0], options, n=1, cutoff=0.8)]
    hint = f"; did you mean {', '.join(near)}?" if near else ""
    return _UsageError(parser.prog, f"unrecognized arguments: {' '.join(extra)}{hint} "
                                    f"(see '{parser.prog} --help')")


def main(argv: list[str] | None = None) -> int:
    """Run the command; return the exit status (0 ok, 1 failed, 2 bad input, 130 interrupted)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = None
    try:
        parser = build_parser()
        args, extra = parser.parse_known_args(argv)
        if extra:                       # reported by the command they were given to
            raise _unrecognized(parser.commands.get(args.command, parser), extra)
        if args.version:
            print(version_line())
            return 0
        if getattr(args, "func", None) is None:
            parser.print_help(sys.stderr)
            return EXIT_INPUT
        with warnings.catch_warnings():      # the commands report an incomplete run themselves
            warnings.simplefilter("ignore", IncompleteRunWarning)
            return int(args.func(args) or 0)
    except BrokenPipeError:                 # the reader went away (`fstdyn qzs | head`)
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except OSError:
            pass
        return EXIT_BROKEN_PIPE
    except (Exception, KeyboardInterrupt) as exc:
        known = describe(exc)
        if known is None:
            raise                                   # a bug: its traceback is the report
        message, status = known
        cmd = getattr(args, "command", None)
        prog = exc.prog if isinstance(exc, _UsageError) else f"fstdyn {cmd}" if cmd else "fstdyn"
        kind = "" if status == EXIT_INTERRUPTED else "error: "
        print(f"{prog}: {kind}{message}", file=sys.stderr)
        return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
