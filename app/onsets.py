"""Onsets from sound: the :class:`OnsetSource` protocol and the streaming onset detector.

Every source of rhythm the app knows (taps, a metronome, a microphone, an audio file, MIDI)
hands the real-time loop onset times in seconds on ONE session clock: ``time.perf_counter()``
minus the session's ``t0``.  The protocol below is that contract; the implementations live in
``app.metronome``, ``app.audio``, ``app.midi`` and ``app.keyboard``.

The detector (:class:`OnsetDetector`) is aubio's high-frequency-content onset function and
peak picker (Masri 1996; Brossier 2006), through the ``aubio-ledfx`` wheels, chosen by
``benchmarks/onsets.py``: on General-MIDI renderings of drums, bass, piano, soft legato piano,
a 3:2 polyrhythm and a pop groove it scores onset F >= 0.96 on every file (mir_eval, 50 ms),
where corob's first spectral-flux detector (``benchmarks/spectral_flux_v0.py``) scored
0.37-0.99 and flooded on steady tones (55 onsets in 3 s of a 440 Hz sine).  Around aubio:

* analysis sizes scale with the sample rate: hop = the power of two nearest below 6 ms, frame
  = 4 hops (256 and 1024 samples at 44.1 and 48 kHz), and the reported onset is aubio's peak
  moved back by 4 hops, so an onset is declared at most 5 hops (29 ms at 44.1 kHz) after
  its time (:attr:`OnsetDetector.latency_s`);
* aubio's own silence gate looks at the newest hop when a peak is confirmed, which drops every
  short click followed by digital silence; it is replaced by a gate on the peak level of the
  last 2 frames (``silence_db``), and aubio is fed the signal plus a constant 1e-6 so its
  gate never fires;
* the stream's start: what came before it is taken as silence (aubio is first fed a pre-roll
  of it), so a file that begins with a drum hit has an onset at 0 s, one that begins with a
  held tone exactly one, at 0 s, and onsets in the first tens of ms count like any others;
* blocks of any size are cut into hops, so a file fed at once (:func:`detect_onsets`) and
  the same samples fed live give identical onsets.
"""

from __future__ import annotations

import collections
import math
from typing import Protocol, runtime_checkable

import numpy as np

from corob.errors import SetupError, UserError

__all__ = ["OnsetSource", "OnsetDetector", "detect_onsets", "INPUT_CHOICES", "EVENT_CHOICES"]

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


def _aubio():
    try:
        import aubio
    except ImportError:
        raise SetupError("onset detection needs aubio (pip install aubio-ledfx, part of corob[app])") from None
    return aubio


class OnsetDetector:
    """Streaming onset detector: feed blocks of any size, get onset times back.

    ``sample_rate`` in Hz; ``threshold``: aubio's peak-picking threshold (0.5: the
    measured choice, see the module docstring); ``silence_db``: onsets where the signal's
    peak over the last two frames is below this level (dBFS) are dropped;
    ``min_interval_s``: the shortest interval between two onsets.

    :meth:`process` returns onset times in seconds from the first sample fed.
    """

    HOP_S = 0.006  # the hop: the power of two of samples nearest below this

    def __init__(self, sample_rate: float, *, threshold: float = 0.5, silence_db: float = -70.0,
                 min_interval_s: float = 0.05):
        self.sample_rate = _positive("sample_rate", sample_rate)
        self.threshold = _positive("threshold", threshold)
        if not isinstance(silence_db, (int, float)) or isinstance(silence_db, bool) or not -200 <= silence_db <= 0:
            raise UserError(f"silence_db must be a level in dBFS in [-200, 0], got {silence_db!r}")
        self.silence_db = float(silence_db)
        self.min_interval_s = _positive("min_interval_s", min_interval_s, allow_zero=True)
        self.hop = 2 ** max(4, int(math.floor(math.log2(self.HOP_S * self.sample_rate))))
        self.frame = 4 * self.hop
        self._delay = 4 * self.hop
        self._gate = 10.0 ** (self.silence_db / 20.0)
        self._aubio_mod = _aubio()
        self.reset()

    @property
    def latency_s(self) -> float:
        """The longest an onset can wait before it is declared: aubio's peak picker looks
        ``delay`` (4 hops) ahead and the peak lies within the newest hop; the caller's block
        buffering comes on top."""
        return (self._delay + self.hop) / self.sample_rate

    def reset(self) -> None:
        """Forget all input: the next sample fed is time 0 again."""
        o = self._aubio_mod.onset("hfc", self.frame, self.hop, int(round(self.sample_rate)))
        o.set_threshold(self.threshold)
        o.set_silence(-200.0)  # never: the gate below replaces it
        o.set_minioi_s(self.min_interval_s)
        o.set_delay(self._delay)
        self._onset = o
        self._pending = np.zeros(0, dtype=np.float32)
        self._peaks = collections.deque([0.0] * (2 * self.frame // self.hop), maxlen=2 * self.frame // self.hop)  # of the last hops, for the gate
        # aubio treats its first frames apart (an onset at 0 whenever they are not silent, then
        # none for min_interval_s): a pre-roll of silence takes it past them, so the stream's
        # first samples are peak-picked like any others (an onset in them counts).
        n_pre = self._delay + self.frame + int(math.ceil(self.min_interval_s * self.sample_rate))
        self._pre = self.hop * int(math.ceil(n_pre / self.hop))
        self.process(np.zeros(self._pre))

    def process(self, block) -> list[float]:
        """Feed samples, shape (n,) or (n, channels) (channels are averaged); return the onsets
        (s from the first sample fed) that can be declared with the samples so far."""
        x = np.asarray(block, dtype=np.float64)
        if x.ndim == 2:
            x = x.mean(axis=1)
        if x.ndim != 1:
            raise UserError(f"block must have shape (n,) or (n, channels), got shape {np.shape(block)}")
        if not np.all(np.isfinite(x)):
            raise UserError("block contains NaN or infinite samples")
        data = np.concatenate([self._pending, x.astype(np.float32)])
        h, sr = self.hop, self.sample_rate
        m = data.size // h
        hops = data[:m * h].reshape(m, h)
        peaks = np.abs(hops).max(axis=1) if m else np.zeros(0)
        hops = hops + np.float32(1e-6)  # aubio's gate never fires on a floor far below any sound (-120 dBFS)
        out = []
        for k in range(m):
            self._peaks.append(float(peaks[k]))
            if self._onset(hops[k])[0]:
                t = (self._onset.get_last() - self._pre) / sr
                if max(self._peaks) >= self._gate:
                    out.append(max(0.0, t))  # a sound from the first sample: aubio's peak can fall a hop early
        self._pending = data[m * h:]
        return out

    def flush(self, duration_s: float) -> list[float]:
        """The onsets still held by the look-ahead at the end of a stream of ``duration_s``:
        silence is fed to release them, and those in the stream's last frame are dropped, since
        the cut to silence is itself a transient (a held tone would end in an onset)."""
        out = self.process(np.zeros(self._delay + 2 * self.hop - self._pending.size))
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
