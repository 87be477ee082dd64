"""corob's first onset detector (app/onsets.py until issue 12), kept as the benchmark's baseline.

Log-magnitude spectral flux, mean over bins, a running-median threshold and a sub-hop
energy-ratio refinement (Dixon 2006; Boeck, Krebs & Schedl 2012).  Excellent on clicks
(error < 3 ms), but on music it fires 1-2 extra onsets per note and floods on steady tones
(benchmarks/onsets.py measures both); the app now uses :class:`app.onsets.OnsetDetector`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from app.onsets import mono


def _positive(name, value, *, integer=False, allow_zero=False):
    types = (int, np.integer) if integer else (int, float, np.integer, np.floating)
    ok_type = isinstance(value, types)
    if isinstance(value, (bool, np.bool_)) or not ok_type or not math.isfinite(value) \
            or value < 0 or (value == 0 and not allow_zero):
        kind = "an integer" if integer else "a number"
        raise ValueError(f"{name} must be {kind} {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return int(value) if integer else float(value)


class SpectralFluxDetector:
    """Streaming onset detector: feed blocks of any size, get onset times back.

    ``sample_rate`` in Hz; ``hop`` and ``frame`` in samples (frame a multiple of hop);
    ``gamma``: log compression of magnitudes normalised so a full-scale sine peaks at 1;
    ``delta``: the threshold's floor, in mean log-flux per bin; ``ratio``: multiple of the
    running median of the flux over the past ``median_s``; ``pre_max_s``: how far back a peak
    must dominate; ``post_max``: look-ahead in hops; ``refractory_s``: the shortest interval
    between two onsets; ``refine``: sub-hop refinement (off: the onset is the centre of frame
    k's newest hop).

    :meth:`process` returns onset times in seconds from the first sample fed.  Nothing before
    the stream is assumed: the first frame is the flux's reference and the first ``median_s``
    of flux trains the threshold, so no onset is declared in the first ``warmup_s``.
    """

    def __init__(self, sample_rate: float, hop: int = 128, frame: int = 512, *, gamma: float = 100.0,
                 delta: float = 1e-4, ratio: float = 2.0, median_s: float = 0.1, pre_max_s: float = 0.01,
                 post_max: int = 1, refractory_s: float = 0.05, refine: bool = True):
        self.sample_rate = _positive("sample_rate", sample_rate)
        self.hop = _positive("hop", hop, integer=True)
        self.frame = _positive("frame", frame, integer=True)
        if self.frame % self.hop or self.frame < 2 * self.hop:
            raise ValueError(f"frame must be a multiple of hop and at least 2 hops, got frame={frame!r}, hop={hop!r}")
        self.gamma = _positive("gamma", gamma)
        self.delta = _positive("delta", delta)
        self.ratio = _positive("ratio", ratio, allow_zero=True)
        self.refractory_s = _positive("refractory_s", refractory_s, allow_zero=True)
        self.post_max = _positive("post_max", post_max, integer=True)
        self.refine = bool(refine)
        hop_s = self.hop / self.sample_rate
        self._n_median = max(1, int(round(_positive("median_s", median_s) / hop_s)))
        self._n_pre = max(1, int(round(_positive("pre_max_s", pre_max_s) / hop_s)))
        # The refinement searches the whole frame: with log compression the flux of a noise
        # burst can peak three hops after it entered the frame, when spectral holes fill in.
        self._search = self.frame
        # The energy windows of the refinement (~0.4 ms); a split at the frame's end looks m
        # samples ahead, which the peak picker's look-ahead hop must already hold.
        self._m = min(max(8, int(round(4e-4 * self.sample_rate))), self.post_max * self.hop)
        self._window = np.hanning(self.frame + 1)[:-1]  # periodic Hann: hops overlap-add flat
        self._scale = 2.0 / self._window.sum()
        self.reset()

    @property
    def latency_s(self) -> float:
        """The longest an onset can wait before it is declared: one frame (the onset may sit
        anywhere in the frame whose flux peaks) plus the peak picker's look-ahead.  Typical
        waits are one to three hops; the caller's block buffering comes on top."""
        return (self._search + self.post_max * self.hop) / self.sample_rate

    @property
    def warmup_s(self) -> float:
        """The start of a stream in which no onset can be declared (reference frame, threshold training)."""
        return (self.frame + self._n_median * self.hop) / self.sample_rate

    def reset(self) -> None:
        """Forget all input: the next sample fed is time 0 again."""
        self._n_hist = self._n_median + self.post_max + 1
        self._buf = np.zeros(0)
        self._buf_start = 0  # absolute sample index of _buf[0]
        self._n_in = 0
        self._next_end = self.frame  # end sample (exclusive) of the next frame to analyse
        self._prev_logmag = None
        self._flux = np.zeros(0)  # flux of the latest hops, oldest first
        self._n_flux = 0  # flux values computed since the stream start
        self._last_onset = -math.inf  # in samples

    def process(self, block) -> list[float]:
        """Feed samples, shape (n,) or (n, channels) (channels are averaged); return the onsets
        (s from the first sample fed) that can be declared with the samples so far."""
        x = mono(block)  # the app's input check: the detector, not the check, is what stays frozen
        out: list[float] = []
        # Bounded chunks keep the frame matrix small when a whole file is fed at once.
        chunk = 256 * self.hop
        for i in range(0, x.size, chunk):
            out.extend(self._process(x[i:i + chunk]))
        return out

    def _process(self, x: np.ndarray) -> list[float]:
        self._buf = np.concatenate([self._buf, x])
        self._n_in += x.size
        onsets: list[float] = []
        if self._n_in >= self._next_end:
            n_frames = (self._n_in - self._next_end) // self.hop + 1
            first = self._next_end - self.frame - self._buf_start
            frames = sliding_window_view(self._buf[first:first + (n_frames - 1) * self.hop + self.frame],
                                         self.frame)[::self.hop] if n_frames > 1 else \
                self._buf[first:first + self.frame][None, :]
            logmag = np.log1p(self.gamma * self._scale * np.abs(np.fft.rfft(frames * self._window, axis=1)))
            if self._prev_logmag is None:
                # The first full frame is only the reference: what came before the stream is
                # unknown, and padding it with silence would make every stream start an onset.
                self._prev_logmag, logmag = logmag[0], logmag[1:]
            if logmag.shape[0]:
                ref = np.vstack([self._prev_logmag, logmag[:-1]])
                flux = np.maximum(logmag - ref, 0.0).mean(axis=1)
                self._prev_logmag = logmag[-1]
                onsets = self._pick(flux)
            self._next_end += n_frames * self.hop
        keep = self.frame + self._search + self._m + (self.post_max + 1) * self.hop
        if self._buf.size > keep:
            self._buf_start += self._buf.size - keep
            self._buf = self._buf[-keep:]
        return onsets

    def _pick(self, new_flux: np.ndarray) -> list[float]:
        """Peak-pick the hops that the new flux values complete (candidates ``post_max`` back).

        Flux value i (counted from the stream start) belongs to the frame ending at sample
        ``frame + (i + 1) hop``; the first ``median_s`` of flux only trains the threshold.
        """
        n_old = self._flux.size
        f = np.concatenate([self._flux, new_flux])
        i0 = self._n_flux - n_old  # stream index of f[0]
        self._n_flux += new_flux.size
        self._flux = f[-(self._n_hist + self._n_pre):]
        n_med, n_pre, post = self._n_median, self._n_pre, self.post_max
        c = np.arange(max(n_med, n_pre, n_old - post), f.size - post)
        if c.size == 0:
            return []
        if c.size > 4:
            thr = self.delta + self.ratio * np.median(sliding_window_view(f, n_med)[c - n_med], axis=1)
            before = sliding_window_view(f, n_pre).max(axis=1)[c - n_pre]
            after = sliding_window_view(f, post).max(axis=1)[c + 1]
            fc = f[c]
            hits = c[(fc > thr) & (fc > before) & (fc >= after)]
        else:  # the live case, a hop or two per call: slices cost less than window views
            hits = [k for k in c if f[k] > self.delta + self.ratio * np.median(f[k - n_med:k])
                    and f[k] > f[k - n_pre:k].max() and f[k] >= f[k + 1:k + 1 + post].max()]
        onsets = []
        for k in hits:
            end = self.frame + (i0 + int(k) + 1) * self.hop
            at = self._refine(end) if self.refine else end - self.hop / 2
            if at - self._last_onset >= self.refractory_s * self.sample_rate:
                self._last_onset = at
                onsets.append(at / self.sample_rate)
        return onsets

    def _refine(self, end: int) -> float:
        """The sample in [end - frame, end) with the largest after/before energy ratio."""
        m, s = self._m, self._search
        i0 = end - s - m - self._buf_start
        seg = self._buf[i0:end + m - self._buf_start]
        e = np.concatenate([[0.0], np.cumsum(seg * seg)])
        win = e[m:] - e[:-m]  # win[j] = energy of seg[j : j + m]
        before, after = win[:s], win[m:m + s]  # split at seg index m + j, for j in [0, s)
        # A floor relative to the louder side keeps digital silence from making ratios of zeros.
        floor = 1e-12 + 1e-6 * after.max()
        j = int(np.argmax((after + floor) / (before + floor)))
        return float(end - s + j)


def detect_onsets_v0(signal, sample_rate: float, **kw) -> np.ndarray:
    """Onset times (s from the first sample), shape (n,), of a whole signal, shape (n,) or
    (n, channels): the streaming detector (:class:`SpectralFluxDetector`, same keywords) fed
    the signal, then flushed with one frame of silence so onsets near the end are declared."""
    det = SpectralFluxDetector(sample_rate, **kw)
    x = np.asarray(signal, dtype=np.float64)
    out = det.process(x)
    out += det.process(np.zeros(det.frame))
    n = x.shape[0] if x.ndim else 0
    return np.asarray([t for t in out if t < n / det.sample_rate], dtype=np.float64)
