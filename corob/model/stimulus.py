"""Stimuli: impulse trains I_in and their causal low-pass I_f (docs/model.md §3.3).

An impulse train is a per-CPG-step array holding 1 where an impulse falls and 0 elsewhere.
The reference's periodic trains (period rounded to whole steps, seeded jitter, every n-th
impulse removed) and trains built from arbitrary onset times (taps, audio onsets) are both
here, so the app, the evaluation and the notebooks all feed the filter the same way.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

from corob import checks, units
from corob.errors import UserError
from corob.model.genome import IMPULSE_HEIGHT

__all__ = ["impulse_train", "onset_steps", "onsets_to_train", "lowpass", "stimulus_period_steps"]


def _check_int(name, value, minimum):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise UserError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def stimulus_period_steps(ratio: float, t0_s: float) -> int:
    """The delivered period in whole CPG steps for a stimulus at ``ratio`` x the natural period ``t0_s``."""
    positive = checks.Number(0.0, lo_open=True)
    ratio, t0_s = positive.check(ratio, "ratio"), positive.check(t0_s, "t0_s")
    if not math.isfinite(ratio * t0_s):
        raise UserError(f"ratio x t0_s must be a finite period in s, got ratio={ratio!r}, t0_s={t0_s!r}")
    return units.period_steps(ratio * t0_s)


def impulse_train(period_steps: int, n_steps: int, skip_every=4, jitter: float = 0.0, seed=None) -> np.ndarray:
    """The reference's periodic impulse train (docs/model.md §3.3), shape (n_steps,), values 0 or 1.

    Impulses at 0, P, 2P, ... < n_steps, each moved by round(N(0, jitter * P)) steps (one
    vector draw from ``default_rng(seed)``, made even when jitter is 0; rounding half to
    even); moved indices outside [0, n_steps) are dropped; then every ``skip_every``-th impulse
    counting from the first (positions 0, n, 2n, ...) is removed.  ``skip_every`` None or 0
    removes none.
    """
    period_steps = _check_int("period_steps", period_steps, 1)
    n_steps = _check_int("n_steps", n_steps, 0)
    if isinstance(jitter, (bool, np.bool_)) or not isinstance(jitter, (int, float, np.integer, np.floating)) \
            or not np.isfinite(jitter) or jitter < 0:
        raise UserError(f"jitter must be a non-negative fraction of the period, got {jitter!r}")
    if skip_every not in (None, 0):
        skip_every = _check_int("skip_every", skip_every, 1)
    idx = np.arange(0, n_steps, period_steps)
    noise = np.random.default_rng(seed).normal(0.0, jitter * period_steps, idx.size)
    idx = idx + np.round(noise).astype(np.int64)
    idx = idx[(idx >= 0) & (idx < n_steps)]
    train = np.zeros(n_steps)
    train[idx] = 1.0
    if skip_every:
        train[idx[::skip_every]] = 0.0
    return train


#: An onset exactly on a step boundary (k * STEP_S, as analysis.onset_times returns) must land in
#: step k; the division can round it to just below k.
_ON_BOUNDARY = 1e-9


def onset_steps(onset_times_s, start_s: float = 0.0) -> np.ndarray:
    """The CPG step each onset falls in, int64, the shape of ``onset_times_s``: step k covers
    [start_s + k * STEP_S, start_s + (k + 1) * STEP_S).  The one rule for files, taps and the live session."""
    t = np.asarray(onset_times_s, dtype=np.float64)
    return np.floor((t - start_s) / units.STEP_S + _ON_BOUNDARY).astype(np.int64)


def onsets_to_train(onset_times_s, n_steps: int, *, start_s: float = 0.0) -> np.ndarray:
    """An impulse train from onset times (taps, audio onsets), shape (n_steps,), values 0 or 1.

    Each onset becomes an impulse at the CPG step it falls in: step k covers
    [start_s + k * STEP_S, start_s + (k + 1) * STEP_S).  Onsets outside the span are dropped.
    """
    n_steps = _check_int("n_steps", n_steps, 0)
    t = np.asarray(onset_times_s, dtype=np.float64).ravel()
    if not np.all(np.isfinite(t)):
        raise UserError("onset times must be finite numbers of seconds")
    k = onset_steps(t, start_s)
    k = k[(k >= 0) & (k < n_steps)]
    train = np.zeros(n_steps)
    train[k] = 1.0
    return train


def lowpass(train, rate: float) -> np.ndarray:
    """I_f of docs/model.md §3.3: I_f[n] = sum over impulses n_k <= n of 100 f exp(-f (n - n_k)), f = rate * 0.16.

    ``rate`` is the filter's Gamma (1/cu).  Each impulse jumps to 100 f and decays by exp(-f)
    a step; the impulse height 100 is included.  Causal: I_f[n] includes an impulse at n.
    """
    x = np.asarray(train, dtype=np.float64)
    if x.ndim != 1:
        raise UserError(f"train must be 1-D, got shape {x.shape}")
    if not rate > 0:
        raise UserError(f"rate (the filter's Gamma) must be positive, got {rate!r}")
    f = rate * units.DT_CU
    return lfilter([IMPULSE_HEIGHT * f], [1.0, -np.exp(-f)], x)
