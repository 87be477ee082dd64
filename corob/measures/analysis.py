"""Measures of a CPG run: period, inter-limb correlation, gait, Q score, entrainment.

Pure functions, arrays in, arrays or floats out, no I/O.  Neuron traces ``u`` have shape
``(steps, 4, 3)``: limbs 0=LH, 1=RH, 2=LF, 3=RF; neurons 0=A, 1=B, 2=IN, as returned by
``corob.model.cpg.CPG.record`` (``u[k]`` is the state after k+1 steps).  Sample k of a trace and
of a stimulus train both sit at time ``k * dt_s``; every conversion between steps, seconds
and CPG time units goes through :mod:`corob.units`.

What follows the reference (docs/model.md sections 5, 6) and where corob departs (docs/model.md §11.2):

* :func:`period_steps` returns the true autocorrelation lag.  The reference reports one
  step less (docs/model.md §6.1, 10 item 3); :func:`reference_period_steps` converts.
* :func:`limb_correlation` returns 0, never NaN, for a limb at rest (docs/model.md §11.2 item 8).
* :func:`q_score` divides by the delivered stimulus period by default (docs/model.md §11.2 item 7);
  ``paper=True`` gives the reference's ``ratio * T0``.
* :func:`phase_locking_value` and :func:`nm_locking` are corob's own measures; the paper
  has no event-based locking measure.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy import fft as sp_fft
from scipy import signal as sp_signal

from corob import units
from corob.model.adaptive import tempo_starts

__all__ = [
    "GAITS",
    "LIMB_SIGNS",
    "MIN_LAG_STEPS",
    "limb_signal",
    "BeatLock",
    "beat_lock",
    "lock_events",
    "period_steps",
    "period_steps_batch",
    "period_s",
    "reference_period_steps",
    "max_lag_steps",
    "limb_correlation",
    "gait_label",
    "gait_labels",
    "delivered_period_s",
    "q_score",
    "q_score_paper",
    "sigma0",
    "wavelet_sync",
    "event_times",
    "onset_times",
    "stimulus_phase",
    "gait_phase_from_events",
    "gait_phase_from_signal",
    "phase_locking_value",
    "NMLock",
    "nm_locking",
    "nm_locking_phases",
    "EntrainmentScores",
    "entrainment_scores",
    "leg_swing",
    "swing_ratio",
    "gait_kept",
    "filter_objectives",
    "limb_locking",
    "stimulated_run_scores",
    "UPRIGHT_H",
    "FilterResult",
    "is_upright",
    "MIN_SWING_RATIO",
]

#: Gait labels of docs/model.md §6.3, in the order the paper tables them.
GAITS: tuple[str, ...] = ("walk", "trot", "pace", "bound")

#: The reference's ``limbamp`` sign per limb (LH, RH, LF, RF), docs/model.md §6.1.  Kept so that the
#: correlation indices map to gaits exactly as in the paper's labelling (docs/model.md §6.3).
LIMB_SIGNS = np.array([-1.0, 1.0, -1.0, 1.0])

#: Shortest lag searched for a period, in CPG steps.  The reference's ``mindelay`` is
#: round(1 cu / dt) = 6 steps, but its slice starts one past zero lag's index, so the first
#: lag it actually examines is 7 (docs/model.md §6.1).
MIN_LAG_STEPS: int = round(1.0 / units.DT_CU) + 1

# Gait per flattened upper-triangle index i*4 + j of the 4x4 correlation matrix (docs/model.md §6.2, 6.3).
_PAIR_GAIT = {1: "trot", 11: "trot", 2: "pace", 7: "pace", 3: "bound", 6: "bound"}
_WALK_BELOW = 0.3

# Values within this fraction of the zero-lag energy count as ties, so that FFT round-off
# cannot break the reference's first-maximum rule (np.correlate's own error is ~1e-13).
_TIE_RTOL = 1e-10
# A differenced leg signal whose std is below this fraction of its scale is "at rest".
_REST_RTOL = 1e-12


#: Neuron outputs beyond this (or non-finite) mean the network diverged: no period, no correlation.
_DIVERGED = 1e100


def _relu(x):
    return np.maximum(x, 0.0)


def _check_u(u, name="u", batch=False) -> np.ndarray:
    a = np.asarray(u, dtype=float)
    ndim = 4 if batch else 3
    if a.ndim != ndim or a.shape[-2:] != (4, 3):
        want = "(B, steps, 4, 3)" if batch else "(steps, 4, 3)"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    return a


# ---------------------------------------------------------------------------------------
# Period (docs/model.md §6.1)


def limb_signal(u) -> np.ndarray:
    """Complex limb signal z_i = s_i * (h(u_A,i) + 1j * h(u_B,i)), docs/model.md §6.1.

    ``u``: shape ``(..., 4, 3)``.  Returns complex, shape ``(..., 4)``; s = :data:`LIMB_SIGNS`.
    """
    a = np.asarray(u, dtype=float)
    if a.shape[-2:] != (4, 3):
        raise ValueError(f"u must have shape (..., 4, 3), got {a.shape}")
    return LIMB_SIGNS * (_relu(a[..., 0]) + 1j * _relu(a[..., 1]))


def _segment_start(n: int, start_fraction: float) -> int:
    if not 0.0 <= start_fraction < 1.0:
        raise ValueError(f"start_fraction must be in [0, 1), got {start_fraction!r}")
    return int(round(start_fraction * n))  # Python round, as the reference


def _summed_acf(z: np.ndarray) -> np.ndarray:
    """Sum over limbs of acf(Re z) + acf(Im z) for lags 0..L-1; z shape (B, L, 4)."""
    n_seg = z.shape[1]
    z = z - z.mean(axis=1, keepdims=True)
    nfft = sp_fft.next_fast_len(2 * n_seg - 1, real=True)  # zero padding: no circular wrap
    power = (np.abs(sp_fft.rfft(z.real, nfft, axis=1)) ** 2
             + np.abs(sp_fft.rfft(z.imag, nfft, axis=1)) ** 2).sum(axis=2)
    return sp_fft.irfft(power, nfft, axis=1)[:, :n_seg]


def period_steps_batch(u_batch, *, start_fraction: float = 0.33, min_lag: int = MIN_LAG_STEPS,
                       max_lag: int | None = None) -> np.ndarray:
    """:func:`period_steps` for a batch of traces, shape ``(B, steps, 4, 3)`` -> ``(B,)`` int."""
    a = _check_u(u_batch, "u_batch", batch=True)
    if int(min_lag) != min_lag or min_lag < 1:
        raise ValueError(f"min_lag must be a positive integer, got {min_lag!r}")
    n = a.shape[1]
    seg = limb_signal(a[:, _segment_start(n, start_fraction):])
    n_seg = seg.shape[1]
    top = n_seg - 1 if max_lag is None else min(int(max_lag), n_seg - 1)
    out = np.zeros(a.shape[0], dtype=int)
    if top <= min_lag or a.shape[0] == 0:
        return out  # nothing beyond the first lag to find a peak at
    # A diverged network (Euler blow-up of a random genome) has no period; squaring its
    # huge values would only overflow.
    sound = np.abs(seg).max(axis=(1, 2), initial=0.0) < _DIVERGED
    if not sound.all():
        seg = np.where(sound[:, None, None], seg, 0.0)
    acf = _summed_acf(seg)
    window = acf[:, min_lag: top + 1]
    tol = _TIE_RTOL * np.abs(acf[:, :1]) + np.finfo(float).tiny
    best = np.argmax(window >= window.max(axis=1, keepdims=True) - tol, axis=1)
    lag = min_lag + best
    return np.where((best == 0) | ~sound, 0, lag)


def period_steps(u, *, start_fraction: float = 0.33, min_lag: int = MIN_LAG_STEPS,
                 max_lag: int | None = None) -> int:
    """Oscillation period in CPG steps: the true autocorrelation lag of z (docs/model.md §6.1).

    ``u``: shape ``(steps, 4, 3)``.  The segment from ``round(start_fraction * steps)`` has
    each limb's mean removed; acf(Re z) + acf(Im z) is summed over the 4 limbs (this equals
    ``Re(np.correlate(z, z, 'full'))``) and the first maximum over lags ``min_lag`` ..
    ``max_lag`` (inclusive; ``None``: segment length - 1) is the period.  A maximum at
    ``min_lag`` itself, or an empty lag range, means no period: returns 0.

    The reference reports ``period - 1`` for the same trace (:func:`reference_period_steps`).
    Its ``maxdelay = round(maxperiod / 0.16)`` equals ``max_lag`` here; see :func:`max_lag_steps`.
    """
    a = _check_u(u)
    return int(period_steps_batch(a[None], start_fraction=start_fraction, min_lag=min_lag,
                                  max_lag=max_lag)[0])


def period_s(u, *, start_fraction: float = 0.33, min_lag: int = MIN_LAG_STEPS,
             max_lag: int | None = None) -> float:
    """:func:`period_steps` in seconds (0.0 when there is no period)."""
    return units.steps_to_s(period_steps(u, start_fraction=start_fraction, min_lag=min_lag, max_lag=max_lag))


def reference_period_steps(true_steps):
    """The period the reference would record for a true lag (docs/model.md §6.1): lag - 1, or 0 for none."""
    p = np.asarray(true_steps)
    out = np.where(p > 0, p - 1, 0)
    return int(out) if out.ndim == 0 else out


def max_lag_steps(max_period_s: float) -> int:
    """Largest lag in steps for a longest period in seconds, as the reference's ``maxdelay``.

    ``round(T_cu / dt_cu)`` with Python's round (docs/model.md §6.1); e.g. ``2.25 * T_in`` in a filter
    evaluation (docs/model.md §5).
    """
    return units.period_steps(max_period_s)


# ---------------------------------------------------------------------------------------
# Inter-limb correlation and gait (docs/model.md §6.2, 6.3)


def limb_correlation(u, *, start_fraction: float = 0.5) -> tuple[np.ndarray, float, int]:
    """Pearson correlations of the differenced sign-flipped leg outputs (docs/model.md §6.2).

    ``u``: shape ``(steps, 4, 3)``.  Per limb the signal is ``diff(Re z_i)`` over the segment
    from ``round(start_fraction * steps)``.  Returns ``(C, corrmax, corrind)``: C shape (4, 4)
    with C[i, j] filled for i < j only; corrmax = max of all 16 entries (>= 0); corrind = the
    first flattened argmax i*4 + j (0 when no pair is positive).  A pair is 0 when either limb
    is at rest (std of its differenced signal below 1e-12 of its scale): never NaN.
    """
    a = _check_u(u)
    re = limb_signal(a[_segment_start(a.shape[0], start_fraction):]).real
    dx = np.diff(re, axis=0)
    c = np.zeros((4, 4))
    if dx.shape[0] >= 2 and np.abs(re).max(initial=0.0) < _DIVERGED:
        xc = dx - dx.mean(axis=0)
        norm = np.sqrt((xc * xc).sum(axis=0))
        scale = 1.0 + np.abs(re).max(axis=0)
        moving = dx.std(axis=0) >= _REST_RTOL * scale
        ok = np.outer(moving, moving)
        # Summed by NumPy's own reduction, not BLAS: OpenBLAS picks its kernel, and so its
        # summation order, by CPU (docs/model.md §13).
        gram = (xc[:, :, None] * xc[:, None, :]).sum(axis=0)
        denom = np.outer(norm, norm)
        np.divide(gram, denom, out=c, where=ok & (denom > 0))
        c = np.triu(c, k=1)
    flat = c.ravel()
    return c, float(flat.max()), int(flat.argmax())


def gait_label(corrmax: float, corrind) -> str:
    """'walk', 'trot', 'pace' or 'bound' from corrmax and corrind (docs/model.md §6.3).

    Walk when corrmax < 0.3 or corrind == 0; else {1, 11} trot, {2, 7} pace, {3, 6} bound.
    The indices refer to the sign-flipped signals (docs/model.md §6.3), so they look swapped against
    the physical pairs.  ``corrind`` may be a float (the data files hold e.g. ``11.0``).
    """
    ind = float(corrind)
    if not ind.is_integer():
        raise ValueError(f"corrind must be a whole number, got {corrind!r}")
    ind = int(ind)
    if corrmax < _WALK_BELOW or ind == 0:
        return "walk"
    try:
        return _PAIR_GAIT[ind]
    except KeyError:
        raise ValueError(f"corrind {corrind!r} is not an upper-triangle pair index "
                         f"(one of {sorted(_PAIR_GAIT)})") from None


def gait_labels(corrmax, corrind) -> np.ndarray:
    """:func:`gait_label` over arrays of equal shape; returns an array of str."""
    cm, ci = np.broadcast_arrays(np.asarray(corrmax, dtype=float), np.asarray(corrind, dtype=float))
    out = np.array([gait_label(m, i) for m, i in zip(cm.ravel(), ci.ravel())], dtype="<U5")
    return out.reshape(cm.shape)


# ---------------------------------------------------------------------------------------
# Filter score (docs/model.md §5)


def delivered_period_s(stimulus_period_s):
    """The stimulus period actually delivered: rounded to whole CPG steps (docs/model.md §3.3), in s."""
    return _delivered(stimulus_period_s)


def _delivered(stimulus_period_s):
    p = np.asarray(stimulus_period_s, dtype=float)
    steps = np.vectorize(units.period_steps, otypes=[int])(p)
    out = units.steps_to_s(steps.astype(float))
    return float(out) if out.ndim == 0 else out


def q_score(t_out_s, ratio, t0_s, sigma0=0.0, *, delivered_period_s=None, paper: bool = False,
            eps: float = 0.1, max_r: float = 4.5):
    """Entrainment score Q of one run (docs/model.md §5); scalars or broadcastable arrays.

    r = 2 * T_out / T_in; Q = 0 when r == 0 or r > max_r, else
    1 / (1 + |round(r) - r| / eps + sigma0 / eps), round half to even as Python's.

    T_in, in seconds: ``delivered_period_s`` if given; else, with ``paper=True``, the
    reference's ``ratio * t0_s``; else the period delivered for ``ratio * t0_s``, i.e.
    rounded to whole CPG steps (docs/model.md §11.2 item 7).  ``t_out_s`` is the measured period in
    seconds (0 for none).  Returns a float for scalar input, else an array.
    """
    if paper and delivered_period_s is not None:
        raise ValueError("give either paper=True or delivered_period_s, not both")
    if eps <= 0:
        raise ValueError(f"eps must be positive, got {eps!r}")
    nominal = np.asarray(ratio, dtype=float) * np.asarray(t0_s, dtype=float)
    if delivered_period_s is not None:
        t_in = np.asarray(delivered_period_s, dtype=float)
    elif paper:
        t_in = nominal
    else:
        t_in = np.asarray(_delivered(nominal), dtype=float)
    if np.any(t_in <= 0):
        raise ValueError(f"stimulus period must be positive, got {t_in!r}")
    r = 2.0 * np.asarray(t_out_s, dtype=float) / t_in
    q = 1.0 / (1.0 + np.abs(np.round(r) - r) / eps + np.asarray(sigma0, dtype=float) / eps)
    q = np.where((r == 0) | (r > max_r), 0.0, q)
    return float(q) if q.ndim == 0 else q


def q_score_paper(t_out_s, ratio, t0_s, sigma0=0.0, *, eps: float = 0.1, max_r: float = 4.5):
    """:func:`q_score` as the reference computes it: r = 2 * T_out / (ratio * T0)."""
    return q_score(t_out_s, ratio, t0_s, sigma0, paper=True, eps=eps, max_r=max_r)


def sigma0(filter_in, *, start: int = 2400, stop: int = 4801) -> float:
    """Filter output noise sigma_0: mean over limbs of the std over steps start..stop-1 (docs/model.md §5).

    ``filter_in``: shape ``(steps, 4)``, the filter's drive to each limb's interneuron from an
    unstimulated run.  The slice bounds are the reference's (4801 steps, the last half).
    """
    a = np.asarray(filter_in, dtype=float)
    if a.ndim != 2 or a.shape[1] != 4:
        raise ValueError(f"filter_in must have shape (steps, 4), got {a.shape}")
    seg = a[start:stop]
    if seg.shape[0] == 0:
        raise ValueError(f"filter_in has {a.shape[0]} steps: slice {start}:{stop} is empty")
    return float(seg.std(axis=0).mean())


# ---------------------------------------------------------------------------------------
# Wavelet synchrony (docs/model.md §6.4)


def wavelet_sync(u, period_s: float, *, dt_s: float = units.STEP_S, gamma: float = 0.667,
                 gamma2: float = 2.0, per_limb: bool = False, normalise: bool = False) -> np.ndarray:
    """Morlet-like wavelet power of the leg signals at one period, smoothed (docs/model.md §6.4, Fig 6).

    Per limb the signal is ``diff(s_i * h(u_A,i))``, correlated with
    w(t) = (cos(2 pi t / T) - exp(-1/(2 gamma^2))) * exp(-(gamma t / T)^2 / 2) on a half-open
    grid -0.5 <= t < 0.5 s (as the reference's ``arange``), divided by sum(w^2); its square is
    convolved with g(t) = exp(-(gamma2 t)^2 / 2) on -2 <= t < 2 s.  Both convolutions keep the
    signal's length ('same').  ``u``: shape ``(steps, 4, 3)``; ``period_s`` = T in seconds.

    Returns shape ``(steps - 1,)``: the max over limbs, or ``(steps - 1, 4)`` with
    ``per_limb``; ``normalise`` divides by the run's maximum (the figure's scale; 0 stays 0).
    """
    a = _check_u(u)
    if period_s <= 0:
        raise ValueError(f"period_s must be positive, got {period_s!r}")
    x = np.diff(LIMB_SIGNS * _relu(a[:, :, 0]), axis=0)
    tw = np.arange(-0.5, 0.5, dt_s)
    w = ((_libm(math.cos, 2 * np.pi * tw / period_s) - math.exp(-0.5 / gamma**2))
         * _libm(math.exp, -0.5 * (tw * gamma / period_s) ** 2))
    tg = np.arange(-2.0, 2.0, dt_s)
    g = _libm(math.exp, -0.5 * (gamma2 * tg) ** 2)
    out = _conv_same(x, w) / np.sum(w**2)
    sync = _conv_same(out**2, g)
    sync = np.maximum(sync, 0.0)  # FFT round-off can dip below zero where the power is ~0
    res = sync if per_limb else sync.max(axis=1)
    if normalise:
        top = res.max() if res.size else 0.0
        res = res / top if top > 0 else np.zeros_like(res)
    return res


def _libm(f, x: np.ndarray) -> np.ndarray:
    """``f`` (a ``math`` function) on every element: the C library's result, the same on every CPU
    with FMA, where NumPy's float64 ``cos`` and ``exp`` take another code path on AVX-512 CPUs
    and differ in the last bits (docs/model.md §13). The kernels here have a few hundred points."""
    return np.fromiter((f(v) for v in x.tolist()), dtype=np.float64, count=x.size)


def _conv_same(x: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Convolve every column of x with k by FFT, keeping len(x) rows centred as 'same'.

    Equals np.convolve(x[:, i], k, 'same') when len(x) >= len(k), as in any run of 4 s or more.
    """
    return sp_signal.fftconvolve(x, k[:, None], mode="same", axes=0)


