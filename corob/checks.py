"""Checking user-given values: one spec per kind of value, used by the command line and the library alike.

A spec (:class:`Number`, :class:`Integer`, :class:`Choice`-like helpers below) says what is
valid once.  The command line passes it to argparse as ``type=`` (a bad value is one line,
``corob play: error: argument --i-dc: must be a number in [0, 1.5] (the brain-stem drive
I_DC), got '1e6'``, exit status 2); the library calls :meth:`Number.check` at its public entry
points (``ValueError: i_dc must be a number in [0, 1.5] (the brain-stem drive I_DC), got
1000000.0``), so a notebook reads the same words as the terminal.

The ranges are those that mean something for this robot, not merely those that do not crash:
the drive I_DC outside [0, 1.5] only saturates or silences the neurons, a stimulus at 10^9
times the natural period never arrives, and so on.
"""

from __future__ import annotations

import argparse
import math
import numbers
import os

from corob.errors import UserError

__all__ = ["Number", "Integer", "is_number", "available_cores", "nonempty_name", "workers_arg", "window_arg",
           "check_workers", "I_DC", "THETA_C", "RENDER_S", "THETA_C_AMPLITUDE", "RATIO", "T0_S", "JITTER",
           "DURATION_S", "TIME_S", "SEED", "REPEATS", "CPG_STEPS", "BURN_IN", "MAX_LAG", "FPS", "PIXELS",
           "SKIP_EVERY", "POP", "GENERATIONS", "PARTITIONS", "PROBABILITY", "COUNT", "MAX_CPG_STEPS"]


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


class Number:
    """A finite real number, optionally within bounds (``lo``/``hi``; ``lo_open``: strictly above ``lo``)."""

    def __init__(self, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
                 meaning: str = ""):
        self.lo, self.hi, self.lo_open, self.meaning = lo, hi, lo_open, meaning
        self.__name__ = "number"  # argparse names a type by its __name__

    @property
    def valid(self) -> str:
        """What is valid, in words: ``a number in [0, 1.5] (the brain-stem drive I_DC)``."""
        lo, hi = self.lo, self.hi
        if lo is not None and hi is not None:
            rng = f"in {'(' if self.lo_open else '['}{_fmt(lo)}, {_fmt(hi)}]"
        elif lo is not None:
            rng = f"{'>' if self.lo_open else '>='} {_fmt(lo)}"
        elif hi is not None:
            rng = f"<= {_fmt(hi)}"
        else:
            rng = "(finite)"
        return f"a number {rng}" + (f" ({self.meaning})" if self.meaning else "")

    def _ok(self, v: float) -> bool:
        if not math.isfinite(v):
            return False
        if self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo):
            return False
        return self.hi is None or v <= self.hi

    def check(self, value, name: str) -> float:
        """``value`` as a float, or a ValueError ``NAME must be <valid>, got VALUE``."""
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise UserError(f"{name} must be {self.valid}, got {value!r}")
        v = float(value)
        if not self._ok(v):
            raise UserError(f"{name} must be {self.valid}, got {value!r}")
        return v

    def __call__(self, text: str) -> float:
        """The argparse ``type=``: parse and check a command-line word."""
        try:
            v = float(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"must be {self.valid}, got {text!r}") from None
        if not self._ok(v):
            raise argparse.ArgumentTypeError(f"must be {self.valid}, got {text!r}")
        return v


class Integer:
    """A whole number within bounds; ``also``: further single values that are valid (e.g. 0 for none)."""

    def __init__(self, lo: int | None = None, hi: int | None = None, *, also=(), meaning: str = "",
                 multiple_of: int = 1):
        self.lo, self.hi, self.also, self.meaning, self.multiple_of = lo, hi, tuple(also), meaning, multiple_of
        self.__name__ = "whole number"

    @property
    def valid(self) -> str:
        lo, hi = self.lo, self.hi
        if hi is not None and hi >= 2**62:  # a machine limit, not a meaning: not worth a 19-digit number
            hi = None
        if lo is not None and hi is not None:
            rng = f"in [{lo}, {hi}]"
        elif lo is not None:
            rng = f">= {lo}"
        elif hi is not None:
            rng = f"<= {hi}"
        else:
            rng = ""
        kind = "a whole number" if self.multiple_of == 1 else f"a multiple of {self.multiple_of}"
        alt = "".join(f" or {a}" for a in self.also)
        return f"{kind} {rng}{alt}".replace("  ", " ").rstrip() + (f" ({self.meaning})" if self.meaning else "")

    def _ok(self, v: int) -> bool:
        if v in self.also:
            return True
        if self.lo is not None and v < self.lo:
            return False
        if self.hi is not None and v > self.hi:
            return False
        return v % self.multiple_of == 0

    def check(self, value, name: str) -> int:
        """``value`` as an int, or a ValueError ``NAME must be <valid>, got VALUE``."""
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise UserError(f"{name} must be {self.valid}, got {value!r}")
        v = int(value)
        if not self._ok(v):
            raise UserError(f"{name} must be {self.valid}, got {value!r}")
        return v

    def __call__(self, text: str) -> int:
        try:
            v = int(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"must be {self.valid}, got {text!r}") from None
        if not self._ok(v):
            raise argparse.ArgumentTypeError(f"must be {self.valid}, got {text!r}")
        return v


