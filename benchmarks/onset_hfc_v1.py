"""corob's onset detector before the real recordings (frozen here as the benchmarks' baseline).

aubio's high-frequency-content onset function and peak picker at threshold 0.5, chosen on the
renders of ``benchmarks/musicset.py`` alone; it scored onset F 0.918 on the held-out real
recordings of ``benchmarks/realset`` (0.77 on madmom's), and was replaced by the log-mel flux
of :mod:`app.onsets`.  ``benchmarks/onsets.py`` prints it as "corob previous".
"""

from __future__ import annotations

import collections
import math

import numpy as np

from app.onsets import mono
from corob.errors import SetupError, UserError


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
        x = mono(block)  # the app's input check: the detector, not the check, is what stays frozen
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


def detect_onsets_hfc(signal, sample_rate: float, **kw) -> np.ndarray:
    """Onset times (s) of a whole signal by the frozen HFC detector (same keywords)."""
    det = OnsetDetector(sample_rate, **kw)
    x = np.asarray(signal, dtype=np.float64)
    n = x.shape[0] if x.ndim else 0
    out = det.process(x)
    return np.asarray(out + det.flush(n / det.sample_rate), dtype=np.float64)