# ---------------------------------------------------------------------------------------
# Events and phase locking (corob's own; the paper has none)


def event_times(leg_output, *, dt_s: float = units.STEP_S, rel_prominence: float = 0.25,
                t0_s: float = 0.0) -> np.ndarray:
    """Gait events: peaks of the leg output's step difference (docs/model.md §6.4's Fig 6 markers).

    ``leg_output``: shape ``(steps,)``, sample k at ``t0_s + k * dt_s``.  Peaks of
    ``diff(leg_output)`` (index k = the step from k to k+1) with a prominence of at least
    ``rel_prominence`` times the difference's range.  Returns times in s; empty when flat.
    """
    x = np.asarray(leg_output, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"leg_output must have shape (steps,), got {x.shape}")
    d = np.diff(x)
    span = float(np.ptp(d)) if d.size else 0.0
    if not span > _REST_RTOL * (1.0 + np.abs(x).max()):
        return np.zeros(0)
    peaks, _ = sp_signal.find_peaks(d, prominence=rel_prominence * span)
    return t0_s + peaks * dt_s


def onset_times(train, *, dt_s: float = units.STEP_S, t0_s: float = 0.0) -> np.ndarray:
    """Stimulus onsets, in s: the samples where the impulse train is nonzero; shape (n,)."""
    x = np.asarray(train, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"train must have shape (steps,), got {x.shape}")
    return t0_s + np.flatnonzero(x > 0) * dt_s


