"""Onsets from sound: the :class:`OnsetSource` protocol and the streaming onset detector.

Every source of rhythm the app knows (taps, a metronome, a microphone, an audio file, MIDI)
hands the real-time loop onset times in seconds on ONE session clock: ``time.perf_counter()``
minus the session's ``t0``.  The protocol below is that contract; the implementations live in
``app.metronome``, ``app.audio``, ``app.midi`` and ``app.keyboard``.

The detector (:class:`OnsetDetector`) is a causal log-mel spectral flux with SuperFlux's
maximum filter (Böck & Widmer 2013) and a floor relative to the loudest sound heard so far,
chosen by ``benchmarks/onsets.py`` with mir_eval (50 ms) over two sets: General-MIDI and drum-kit
renders with exact truth (``benchmarks/musicset.py``), and real recordings with human annotations
(``benchmarks/realset``: MDB Drums excerpts and madmom's test recording), split once into files
tuned on and files held out.  On the held-out recordings it scores mean F 0.976 (lowest 0.93),
where librosa's defaults score 0.972 and aubio's HFC detector, corob's before, 0.918 (0.77 on
madmom's recording); on the renders it keeps >= 0.97 on every clear file but one (0.89, like
librosa, on a burst inside a held electro kick that the score does not count), and gives one
onset, at the start, for 3 s of a sine, a chord, a 50 Hz hum or full-scale noise, where
librosa's defaults give 25-62.  The search that led to it: ``benchmarks/onset_flux_search.py``.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

from corob.errors import UserError

__all__ = ["OnsetSource", "OnsetDetector", "detect_onsets", "mono", "hop_samples", "INPUT_CHOICES", "EVENT_CHOICES"]

#: The ``--input`` forms, for error messages that point at the alternatives.
INPUT_CHOICES = ("keyboard, mic[:DEVICE], FILE (.wav/.flac/.ogg), FILE.mid, midi[:PORT], "
                 "metronome:BPM[:PATTERN]")
#: What an audio input hands the robot (``--events``).
EVENT_CHOICES = ("onsets", "beats")


@runtime_checkable
class OnsetSource(Protocol):
    """A source of onset times in seconds on the session clock (``perf_counter() - t0``).

    ``latency_s`` (optional attribute, read by the session): how long after an onset's time
    it can at worst reach ``poll()``; the session waits that long before closing a decision.
    """

    name: str
    period_hint_s: float | None

    def start(self, t0: float) -> None:
        """Begin producing onsets; ``t0`` is the session clock zero, a ``time.perf_counter()`` value."""

    def poll(self) -> list[float]:
        """Onsets (s, session clock) measured since the last poll; thread-safe and non-blocking."""

    def stop(self) -> None:
        """Release devices and threads; idempotent."""

    def offline(self, duration_s: float) -> np.ndarray:
        """All onsets in [0, duration_s), shape (n,), without any device or waiting."""


def _positive(name, value, *, integer=False, allow_zero=False):
    types = (int, np.integer) if integer else (int, float, np.integer, np.floating)
    ok_type = isinstance(value, types)
    if isinstance(value, (bool, np.bool_)) or not ok_type or not math.isfinite(value) \
            or value < 0 or (value == 0 and not allow_zero):
        kind = "an integer" if integer else "a number"
        raise UserError(f"{name} must be {kind} {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return int(value) if integer else float(value)


def mono(samples, what: str = "block") -> np.ndarray:
    """Samples of shape (n,) or (n, channels) as one float64 channel (channels averaged); a
    :class:`UserError` naming ``what`` for any other shape, or for NaN or infinite samples."""
    x = np.asarray(samples, dtype=np.float64)
    if x.ndim == 2:
        x = x.mean(axis=1)
    if x.ndim != 1:
        raise UserError(f"{what} must have shape (n,) or (n, channels), got shape {np.shape(samples)}")
    if not np.all(np.isfinite(x)):
        raise UserError(f"{what} contains NaN or infinite samples")
    return x


def hop_samples(sample_rate: float, hop_s: float = 0.006) -> int:
    """The analysis hop of the onset functions: the power of two of samples nearest below
    ``hop_s`` (256 at 44.1 and 48 kHz), at least 16."""
    return 2 ** max(4, int(math.floor(math.log2(hop_s * sample_rate))))


def _mel_bank(sample_rate: float, n_fft: int, n_mels: int, fmin: float, fmax: float) -> np.ndarray:
    """Triangular mel filters, shape (n_mels, n_fft // 2 + 1), each scaled to a mean gain of 1 over
    its bins, so a band's level does not depend on its width."""
    def hz2mel(f):
        return 2595.0 * np.log10(1.0 + f / 700.0)

    def mel2hz(m):
        return 700.0 * (10 ** (m / 2595.0) - 1.0)

    pts = mel2hz(np.linspace(hz2mel(fmin), hz2mel(min(fmax, sample_rate / 2)), n_mels + 2))
    freqs = np.arange(n_fft // 2 + 1) * sample_rate / n_fft
    fb = np.zeros((n_mels, freqs.size))
    for i in range(n_mels):
        lo, c, hi = pts[i:i + 3]
        fb[i] = np.maximum(0, np.minimum((freqs - lo) / max(c - lo, 1e-9), (hi - freqs) / max(hi - c, 1e-9)))
        if fb[i].sum() == 0:  # a band narrower than a bin (low frequencies, short frames): its nearest bin
            fb[i, np.argmin(abs(freqs - c))] = 1.0
        fb[i] *= (fb[i] > 0).sum() / fb[i].sum()
    return fb


class OnsetDetector:
    """Streaming onset detector: feed blocks of any size, get onset times back.

    A causal log-mel spectral flux with SuperFlux's maximum filter (Böck & Widmer 2013), chosen
    by ``benchmarks/onsets.py`` on renders and real recordings (see the module docstring):

    * frames of 4 hops (1024 samples at 44.1 kHz, Hann window), 64 mel bands 30 Hz - 16 kHz,
      band levels in dB (full-scale sine 0 dB), floored at ``floor_db``;
    * every band is also floored ``rel_db`` below the loudest band heard so far (held, decaying
      3 dB/s): quantisation noise and a room's hiss under loud music stay below it;
    * the flux of a frame: each band's rise over the maximum of its own and its two neighbours'
      levels in the previous 6 frames (35 ms), so a tremolo, a vibrato or a decay's beating does
      not count; the rises are averaged over the bands;
    * a peak counts when it is the maximum of the last 30 ms and the next 2 frames, exceeds the
      mean over the last 100 ms and the next 2 frames by ``delta`` dB, and comes
      ``min_interval_s`` after the previous onset.

    An onset is reported 7 ms before the end of its peak frame (where the Hann window's weight
    puts an attack's flux peak) and declared when the 2 frames after it are in: at most
    :attr:`latency_s` (18.6 ms at 44.1 kHz) after its time.  What came before the stream is taken
    as silence, so a file that begins with a drum hit has an onset at 0 s, one that begins with a
    held tone exactly one.  Blocks of any size are cut into hops and every frame is computed on
    its own, so a file fed at once (:func:`detect_onsets`) and the same samples fed live give
    identical onsets.  :meth:`process` returns onset times in seconds from the first sample fed.
    """

    N_MELS, FMIN_HZ, FMAX_HZ = 64, 30.0, 16000.0
    MAX_FRAMES = 6  # the maximum filter's memory (frames before)
    AFTER = 2  # frames of look-ahead of the peak picker
    PRE_MAX_S, PRE_AVG_S = 0.03, 0.1
    OFFSET_S = 0.007  # from the peak frame's end to the onset time reported
    REL_DECAY_DB_S = 3.0

    def __init__(self, sample_rate: float, *, delta: float = 0.4, rel_db: float = 50.0, floor_db: float = -90.0,
                 min_interval_s: float = 0.03):
        self.sample_rate = _positive("sample_rate", sample_rate)
        self.delta = _positive("delta", delta)
        self.rel_db = _positive("rel_db", rel_db)
        if not isinstance(floor_db, (int, float)) or isinstance(floor_db, bool) or not -200 <= floor_db < 0:
            raise UserError(f"floor_db must be a level in dB in [-200, 0), got {floor_db!r}")
        self.floor_db = float(floor_db)
        self.min_interval_s = _positive("min_interval_s", min_interval_s, allow_zero=True)
        sr = self.sample_rate
        self.hop = hop_samples(sr)
        self.frame = 4 * self.hop
        hop_s = self.hop / sr
        self._pre_max = max(1, round(self.PRE_MAX_S / hop_s))
        self._pre_avg = max(1, round(self.PRE_AVG_S / hop_s))
        self._wait = round(self.min_interval_s / hop_s)
        self._window = np.hanning(self.frame + 1)[:-1]
        self._bank = _mel_bank(sr, self.frame, self.N_MELS, self.FMIN_HZ, self.FMAX_HZ)
        self._norm = (self._window.sum() / 2) ** 2
        self._decay = self.REL_DECAY_DB_S * hop_s  # dB a frame
        self.reset()

    @property
    def latency_s(self) -> float:
        """The longest an onset can wait before it is declared: the peak picker's look-ahead
        (2 hops) and the 7 ms from the onset's time to its peak frame's end; the caller's block
        buffering comes on top."""
        return self.AFTER * self.hop / self.sample_rate + self.OFFSET_S

    def reset(self) -> None:
        """Forget all input: the next sample fed is time 0 again."""
        self._pending = np.zeros(0)
        self._tail = np.zeros(self.frame - self.hop)  # the samples before the next hop: silence
        self._k = 0  # frames computed; frame k ends at sample k * hop
        self._loudest = -math.inf  # max over frames j of (loudest band + j * decay): the held peak, unrolled
        self._levels = np.full((self.MAX_FRAMES, self.N_MELS), self.floor_db)  # the last frames' 3-band maxima
        # The flux of the frames not yet decided, after the last 100 ms of decided ones (silence before).
        self._flux = np.zeros(self._pre_avg)
        self._decided = 0  # frames decided
        self._last_onset = -10 ** 9

    def _frames(self, hops: np.ndarray) -> np.ndarray:
        """The flux of the frames that end with each of these hops, shape (m,)."""
        m, h = hops.shape
        x = np.concatenate([self._tail, hops.ravel()])
        self._tail = x[x.size - (self.frame - h):]
        frames = np.lib.stride_tricks.sliding_window_view(x, self.frame)[::h][:m]
        power = np.abs(np.fft.rfft(frames * self._window, axis=1)) ** 2 / self._norm
        # einsum's own loops, not BLAS: a frame's levels must not depend on how many frames came with it.
        bands = np.einsum("fk,bk->fb", power, self._bank)
        level = 10.0 * np.log10(np.maximum(bands, 10.0 ** (self.floor_db / 10.0)))
        k = self._k + 1 + np.arange(m)
        unrolled = np.maximum.accumulate(np.concatenate([[self._loudest], level.max(axis=1) + k * self._decay]))[1:]
        self._loudest = unrolled[-1]
        level = np.maximum(level, (unrolled - k * self._decay - self.rel_db)[:, None])
        self._k += m
        padded = np.pad(level, ((0, 0), (1, 1)), mode="edge")
        spread = np.maximum(np.maximum(padded[:, :-2], padded[:, 1:-1]), padded[:, 2:])
        history = np.concatenate([self._levels, spread])
        before = np.lib.stride_tricks.sliding_window_view(history[:-1], self.MAX_FRAMES, axis=0).max(axis=2)
        self._levels = history[history.shape[0] - self.MAX_FRAMES:]
        return np.maximum(level - before, 0.0).sum(axis=1) / self.N_MELS

    def process(self, block) -> list[float]:
        """Feed samples, shape (n,) or (n, channels) (channels are averaged); return the onsets
        (s from the first sample fed) that can be declared with the samples so far."""
        x = mono(block)
        # float32 first: the microphone's samples are float32, a file's the same samples as float64.
        data = np.concatenate([self._pending, x.astype(np.float32).astype(np.float64)])
        h = self.hop
        m = data.size // h
        self._pending = data[m * h:]
        if m == 0:
            return []
        self._flux = np.concatenate([self._flux, self._frames(data[:m * h].reshape(m, h))])
        # Frame k (the first not decided) needs pre_avg frames before it and AFTER after it.
        pa, pm, after = self._pre_avg, self._pre_max, self.AFTER
        n_ready = self._flux.size - pa - after
        out = []
        if n_ready > 0:
            win = np.lib.stride_tricks.sliding_window_view(self._flux, pa + after + 1)[:n_ready]
            centre = win[:, pa]
            peak = (centre > 0) & (centre >= win[:, pa - pm:].max(axis=1)) \
                & (centre >= win.sum(axis=1) / (pa + after + 1) + self.delta)
            for i in np.flatnonzero(peak):
                k = self._decided + 1 + int(i)  # frames are counted from 1: frame 0 is the silence before
                if k - self._last_onset >= self._wait:
                    self._last_onset = k
                    out.append(max(0.0, k * h / self.sample_rate - self.OFFSET_S))
            self._decided += n_ready
            self._flux = self._flux[n_ready:]
        return out

    def flush(self, duration_s: float) -> list[float]:
        """The onsets still held by the look-ahead at the end of a stream of ``duration_s``:
        silence is fed to release them, and those in the stream's last frame are dropped, since
        the cut to silence is itself a transient (a held tone would end in an onset)."""
        out = self.process(np.zeros(self.frame + (self.AFTER + 1) * self.hop - self._pending.size))
        return [t for t in out if t < duration_s - self.frame / self.sample_rate]


def detect_onsets(signal, sample_rate: float, **kw) -> np.ndarray:
    """Onset times (s from the first sample), shape (n,), of a whole signal, shape (n,) or
    (n, channels): the streaming detector (:class:`OnsetDetector`, same keywords) fed the
    signal, then flushed (:meth:`OnsetDetector.flush`)."""
    det = OnsetDetector(sample_rate, **kw)
    x = np.asarray(signal, dtype=np.float64)
    n = x.shape[0] if x.ndim else 0
    out = det.process(x)
    return np.asarray(out + det.flush(n / det.sample_rate), dtype=np.float64)