def is_number(v) -> bool:
    """A finite real number given as one (an int or float, not a bool, not a string)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def available_cores() -> int:
    """The cores this process may run on (its affinity mask, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


def workers_arg(text: str) -> int:
    """``--workers``: a whole number >= 1; whether it exceeds the cores is decided with ``--oversubscribe``
    (:func:`check_workers`), after parsing, since argparse types see one option at a time."""
    return Integer(1, meaning="parallel evaluations")(text)


workers_arg.__name__ = "whole number"


def check_workers(workers: int | None, oversubscribe: bool, option: str = "--workers") -> None:
    """Refuse more workers than cores unless asked: each is a process with its own MuJoCo body and memory."""
    cores = available_cores()
    if workers is not None and workers > cores and not oversubscribe:
        raise UserError(f"{option} must be a whole number in [1, {cores}] (the cores available; add "
                         f"--oversubscribe to run more processes than cores), got {workers}")


def nonempty_name(text: str) -> str:
    """A name that is not empty or blank (``--preset ''`` would otherwise fall back to the default)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"must be a preset name (see `corob presets`), got {text!r}")
    return text


nonempty_name.__name__ = "name"


def window_arg(text: str) -> tuple[float, float]:
    """``ON:OFF`` seconds with 0 <= ON < OFF, both finite (``--stim-window``)."""
    on_s, sep, off_s = text.partition(":")
    try:
        on, off = float(on_s), float(off_s)
    except ValueError:
        on = off = math.nan
    if not sep or not (math.isfinite(on) and math.isfinite(off) and 0 <= on < off):
        raise argparse.ArgumentTypeError(f"must be ON:OFF seconds with 0 <= ON < OFF (e.g. 8:16), got {text!r}")
    return on, off


window_arg.__name__ = "window"

#: Longest recorded series ``cpg-props`` analyses: one genome's trace and its autocorrelation at
#: this length take about 0.5 GB; the batch shrinks so that longer runs stay within 1 GB.
MAX_CPG_STEPS = 1_000_000

I_DC = Number(0.0, 1.5, meaning="the brain-stem drive I_DC")
THETA_C = Number(-0.2, 0.2, meaning="the body-tilt command theta_C, action units")
THETA_C_AMPLITUDE = Number(0.0, 0.2, meaning="the theta_C amplitude, action units")
RATIO = Number(0.1, 10.0, meaning="stimulus period / natural period")
T0_S = Number(0.05, 30.0, meaning="the natural period in s")
JITTER = Number(0.0, 0.25, meaning="the sd of each beat's displacement, a fraction of the period")
DURATION_S = Number(0.1, 1e9, meaning="seconds, at least one 0.1 s decision")
RENDER_S = Number(0.1, 3600.0, meaning="seconds of simulation to film")
TIME_S = Number(0.0, 1e9, meaning="seconds")
SEED = Integer(0, 2**63 - 1, meaning="a seed")
REPEATS = Integer(1, 1000, meaning="evaluations")
COUNT = Integer(1, 10**6)
CPG_STEPS = Integer(1, MAX_CPG_STEPS, meaning="CPG steps; longer series do not fit a 1 GB memory bound")
BURN_IN = Integer(0, 10**7, meaning="CPG steps")
MAX_LAG = Integer(8, MAX_CPG_STEPS, meaning="the largest lag searched, CPG steps; a gait period is longer than 7")
FPS = Integer(1, 100, meaning="frames per second")
PIXELS = Integer(16, 4096, meaning="pixels")
SKIP_EVERY = Integer(2, 10**6, also=(0,), meaning="drop every n-th impulse; 0: none")
POP = Integer(4, 100_000, multiple_of=4, meaning="NSGA-III's population")
GENERATIONS = Integer(1, 1_000_000)
PARTITIONS = Integer(1, 100, meaning="NSGA-III reference-point partitions")
PROBABILITY = Number(0.0, 1.0)
