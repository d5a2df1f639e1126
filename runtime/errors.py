"""User-facing errors of the fstdyn command, and the one mapping of exceptions to messages.

Anything the user typed or wrote in a file that cannot be used raises `InputError`; the CLI
turns it into one line on stderr naming the parameter, the value and what is allowed, and
exits with status 2. Nothing the user can get wrong should reach them as a traceback.

`describe(exc)` is the one place that says which exceptions the user sees as one line and
with which exit status; `fstdyn.runtime.cli.main` uses it:

    InputError, FileInputError, a model SpecError     2   bad input
    OutputError (an unusable results folder)           2   names the folder and the cause
    RunError, OptimizeError (any FstdynError)          1   the run or optimisation failed
    StaleArtefactError (a stale or damaged artefact)   1   names the folder and what to do
    OSError (a full disk, a folder that vanished)      1   names the path and the cause
    MemoryError (a model too large for the machine)    1   says what to make smaller
    KeyboardInterrupt (or an error it caused)          130
    anything else                                      None: a bug, its traceback shows

This module sits at the bottom of runtime/ and imports none of it, nor the artefact store:
SpecError and StaleArtefactError are recognised by their class names and modules.
"""
from __future__ import annotations

import math
import re

EXIT_FAILURE = 1
EXIT_INPUT = 2
EXIT_INTERRUPTED = 130

#: (module, class name) of the errors defined outside runtime/ that the user can cause.
SPEC_ERROR = ("fstdyn.generated.spec", "SpecError")
STALE_ARTEFACT_ERROR = ("fstdyn.generated.store", "StaleArtefactError")
#: What to do about a stale or damaged artefact.
STALE_ARTEFACT_HINT = "delete the folder or run `fstdyn generate`"


def _show(value) -> str:
    """A value as the user would recognise it (floats without noise, strings quoted)."""
    if isinstance(value, float):
        if math.isfinite(value) and value == int(value) and abs(value) < 1e15:
            return f"{value:g}"
        return repr(value)
    if isinstance(value, str):
        return repr(value)
    return str(value)


class FstdynError(Exception):
    """Base class of the errors the user can act on: the CLI reports them as one line (exit
    status `exit_status`), and the Python API raises them with that line as their message.

    >>> try:
    ...     fstdyn.Case.table4("case4").with_isolator(l_hat=1.2)
    ... except fstdyn.FstdynError as exc:
    ...     print(exc)         # l_hat = 1.2: allowed 0 < l_hat < 1 (open interval)
    """

    exit_status = 1


class InputError(FstdynError, ValueError):
    """A parameter has a value outside what is allowed.

    InputError("l_hat", 1.2, "0 < l_hat < 1", where="group 'mine'") reads
    "l_hat = 1.2 (group 'mine'): allowed 0 < l_hat < 1".
    """

    exit_status = EXIT_INPUT

    def __init__(self, parameter: str, value, allowed: str, where: str | None = None):
        self.parameter = parameter
        self.value = value
        self.allowed = allowed
        self.where = where
        super().__init__(self.message)

    @property
    def message(self) -> str:
        where = f" ({self.where})" if self.where else ""
        text = f"{self.parameter} = {_show(self.value)}{where}: allowed {self.allowed}"
        return " ".join(text.split())          # always one line

    def __str__(self) -> str:
        return self.message


class PathError(FstdynError):
    """A problem with a path the user gave: one line, ``<what> '<path>': <problem>``."""

    exit_status = EXIT_INPUT
    what = "path"

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(self.message)

    @property
    def message(self) -> str:
        return " ".join(f"{self.what} {self.path!r}: {self.problem}".split())

    def __str__(self) -> str:
        return self.message


class FileInputError(PathError, ValueError):
    """A user file cannot be read or parsed (missing, unreadable, malformed TOML)."""

    what = "file"


class OutputError(PathError):
    """The results folder cannot be used: it cannot be created, is a file, is not writable or
    lacks the free space the results need. Raised before any work starts."""

    what = "results folder"


# ------------------------------------------------------------------------------ mapping
def one_line(text: str) -> str:
    return " ".join(str(text).split())


def is_a(exc: BaseException, module_and_name: tuple[str, str]) -> bool:
    """Whether exc is an instance of the class (module, name), without importing it."""
    return any((c.__module__, c.__name__) == module_and_name for c in type(exc).__mro__)


def _stale_artefact(exc: BaseException) -> str:
    """The store's own text (it names the artefact folder), with one piece of advice."""
    text = re.sub(r"[;,.]?\s*delete the folder to regenerate it\.?$", "", one_line(exc))
    path = getattr(exc, "path", None)
    if path is not None and str(path) not in text:
        text = f"artefact {path}: {text}"
    return f"{text} (a stale or damaged artefact: {STALE_ARTEFACT_HINT})"


def os_error_line(exc: OSError) -> str:
    """An OS error as one line naming the path(s) and the cause, e.g. "'/r/case1/x.npz': No
    space left on device"."""
    cause = exc.strerror or one_line(exc) or type(exc).__name__
    paths = " -> ".join(repr(str(p)) for p in (exc.filename, exc.filename2) if p is not None)
    return one_line(f"{paths}: {cause}" if paths else cause)


def interrupted(exc: BaseException) -> bool:
    """Whether exc is a Ctrl-C, or an error raised because one came: a KeyboardInterrupt inside
    a CasADi call comes back as a SystemError ("returned a result with an exception set") whose
    cause is the KeyboardInterrupt."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def describe(exc: BaseException) -> tuple[str, int] | None:
    """(one-line message, exit status) of an exception the user can act on; None for any
    other (a bug: let its traceback show)."""
    if interrupted(exc):
        return "interrupted", EXIT_INTERRUPTED
    if isinstance(exc, FstdynError):
        return one_line(exc), exc.exit_status
    if is_a(exc, SPEC_ERROR):
        return one_line(exc), EXIT_INPUT
    if is_a(exc, STALE_ARTEFACT_ERROR):
        return _stale_artefact(exc), EXIT_FAILURE
    if isinstance(exc, OSError):
        return os_error_line(exc), EXIT_FAILURE
    if isinstance(exc, MemoryError):
        return (f"out of memory ({one_line(exc) or 'MemoryError'}): the model or run is too large "
                f"for this machine; fewer rail modes or slabs, or a shorter run"), EXIT_FAILURE
    return None


class IncompleteRunWarning(UserWarning):
    """A simulation stopped before the end of its analysis window (the integration failed):
    its result is kept, with ``complete`` False and no safety check passed.

    >>> import warnings; warnings.simplefilter("error", IncompleteRunWarning)   # doctest: +SKIP
    """
