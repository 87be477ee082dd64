"""Beats from sound: a whole-file tracker for files and a causal tracker for live input.

A song has many onsets per beat (hats on eighths, bass, chords); a person playing one expects
the robot to step with its beat.  Two trackers, one per situation:

* :func:`track_beats` (files: the whole signal is known ahead): Ellis's dynamic-programming
  tracker (D. Ellis, "Beat tracking by dynamic programming", J. New Music Research 2007),
  the method of librosa's ``beat_track``, in NumPy:

      E_k  = sum over bins of max(0, log(1 + g|X_k|) - log(1 + g|X_{k-1}|)), high-passed, unit sd
      P    = argmax over lags of (0.3 autocorr(E) + 0.7 autocorr(onset train)) x a log-normal
             tempo prior (centre 120 bpm, 1 octave; see :func:`_tempo_lag` for the mix)
      C_k  = E_k + max over j in [k - 2P, k - P/2] of (C_j - tightness (log((k - j) / P))^2)

  and the beats are the back-trace of the best C near the end; the onset train is aubio's HFC
  onsets (:func:`_tempo_cues`).  One global tempo: a piece whose tempo changes gets beats at the
  tempo that fits it best.  Kept where it measures better than the maintained alternatives, on
  the real recordings of ``benchmarks/realset`` (18 excerpts, human-annotated beats; mean F at
  70 ms / CMLt / AMLt, untrimmed; ``benchmarks/onsets.py``):

      track_beats (this)                 0.93 / 0.93 / 0.98
      librosa 0.11 beat.beat_track       0.72 / 0.59 / 0.73
      madmom 0.17.dev0 RNN + DBN         0.98 / 0.93 / 0.98
      LiveBeatTracker (causal, below)    0.64 / 0.51 / 0.52

  and on the renders of ``benchmarks/musicset.py`` it scores F 1.00 on every steady file,
  librosa 0.98.  madmom is not adopted: its PyPI release (0.16.1) fails to import on
  Python >= 3.10, the fixed source is unreleased, and its models are CC BY-NC-SA; Beat This!
  downloads its weights at first use, which cannot be reached here.
* :class:`LiveBeatTracker` (microphone): aubio's causal ``tempo`` (P. Brossier, "Automatic
  annotation of musical audio for interactive applications", 2006; via the ``aubio-ledfx``
  wheels), fed block by block.  It predicts each beat from the past only; a beat is declared
  at most one hop (5.8 ms) after its time (:attr:`LiveBeatTracker.latency_s`), and it needs a
  few beats to lock, and again after a tempo change: 6-8 s (12-16 beats) until 4 beats in a
  row are on the beat, for steps between 90 and 140 bpm (``benchmarks/live_beats.py``).
"""

from __future__ import annotations

import math

import numpy as np

from corob.errors import SetupError

from .onsets import OnsetDetector, hop_samples, mono

__all__ = ["track_beats", "beat_envelope", "LiveBeatTracker"]

#: The tracker's analysis hop in seconds (about 11.6 ms at 44.1 kHz).
HOP_S = 512 / 44100
#: Below this peak level (-70 dBFS) a tempo cue is silence.
SILENCE = 10 ** (-70 / 20)
TEMPO_RANGE_BPM = (40.0, 240.0)


