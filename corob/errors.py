"""Which errors are the user's and which are corob's.

The command line (:func:`corob.cli.dispatch`) reports a :class:`UserError` as one line on
stderr and exits with status 2: the message names the option, the value and what is valid.
Every other exception is a bug in corob: the command says so, writes the traceback to a log
file (or shows it with ``--debug``) and exits with status 1. So a validation check raises a
:class:`UserError` (or a subclass: ``GenomeError``, ``PresetError``, ``EvolutionError``, the
app's input errors), never a bare ``ValueError``, and a broken invariant raises anything else.

A :class:`UserError` is a ``ValueError``, so library code that catches ``ValueError`` for bad
arguments keeps working. :class:`SetupError` is the user's machine lacking something a command
needs (an optional package, an audio device, a GL backend); it is also a ``RuntimeError``.
"""

from __future__ import annotations

__all__ = ["UserError", "SetupError", "PresetWarning", "EXIT_USER_ERROR", "EXIT_BUG"]

#: Exit status of a command refused for its input (argparse uses the same).
EXIT_USER_ERROR = 2
#: Exit status of a command stopped by a bug in corob.
EXIT_BUG = 1


class UserError(ValueError):
    """Bad input from the user: a one-line message naming the option or file, the value and what is valid."""


class SetupError(UserError, RuntimeError):
    """The machine lacks what a command needs (an optional package, a device, a GL backend); says how to get it."""


class PresetWarning(UserWarning):
    """A preset folder or file that is skipped (the others still work); the CLI shows it as one line.
    Here, not in :mod:`corob.presets`, so the command line can say it without importing the measures."""