def _fill_gaps(onsets: np.ndarray) -> np.ndarray:
    """Insert evenly spaced virtual onsets where impulses were skipped (docs/model.md §3.3 skipevery)."""
    d = np.diff(onsets)
    typical = np.median(d)
    k = np.maximum(np.round(d / typical).astype(int), 1)
    pieces = [onsets[i] + d[i] * np.arange(k[i]) / k[i] for i in range(d.size)]
    return np.concatenate(pieces + [onsets[-1:]])


def _cycle_phase(t: np.ndarray, marks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unwrapped phase, 2 pi per interval between marks, linear inside; with the in-span mask."""
    inside = (t >= marks[0]) & (t <= marks[-1])
    return 2 * np.pi * np.interp(t, marks, np.arange(marks.size, dtype=float)), inside


def stimulus_phase(t_s, onset_times_s, *, period_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Unwrapped stimulus phase at times ``t_s`` and the mask of times inside the onset span.

    Without ``period_s`` the phase rises 2 pi between consecutive onsets, with skipped
    impulses (gaps near a whole multiple of the median interval) filled in evenly.  With
    ``period_s`` (s) it is ``2 pi (t - t_first) / period_s``.  Fewer than 2 onsets: all masked.
    """
    t = np.asarray(t_s, dtype=float)
    on = np.unique(np.asarray(onset_times_s, dtype=float))
    if on.size < 2:
        return np.zeros_like(t), np.zeros(t.shape, dtype=bool)
    if period_s is not None:
        if period_s <= 0:
            raise ValueError(f"period_s must be positive, got {period_s!r}")
        return 2 * np.pi * (t - on[0]) / period_s, (t >= on[0]) & (t <= on[-1])
    return _cycle_phase(t, _fill_gaps(on))


def gait_phase_from_events(t_s, event_times_s) -> tuple[np.ndarray, np.ndarray]:
    """Unwrapped gait phase at ``t_s``: 2 pi per interval between gait events; with in-span mask."""
    t = np.asarray(t_s, dtype=float)
    ev = np.unique(np.asarray(event_times_s, dtype=float))
    if ev.size < 2:
        return np.zeros_like(t), np.zeros(t.shape, dtype=bool)
    return _cycle_phase(t, ev)


def gait_phase_from_signal(x) -> np.ndarray:
    """Unwrapped phase of a leg signal's analytic signal (Hilbert transform), shape (steps,)."""
    a = np.asarray(x, dtype=float)
    if a.ndim != 1:
        raise ValueError(f"x must have shape (steps,), got {a.shape}")
    return np.unwrap(np.angle(sp_signal.hilbert(a - a.mean())))


def phase_locking_value(event_times_s, onset_times_s, period_s: float | None = None) -> float:
    """PLV |mean(exp(i phi))| of gait events' phases within the stimulus cycle, in [0, 1].

    phi = 2 pi (t - t_prev_onset) / (t_next_onset - t_prev_onset), skipped impulses filled in,
    or, with ``period_s`` (s), phi = 2 pi (t - t_first_onset) / period_s (see
    :func:`stimulus_phase`).  Events outside the onset span are ignored; fewer than 2 events
    left gives 0.
    """
    ev = np.asarray(event_times_s, dtype=float).ravel()
    phi, inside = stimulus_phase(ev, onset_times_s, period_s=period_s)
    phi = phi[inside]
    if phi.size < 2:
        return 0.0
    return float(min(1.0, abs(np.mean(np.exp(1j * phi)))))


@dataclass(frozen=True)
class NMLock:
    """n:m locking: n gait cycles per m stimulus cycles (2:3 = 2 steps in 3 beats).

    ``index`` = |mean(exp(i (n phi_stim - m phi_gait)))| in [0, 1]; ``ratio_measured`` = mean
    gait frequency / stimulus frequency over the span (n/m when locked).  n = m = 0 when the
    phases overlap too little to say.
    """

    n: int
    m: int
    index: float
    ratio_measured: float


def nm_locking_phases(gait_phase_rad, stimulus_phase_rad, *, max_n: int = 4, max_m: int = 4) -> NMLock:
    """n:m locking from two unwrapped phases sampled at the same times, shape (samples,).

    Every coprime n, m <= max_n, max_m is tried; the largest index wins, ties going to the n/m
    nearest the measured frequency ratio, then to the smaller n + m.
    """
    pg = np.asarray(gait_phase_rad, dtype=float).ravel()
    ps = np.asarray(stimulus_phase_rad, dtype=float).ravel()
    if pg.shape != ps.shape:
        raise ValueError(f"phases must have the same shape, got {pg.shape} and {ps.shape}")
    if max_n < 1 or max_m < 1:
        raise ValueError(f"max_n and max_m must be >= 1, got {max_n!r}, {max_m!r}")
    if pg.size < 2 or ps[-1] == ps[0]:
        return NMLock(0, 0, 0.0, 0.0)
    ratio = float((pg[-1] - pg[0]) / (ps[-1] - ps[0]))
    best = None
    for n in range(1, max_n + 1):
        for m in range(1, max_m + 1):
            if math.gcd(n, m) != 1:
                continue
            idx = float(min(1.0, abs(np.mean(np.exp(1j * (n * ps - m * pg))))))
            key = (round(idx, 9), -abs(n / m - ratio), -(n + m))
            if best is None or key > best[0]:
                best = (key, NMLock(n, m, idx, ratio))
    return best[1]


def nm_locking(event_times_s, onset_times_s, *, period_s: float | None = None,
               dt_s: float = units.STEP_S, max_n: int = 4, max_m: int = 4) -> NMLock:
    """n:m locking of gait events to stimulus onsets (times in s); see :class:`NMLock`.

    Gait phase interpolates 2 pi per event interval; stimulus phase as in
    :func:`stimulus_phase` (``period_s`` for a fixed period).  Both are sampled every ``dt_s``
    over the span the two share.
    """
    ev = np.unique(np.asarray(event_times_s, dtype=float))
    on = np.unique(np.asarray(onset_times_s, dtype=float))
    if ev.size < 2 or on.size < 2:
        return NMLock(0, 0, 0.0, 0.0)
    lo, hi = max(ev[0], on[0]), min(ev[-1], on[-1])
    t = np.arange(lo, hi, dt_s)
    if t.size < 2:
        return NMLock(0, 0, 0.0, 0.0)
    pg, _ = gait_phase_from_events(t, ev)
    ps, _ = stimulus_phase(t, on, period_s=period_s)
    return nm_locking_phases(pg, ps, max_n=max_n, max_m=max_m)


# ---------------------------------------------------------------------------------------
# Locked since when (corob's own): the lock a person sees come and go


#: A window of gait events is phase locked when its n:m index is at least this.
LOCK_MIN_INDEX = 0.7
#: ... and its gait cycles per beat within this share of n/m.
LOCK_RATIO_TOL = 0.1
#: A lock without a break keeps the relative phase within this many cycles of where it stands:
#: a gait slightly off the beat passes every short window but drifts out of the band.
LOCK_BAND_CYCLES = 0.15
#: The sliding window, in beats.
LOCK_WINDOW_BEATS = 6.0


@dataclass(frozen=True)
class BeatLock:
    """Since when a gait has been phase locked to the beats without a break (see :func:`beat_lock`).

    ``since_s``: the time of the first gait event of the unbroken lock that lasts until the
    last judged event, None when the gait is not locked there; ``n``:``m`` its lock (n gait
    cycles per m beats; 0:0 when none); ``tempo_from_s``: the first beat of the tempo it locked
    to (the run's first, or where a tempo step was taken up); ``first_beat_s``, ``beat_period_s`` (the median of the last 8 intervals, skipped
    beats filled in) and ``judged_to_s`` (the last event judged: a gait event's beat phase is known
    once the next beat has come).
    """

    since_s: float | None
    n: int
    m: int
    tempo_from_s: float | None
    first_beat_s: float | None
    beat_period_s: float
    judged_to_s: float | None
    #: the beat times with skipped beats filled in, which count the beats between two times
    grid: np.ndarray = field(default=None, repr=False, compare=False)
    #: the judged gait events and whether the window ending at each was locked (any n:m)
    events_s: np.ndarray = field(default=None, repr=False, compare=False)
    windows_locked: np.ndarray = field(default=None, repr=False, compare=False)

    @property
    def first_locked_s(self) -> float | None:
        """The first gait event whose window was locked (any n:m): by then it had fallen into step."""
        if self.events_s is None or not self.windows_locked.any():
            return None
        return float(self.events_s[np.argmax(self.windows_locked)])

    def locked_share(self, t_from: float, t_to: float = math.inf) -> float:
        """The share of the judged gait events in [t_from, t_to) whose window was locked: how much of
        that time the robot was in step, breaks and all (0 when none was judged there)."""
        if self.events_s is None or not self.events_s.size:
            return 0.0
        m = (self.events_s >= t_from) & (self.events_s < t_to)
        return float(self.windows_locked[m].mean()) if m.any() else 0.0

    @property
    def locked(self) -> bool:
        return self.since_s is not None

    @property
    def nm(self) -> str:
        return f"{self.n}:{self.m}" if self.n else ""

    def beats_between(self, t_from: float, t_to: float) -> float | None:
        """Beats from ``t_from`` to ``t_to`` (>= 0), counted on the beats themselves (a tempo step changes
        what a beat is; beyond the beats, the nearest interval's tempo carries on); None without beats."""
        g = self.grid
        if g is None or g.size < 2:
            return None
        idx = np.arange(g.size, dtype=float)

        def phase(t):
            if t <= g[0]:
                return (t - g[0]) / (g[1] - g[0])
            if t >= g[-1]:
                return idx[-1] + (t - g[-1]) / (g[-1] - g[-2])
            return float(np.interp(t, g, idx))

        return max(0.0, phase(t_to) - phase(t_from))

    def beats_after(self, t_s: float) -> float | None:
        """Beats from ``t_s`` (the first beat, a tempo change) until the lock began; None when not locked."""
        return None if self.since_s is None else self.beats_between(t_s, self.since_s)

    @property
    def after_beats(self) -> float | None:
        """Beats of this tempo before the lock: from ``tempo_from_s`` to ``since_s`` (what the window shows)."""
        return None if self.tempo_from_s is None else self.beats_after(self.tempo_from_s)


_NO_LOCK = dict(since_s=None, n=0, m=0, tempo_from_s=None, judged_to_s=None)


def lock_events(u, *, dt_s: float = units.STEP_S, t0_s: float = 0.0) -> np.ndarray:
    """The gait events :func:`beat_lock` judges: limb 0's (LH), :func:`event_times` of Re z_0.
    ``u``: shape (steps, 4, 3), sample k at ``t0_s + k * dt_s``."""
    return event_times(limb_signal(u).real[:, 0], dt_s=dt_s, t0_s=t0_s)


def _fill_gaps_local(onsets: np.ndarray, neighbours: int = 4) -> np.ndarray:
    """:func:`_fill_gaps` for a tempo that changes: an interval is a skipped beat's gap when it
    is about a whole multiple (>= 2) of the median of the ``neighbours`` intervals on each side,
    not of the whole run's, so the slower half of a tempo step keeps its own beats."""
    d = np.diff(onsets)
    pieces = []
    for i in range(d.size):
        near = np.concatenate([d[max(0, i - neighbours):i], d[i + 1:i + 1 + neighbours]])
        k = max(int(round(d[i] / np.median(near))), 1) if near.size else 1
        pieces.append(onsets[i] + d[i] * np.arange(k) / k)
    return np.concatenate(pieces + [onsets[-1:]])


def _smooth_beats(grid: np.ndarray, half: int = 2) -> np.ndarray:
    """Each beat moved to the mean of the ``half`` beats either side and itself (fewer at the ends,
    symmetric, so a steady tempo's beats stay where they are): the pulse a listener hears in a
    person's scattered beats.  5 % jitter at 2:1 spreads the raw beat phase of the steps by a
    tenth of a cycle, and no gait could follow every misplaced beat."""
    out = np.empty_like(grid)
    n = grid.size
    for i in range(n):
        h = min(half, i, n - 1 - i)
        out[i] = grid[i - h:i + h + 1].mean()
    return out


def _nearest_nm(ratio: float, max_n: int, max_m: int) -> tuple[int, int]:
    pairs = [(n, m) for n in range(1, max_n + 1) for m in range(1, max_m + 1) if math.gcd(n, m) == 1]
    return min(pairs, key=lambda nm: (abs(math.log(ratio * nm[1] / nm[0])), nm[0] + nm[1]))


def beat_lock(event_times_s, onset_times_s, *, window_beats: float = LOCK_WINDOW_BEATS,
              min_index: float = LOCK_MIN_INDEX, ratio_tol: float = LOCK_RATIO_TOL,
              band_cycles: float = LOCK_BAND_CYCLES, max_n: int = 4, max_m: int = 4) -> BeatLock:
    """Since when the gait events have been n:m phase locked to the onsets, without a break.

    Each gait event gets its beat phase (beats since the first onset, linear between beats;
    skipped beats filled in, each beat the mean of the 5 around it: the pulse, not each tap's
    scatter).  The window ending at an event
    holds the events of the last ``window_beats`` beats (at least 3); it is locked when its
    gait cycles per beat are within ``ratio_tol`` of the nearest n/m (n, m <= 4, coprime) and
    |mean exp(2 pi i n phase)| >= ``min_index`` (the n:m index at the events, where the
    gait's own phase is a whole number of cycles).  The lock runs back from the last judged
    event over locked windows of one n:m, as far as the relative phase n phase - m cycles,
    averaged over each window, stays within ``band_cycles`` of where it stands over the last,
    so a gait a little off the beat, which every short window passes, is not locked for long;
    it began at the first step of the earliest such window from which no step is half a cycle
    out.  Causal: only events up to the last onset
    are judged, and each is judged from the past; a live tracker and a whole run give the
    same answer up to the same time.
    """
    ev = np.unique(np.asarray(event_times_s, dtype=float).ravel())
    on = np.unique(np.asarray(onset_times_s, dtype=float).ravel())
    if on.size < 2:
        return BeatLock(first_beat_s=float(on[0]) if on.size else None, beat_period_s=0.0, grid=on, **_NO_LOCK)
    grid = _smooth_beats(_fill_gaps_local(on))
    period = float(np.median(np.diff(grid[-9:])))
    base = dict(first_beat_s=float(on[0]), beat_period_s=period, grid=grid)
    ev = ev[(ev >= grid[0]) & (ev <= grid[-1])]
    if ev.size < 3:
        return BeatLock(**base, **_NO_LOCK)
    phase = np.interp(ev, grid, np.arange(grid.size, dtype=float))  # in beats
    k = np.arange(ev.size, dtype=float)  # gait cycles
    locked = np.zeros(ev.size, dtype=bool)
    nms = [(0, 0)] * ev.size
    start = np.zeros(ev.size, dtype=np.int64)
    for j in range(2, ev.size):
        i = int(np.searchsorted(phase, phase[j] - window_beats, side="left"))
        i = min(i, j - 2)
        start[j] = i
        span = phase[j] - phase[i]
        if not span > 0:
            continue
        ratio = (j - i) / span
        n, m = _nearest_nm(ratio, max_n, max_m)
        nms[j] = (n, m)
        if abs(ratio * m / n - 1.0) > ratio_tol:
            continue
        index = abs(np.mean(np.exp(2j * np.pi * n * phase[i:j + 1])))
        locked[j] = index >= min_index
    last = ev.size - 1
    base.update(events_s=ev[2:], windows_locked=locked[2:])
    if not locked[last]:
        return BeatLock(**base, since_s=None, n=0, m=0, tempo_from_s=None, judged_to_s=float(ev[last]))
    n, m = nms[last]
    rel = n * phase - m * k
    # Where the relative phase stands, a window at a time: a skipped beat every 4 or a person's
    # scatter moves single steps by a fifth of a cycle while the lock holds.
    mean_rel = np.array([rel[start[i]:i + 1].mean() if i >= 2 else np.nan for i in range(ev.size)])
    centre = mean_rel[last]
    j = last
    while (j - 1 >= 2 and locked[j - 1] and nms[j - 1] == (n, m)
           and abs(mean_rel[j - 1] - centre) <= band_cycles):
        j -= 1
    # The lock began at the first step of that window from which no step is half a cycle out:
    # a window can hold steps from before the gait took up the beat's period.
    first = j
    while first - 1 >= start[j] and abs(rel[first - 1] - centre) <= 2 * band_cycles:
        first -= 1
    # "Locked after K beats" counts the beats of this tempo: from its first beat (the run's, or the
    # one at which a tempo step was taken up, the adapter's own rule) to the lock.
    starts = on[tempo_starts(on)]
    lost = float(starts[starts <= ev[first]][-1]) if (starts <= ev[first]).any() else float(on[0])
    return BeatLock(**base, since_s=float(ev[first]), n=n, m=m, tempo_from_s=lost,
                    judged_to_s=float(ev[last]))


# ---------------------------------------------------------------------------------------
# Summary for the app and notebooks


@dataclass(frozen=True)
class EntrainmentScores:
    """Entrainment summary of one stimulated run (see :func:`entrainment_scores`)."""

    period_s: float
    sync: float
    plv: float
    plv_per_limb: tuple[float, float, float, float]
    nm: NMLock


def entrainment_scores(u, train, t_in_s: float, *, dt_s: float = units.STEP_S,
                       start_fraction: float = 0.5, max_period_factor: float = 2.25) -> EntrainmentScores:
    """Period, wavelet sync, PLV and n:m locking of a stimulated run.

    ``u``: shape ``(steps, 4, 3)``; ``train``: shape ``(steps,)``, the 0/1 impulse train on
    the same steps; ``t_in_s``: stimulus period in s.  ``period_s`` as in a filter evaluation
    (docs/model.md §5: longest period ``max_period_factor * t_in_s``); ``sync`` = mean over the samples
    from ``start_fraction`` of :func:`wavelet_sync` at ``t_in_s`` (not normalised); PLV and n:m
    use the gait events (:func:`event_times` of Re z_i) from ``start_fraction`` on, against
    all onsets (skipped impulses filled in).  ``plv`` is the mean over limbs; ``nm`` is the
    limb with the highest index.
    """
    a = _check_u(u)
    tr = np.asarray(train, dtype=float)
    if tr.shape != (a.shape[0],):
        raise ValueError(f"train must have shape ({a.shape[0]},) to match u, got {tr.shape}")
    per = period_s(a, max_lag=max_lag_steps(max_period_factor * t_in_s))
    sync_t = wavelet_sync(a, t_in_s, dt_s=dt_s)
    sync = float(sync_t[_segment_start(sync_t.shape[0], start_fraction):].mean()) if sync_t.size else 0.0
    first = _segment_start(a.shape[0], start_fraction)
    plvs, nm = limb_locking(a[first:], onset_times(tr, dt_s=dt_s), dt_s=dt_s, t0_s=first * dt_s)
    return EntrainmentScores(period_s=per, sync=sync, plv=float(np.mean(plvs)),
                             plv_per_limb=plvs, nm=nm)


def limb_locking(u, onset_times_s, *, dt_s: float = units.STEP_S, t0_s: float = 0.0,
                 period_s: float | None = None) -> tuple[tuple, NMLock]:
    """(PLV per limb, the best limb's n:m lock) of the gait events of ``u`` against the onsets.

    ``u`` (steps, 4, 3) starts at time ``t0_s`` (the onsets' clock); events are found on
    this segment only, since a start transient would otherwise set the prominence threshold
    and hide every later step.  ``period_s``: the stimulus period if known (skipped impulses
    are filled in either way).
    """
    re = limb_signal(u).real
    on = np.asarray(onset_times_s, dtype=float)
    plvs, locks = [], []
    for i in range(re.shape[1]):
        ev = event_times(re[:, i], dt_s=dt_s, t0_s=t0_s)
        plvs.append(float(phase_locking_value(ev, on, period_s)))
        locks.append(nm_locking(ev, on, period_s=period_s, dt_s=dt_s))
    return tuple(plvs), max(locks, key=lambda lk: lk.index)


def leg_swing(u, *, start_fraction: float = 0.5) -> float:
    """The gait's size: the mean over limbs of the peak-to-peak h(u_A) from ``start_fraction`` on.

    A stimulus that *silences* the CPG leaves a ripple whose period can lock to the beat and
    score a perfect Q (docs/model.md §5) while the robot stops walking; comparing this swing with and
    without the stimulus tells entrainment from silencing.  ``u``: shape (steps, 4, 3).
    """
    a = _check_u(u)
    h = _relu(a[_segment_start(a.shape[0], start_fraction):, :, 0])
    return float(np.ptp(h, axis=0).mean()) if h.shape[0] else 0.0


#: "Upright": every mean normalised height at least this (docs/model.md §5; :func:`is_upright`).
UPRIGHT_H = 0.75
#: "Entrains rather than silences": the gait's swing under the beats at least this share of
#: its free swing (below it the filter has stopped the walk and Q locks on the ripple).
MIN_SWING_RATIO = 0.5


def is_upright(height, min_height: float = UPRIGHT_H) -> bool:
    """corob's one upright rule: every normalised height H (a number, or one per ratio, stage or run) >= ``min_height``.

    It is the paper's rule for filters (docs/model.md §5, "all >= 0.75"); the paper's count of upright
    CPGs in its own data (strictly above 0.75, docs/model.md §6.3) is reproduced by
    :func:`corob.paper.stats.upright_mask` only.  False for an empty sequence or a NaN height.
    """
    h = np.atleast_1d(np.asarray(height, dtype=np.float64))
    return bool(h.size) and bool(np.all(h >= min_height))


def swing_ratio(swing, free_swing) -> float:
    """The gait's swing under a stimulus over its free swing (:func:`leg_swing` of each); 0 without a free gait.

    Near 0: the stimulus silences the CPG; near 1 or above: the gait is kept (or enlarged).
    """
    return float(swing / free_swing) if free_swing > 0 else 0.0


def gait_kept(swing, free_swing) -> float:
    """How much of its free gait a CPG keeps under a stimulus: min(1, swing / free_swing), in [0, 1].

    corob multiplies each filter objective H_k Q_k by this (``EvolutionConfig.free_swing``):
    without it NSGA-III finds filters that silence the CPG and score Q = 1 on the ripple,
    because Q rewards a locked period however small the oscillation.  0 when there is no
    free gait to keep.
    """
    return min(1.0, max(0.0, swing_ratio(swing, free_swing)))


@dataclass(frozen=True)
class FilterResult:
    """A filter's scores per stimulus ratio (docs/model.md §5): the medians of H, T_out (s), Q and the leg swing.

    The embodied evaluation (:func:`corob.sim.evaluate.evaluate_filter`) fills it from runs on a body, with
    ``runs`` its :class:`~corob.sim.evaluate.FilterRun` records; the disembodied surrogate
    (:func:`corob.measures.disembodied.filter_scores`) from the CPG alone, with H = 1 (no body) and no runs.
    """

    ratios: tuple
    t0_s: float
    sigma0: float
    height: tuple
    t_out_s: tuple
    q: tuple
    runs: tuple = field(default=(), repr=False)
    swing: tuple = ()  #: per ratio, the median leg swing under the stimulus (:func:`leg_swing`)

    @property
    def hq(self) -> tuple:
        """H_k * Q_k per ratio (the paper's objectives, from the medians)."""
        return tuple(h * q for h, q in zip(self.height, self.q))

    def objectives(self, free_swing: float | None = None) -> tuple:
        """The filter evolution's objectives: H_k Q_k, times the gait kept if ``free_swing`` is given."""
        return filter_objectives(self.height, self.q, self.swing, free_swing)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["hq"] = list(self.hq)
        return d


def filter_objectives(height, q, swing, free_swing: float | None = None) -> tuple:
    """Per ratio H_k Q_k (docs/model.md §5), or H_k Q_k min(1, swing_k / free_swing) (corob's gait-keeping objective)."""
    if free_swing is None:
        return tuple(float(h * qq) for h, qq in zip(height, q))
    return tuple(float(h * qq * gait_kept(w, free_swing)) for h, qq, w in zip(height, q, swing))


def stimulated_run_scores(u, stimulus_period_steps: int, ratio: float, t0_s: float, sigma0: float = 0.0):
    """(T_out in s, Q, leg swing) of one stimulated run of the filter evaluation (docs/model.md §5, corob's Q).

    T_out is the gait period with lags up to 2.25 x the delivered stimulus period; Q uses the
    delivered period (docs/model.md §11.2 item 7).  The one place the embodied evaluation and
    the disembodied surrogate score a run, so the two cannot drift apart.
    """
    t_in = units.steps_to_s(stimulus_period_steps)
    t_out = units.steps_to_s(period_steps(u, max_lag=max_lag_steps(2.25 * t_in)))
    q = float(q_score(t_out, ratio, t0_s, sigma0, delivered_period_s=t_in))
    return t_out, q, leg_swing(u)