def beat_envelope(signal, sample_rate: float) -> tuple[np.ndarray, float]:
    """(onset strength per hop, shape (k,), the hop in s): log-magnitude spectral flux summed over
    bins below 8 kHz, minus its 1-s running mean, in units of its standard deviation."""
    sr = float(sample_rate)
    hop = max(1, int(round(HOP_S * sr)))
    frame = 4 * hop
    # One frame of silence before the signal: a beat on its very first sample is an onset too.
    x = np.concatenate([np.zeros(frame - hop), mono(signal, "signal")])
    if x.size < frame * 2:
        return np.zeros(0), hop / sr
    n = (x.size - frame) // hop + 1
    win = np.hanning(frame + 1)[:-1]
    nbin = int(8000.0 * frame / sr) + 1
    mags = np.empty((n, min(nbin, frame // 2 + 1)))
    frames = np.lib.stride_tricks.sliding_window_view(x, frame)[::hop]
    for i in range(0, n, 512):  # bounded chunks keep the windowed copy small
        spec = np.abs(np.fft.rfft(frames[i:i + 512] * win, axis=1))[:, :mags.shape[1]]
        mags[i:i + spec.shape[0]] = np.log1p(100.0 * spec / (win.sum() / 2))
    flux = np.concatenate([[0.0], np.maximum(np.diff(mags, axis=0), 0.0).sum(axis=1)])
    w = max(1, int(round(1.0 / (hop / sr))))
    kernel = np.ones(w) / w
    flux = flux - np.convolve(flux, kernel, mode="same")
    flux = np.maximum(flux, 0.0)
    sd = flux.std()
    return (flux / sd if sd > 0 else flux), hop / sr


def _norm_autocorr(x: np.ndarray, n_lags: int) -> np.ndarray:
    e = x - x.mean()
    f = np.fft.rfft(e, 2 * e.size)
    ac = np.fft.irfft(f * np.conj(f))[:n_lags]
    return ac / ac[0] if ac[0] > 0 else ac


def _tempo_lag(env: np.ndarray, train: np.ndarray, hop_s: float, *, centre_bpm: float = 120.0,
               octave_sd: float = 1.0, env_weight: float = 0.3) -> float:
    """The beat period in hops: the peak of the autocorrelations of the onset strength ``env``
    and of the onset train ``train`` (every detected onset weighs 1), mixed ``env_weight`` :
    1 - ``env_weight``, under a log-normal prior on the tempo (as librosa's).

    The strength alone halves the tempo of kits whose kick and snare differ much in level
    (its autocorrelation peaks at the kick-snare cycle); the train alone doubles slow songs
    with eighth notes; measured on benchmarks/musicset.py, the 0.3 : 0.7 mix finds the
    tempo of every drum and pop file from 80 bpm up and doubles 60-70 bpm pop."""
    lo = int(math.floor(60.0 / TEMPO_RANGE_BPM[1] / hop_s))
    hi = min(int(math.ceil(60.0 / TEMPO_RANGE_BPM[0] / hop_s)), env.size - 1)
    if hi <= lo + 2:
        return 0.0
    ac = env_weight * _norm_autocorr(env, hi + 2) + (1.0 - env_weight) * _norm_autocorr(train, hi + 2)
    lags = np.arange(lo, hi + 1)
    bpm = 60.0 / (lags * hop_s)
    score = ac[lo:hi + 1] * np.exp(-0.5 * (np.log2(bpm / centre_bpm) / octave_sd) ** 2)
    k = int(np.argmax(score))
    lag = float(lags[k])
    if 0 < k < lags.size - 1:  # parabolic interpolation of the peak
        a, b, c = score[k - 1], score[k], score[k + 1]
        d = a - 2 * b + c
        if d < 0:
            lag += 0.5 * (a - c) / d
    return lag


def _tempo_cues(signal, sample_rate: float) -> np.ndarray:
    """The onsets whose periodicity gives the tempo: aubio's HFC onsets at aubio's own threshold
    (1024/256 samples at 44.1 kHz), gated on the level around each (below -70 dBFS: silence).  Not the app's onset
    detector (:mod:`app.onsets`): that one also hears the hats and rides between the beats, which
    is right for the robot's impulses but pulls the tempo to 1.5 beats on a drummer's fills
    (measured on ``benchmarks/realset``: mean beat F 0.85 with its onsets, 0.92 with these).
    The price: an 8-bit file's quantisation noise in a reverb tail has HFC onsets of its own,
    which halve the tempo there (aubio's threshold 0.5 keeps it, at real F 0.83)."""
    try:
        import aubio
    except ImportError:
        raise SetupError("beat tracking needs aubio (pip install aubio-ledfx)") from None
    x = mono(signal, "signal").astype(np.float32)
    hop = hop_samples(sample_rate)
    o = aubio.onset("hfc", 4 * hop, hop, int(round(sample_rate)))
    # aubio's silence gate looks at the newest hop when a peak is confirmed, which drops a short
    # click followed by digital silence: a gate on the level around the onset replaces it.
    o.set_silence(-200.0)
    x = np.concatenate([x, np.zeros(4 * hop, dtype=np.float32)])  # releases the last onsets
    fed = x + np.float32(1e-6)  # and a floor far below any sound (-120 dBFS), so the gate never fires
    out = []
    for i in range(0, x.size - hop + 1, hop):
        if o(fed[i:i + hop])[0]:
            out.append(o.get_last())
    n = np.asarray(out, dtype=np.int64)
    frame = 4 * hop
    loud = [np.abs(x[max(0, k - frame):k + frame]).max(initial=0.0) >= SILENCE for k in n]
    return n[np.asarray(loud, dtype=bool)] / float(sample_rate)


def track_beats(signal, sample_rate: float, *, tightness: float = 100.0, min_onsets: int = 4) -> np.ndarray:
    """Beat times (s from the first sample), shape (n,), of a whole signal (see the module
    docstring).  The beats span the music only: from its first to its last onset
    (:func:`_tempo_cues`), and there are none when it has fewer than
    ``min_onsets`` onsets (silence, steady noise, held tones)."""
    onsets = _tempo_cues(signal, sample_rate)
    if onsets.size < min_onsets:
        return np.zeros(0)
    env, hop_s = beat_envelope(signal, sample_rate)
    # The onsets as a train on the envelope's hops (an onset at t peaks in frame t / hop + 1, see
    # below), a little smoothed: only its periodicity is used.
    train = np.zeros(env.size)
    train[np.clip(np.round(onsets / hop_s).astype(int) + 1, 0, env.size - 1)] = 1.0
    train = np.convolve(train, [0.25, 0.5, 1.0, 0.5, 0.25], mode="same")
    period = _tempo_lag(env, train, hop_s)
    if period <= 0:
        return np.zeros(0)
    n = env.size
    score = env.astype(np.float64).copy()
    back = np.full(n, -1)
    lo, hi = int(round(period / 2)), int(round(2 * period))
    offsets = np.arange(lo, hi + 1)
    penalty = tightness * np.log(offsets / period) ** 2
    for k in range(lo, n):
        j = k - offsets
        ok = j >= 0
        cand = score[j[ok]] - penalty[ok]
        if cand.size:
            b = int(np.argmax(cand))
            if cand[b] > 0:
                score[k] += cand[b]
                back[k] = j[ok][b]
    # The last beat: the best score in the final period.
    tail = np.arange(max(0, n - int(round(period))), n)
    k = int(tail[np.argmax(score[tail])])
    beats = []
    while k >= 0:
        beats.append(k)
        k = int(back[k])
    # Frame k ends k + 1 hops into the signal; with the Hann window an onset's flux peaks when
    # it is about 2 hops inside the frame (measured: 14-20 ms late on the music set otherwise).
    t = np.maximum(0.0, (np.asarray(beats[::-1], dtype=np.float64) - 1.0) * hop_s)
    tol = 0.07  # mir_eval's beat tolerance: a beat this close to the first onset is on it
    return t[(t >= onsets[0] - tol) & (t <= onsets[-1] + tol)]


class LiveBeatTracker:
    """Causal beats, block by block: aubio's ``tempo`` (see the module docstring).

    ``process(block)`` takes samples of any block size, shape (n,) or (n, channels), and
    returns the beat times (s from the first sample fed) declared with them.  aubio keeps
    predicting beats through steady noise; a beat is passed on only within ``gate_s`` of an
    onset (:class:`app.onsets.OnsetDetector` runs beside it), so silence, noise and held
    tones give none.

    The onset function and sizes (HFC, 1024/256 samples at 44.1 kHz) are the measured choice:
    aubio's default (specflux, 1024/512) fell to beat F 0.76-0.82 after 8 beats on two of the
    Hydrogen kits of benchmarks/musicset.py, HFC keeps >= 0.94 on all but the clipped groove.
    """

    METHOD = "hfc"

    def __init__(self, sample_rate: float, *, buf_s: float = 1024 / 44100, hop_s: float = 256 / 44100,
                 gate_s: float = 2.0):
        try:
            import aubio
        except ImportError:
            raise SetupError("live beat tracking needs aubio (pip install aubio-ledfx)") from None
        sr = float(sample_rate)
        if not math.isfinite(sr) or sr <= 0:
            raise ValueError(f"sample_rate must be a number > 0, got {sample_rate!r}")
        self.sample_rate = sr
        self.hop = max(16, int(round(hop_s * sr)))
        self.buf = max(2 * self.hop, int(round(buf_s * sr)))
        self.gate_s = float(gate_s)
        self._aubio = aubio
        self._onsets = OnsetDetector(sr)
        self.reset()

    @property
    def latency_s(self) -> float:
        """The longest a beat can wait before it is declared: one hop (aubio places a beat
        within the hop that completes it, or predicts it ahead)."""
        return self.hop / self.sample_rate

    def reset(self) -> None:
        self._tempo = self._aubio.tempo(self.METHOD, self.buf, self.hop, int(round(self.sample_rate)))
        self._pending = np.zeros(0, dtype=np.float32)
        self._onsets.reset()
        self._last_onset = -math.inf

    def process(self, block) -> list[float]:
        x = mono(block).astype(np.float32)
        data = np.concatenate([self._pending, x])
        out = []
        h = self.hop
        i = 0
        while i + h <= data.size:
            hop = data[i:i + h]
            found = self._onsets.process(hop)
            if found:
                self._last_onset = found[-1]
            if self._tempo(hop)[0]:
                t = float(self._tempo.get_last_s())
                # The onset detector declares up to its latency later: compare with its horizon.
                if t - self._last_onset <= self.gate_s + self._onsets.latency_s:
                    out.append(t)
            i += h
        self._pending = data[i:]
        return out
