"""User-facing errors of the fstdyn command.

Anything the user typed or wrote in a file that cannot be used raises `InputError`; the CLI
turns it into one line on stderr naming the parameter, the value and what is allowed, and
exits with status 2. Nothing the user can get wrong should reach them as a traceback.
"""
from __future__ import annotations

import math

EXIT_INPUT = 2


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
    """Base class of errors the CLI reports as one line (exit status `exit_status`)."""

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


class FileInputError(FstdynError, ValueError):
    """A user file cannot be read or parsed (missing, unreadable, malformed TOML)."""

    exit_status = EXIT_INPUT

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(self.message)

    @property
    def message(self) -> str:
        return " ".join(f"file {self.path!r}: {self.problem}".split())

    def __str__(self) -> str:
        return self.message
