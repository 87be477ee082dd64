"""Candidate onset detectors, scored on the renders and the *tuning* real recordings only.

A record of the search for the app's detector (``flux-max-rel`` was adopted, floored at -90 dB
instead of -70 so taps at -54 dBFS still count: :mod:`app.onsets`), for one that keeps the
renders (every file within 0.02 of the HFC detector at threshold 0.5, steady tones <= 1 onset) and reaches librosa's defaults
on real drums.  Nothing here reads ``realset.HELD_OUT``.  Candidates (all causal, 256/1024-sample
hop/frame at 44.1 kHz, log-power mel bands, 30 Hz - 16 kHz, positive differences averaged over bands):

* ``flux-max``: SuperFlux-style (Böck & Widmer 2013): each band against the maximum, over 3 bands and
  the previous W frames, of the frames before it; mean + delta threshold, 2 frames of look-ahead;
* ``flux-hold``: each band against a peak hold of the frames before it that decays r dB a frame
  (a decay's beating and a sample's second, weaker transient stay under it);
* ``hybrid``: flux-hold onsets, plus flux-max onsets that aubio's HFC (threshold 0.058) confirms
  within 20 ms;
* ``flux-max-rel``: flux-max with every band also floored 50 dB below the loudest band so far
  (held, decaying 3 dB/s): the quantization noise of 8-bit audio stays under it (8-bit drums 0.86
  to 0.97, tuning mean 0.929 to 0.956); left: h-electro 0.89, a mid-band burst (370 Hz - 2.7 kHz,
  15-20 dB up) inside a held electro kick that the score does not count and HFC does not hear;
* ``flux-split``: three flux-max-rel functions merged (30 ms): all bands at delta 3 (strong
  onsets), bands above 2.7 kHz at 0.6 and below 370 Hz at 1.2 (weak hats and rides, bass notes):
  h-electro 1.00, tuning mean 0.950; left: legato 0.96 (soft mid-register piano notes) and 6
  onsets in the full-scale noise render (1 allowed).

The alignment tried for the hybrid does not hold: HFC's reported times (threshold 0.058) run
4-11 ms *later* than flux-max's on the renders and the tuning files (mean matched error, as
``onset_scores`` of ``benchmarks/onsets.py``), 24 ms later on punk, the file whose hits the
hybrid drops; and an HFC confirmation within a window w waits for HFC's own 29 ms look-ahead, so
the hybrid's latency would be about 29 ms + w, beyond the 30 ms the app allows.

    python benchmarks/onset_flux_search.py [--cache DIR] [--no-librosa]   # about 1 min on one core
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
from pathlib import Path

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view as swv

for _p in (Path(__file__).resolve().parent, Path(__file__).resolve().parents[1]):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

import musicset  # noqa: E402
import onsets as onsets_bench  # noqa: E402
import realset  # noqa: E402

from onset_hfc_v1 import detect_onsets_hfc as detect_onsets  # noqa: E402  (the HFC baseline)

from app.onsets import _mel_bank  # noqa: E402


def mel_fb(sr, n_fft):
    """The app's mel bands (64, 30 Hz - 16 kHz), which this search chose."""
    return _mel_bank(sr, n_fft, 64, 30.0, 16000.0)


def flux(x, sr, *, floor_db=-70.0, W=1, hold_db=None, wexp=0.0, rel_db=None, rel_decay_db_s=3.0, bands=None):
    """(onset function per frame, frame end times in s, hop, frame) of a causal log-mel flux.

    ``rel_db``: band levels are also floored at ``rel_db`` below the stream's loudest band so far,
    held with a decay of ``rel_decay_db_s`` dB/s (causal; an absolute floor high enough for 8-bit
    noise silences a soft legato piano); ``bands``: (lo, hi) mel bands summed (None: all)."""
    hop = 2 ** max(4, int(np.floor(np.log2(0.006 * sr))))
    n = 4 * hop
    xx = np.concatenate([np.zeros(n), np.asarray(x, np.float32).astype(np.float64), np.zeros(n)])
    fr = swv(xx, n)[::hop]
    w = np.hanning(n + 1)[:-1]
    p = np.abs(np.fft.rfft(fr * w, axis=1)) ** 2 / (w.sum() / 2) ** 2
    lg = 10 * np.log10(np.maximum(p @ mel_fb(sr, n).T, 10 ** (floor_db / 10)))
    if rel_db is not None:
        top, peak, d = lg.max(axis=1), floor_db, rel_decay_db_s * hop / sr
        for k in range(top.size):
            peak = max(top[k], peak - d)
            lg[k] = np.maximum(lg[k], peak - rel_db)
    ref = swv(np.pad(lg, ((0, 0), (1, 1)), mode="edge"), 3, axis=1).max(axis=2)  # 3-band maximum
    if hold_db is not None:
        prev = np.empty_like(ref)
        h = ref[0].copy()
        for k in range(ref.shape[0]):
            prev[k] = h
            h = np.maximum(ref[k], h - hold_db)
    else:
        rp = np.concatenate([np.full((W, ref.shape[1]), ref.min()), ref])
        prev = swv(rp, W, axis=0).max(axis=2)[:ref.shape[0]]  # frames k-W .. k-1
    wts = np.arange(1, lg.shape[1] + 1, dtype=float) ** wexp
    if bands is not None:
        wts[:bands[0]] = 0
        wts[bands[1]:] = 0
    o = (np.maximum(lg - prev, 0) * wts).sum(axis=1) / wts.sum()
    return o, np.arange(o.size) * hop / sr, hop, n


def pick(o, t_end, hop, sr, *, delta, ratio=0.0, post=2, offset_s=0.01, pre_max_s=0.03, pre_avg_s=0.1, wait_s=0.03):
    """Peaks of ``o`` that are the maximum of the last 30 ms and the next ``post`` frames and exceed
    (1 + ratio) x their mean over the last 100 ms and the next frames, plus delta."""
    hs = hop / sr
    pm, pa, wt = max(1, round(pre_max_s / hs)), max(1, round(pre_avg_s / hs)), round(wait_s / hs)
    op = np.concatenate([np.zeros(pa), o, np.zeros(post)])
    mx = swv(op, pm + post + 1)[pa - pm:pa - pm + o.size].max(axis=1)
    c = np.concatenate([[0.0], np.cumsum(op)])
    mean = (c[pa + post + 1:] - c[:-(pa + post + 1)])[:o.size] / (pa + post + 1)
    out, last = [], -10 ** 9
    for k in np.flatnonzero((o > 0) & (o >= mx) & (o >= mean * (1 + ratio) + delta)):
        if k - last >= wt:
            last = k
            out.append(t_end[k] - offset_s)
    return np.asarray(out)


def _flux_onsets(x, sr, okw, pkw):
    o, t, hop, n = flux(x, sr, **okw)
    f = pick(o, t, hop, sr, **pkw)
    return np.maximum(f[f < x.size / sr - n / sr], 0)


HOLD = ({"floor_db": -80.0, "hold_db": 0.4, "wexp": 1.0}, {"delta": 0.4, "ratio": 0.5})
MAX = ({"floor_db": -70.0, "W": 6}, {"delta": 0.4})


#: flux-max with the running relative floor: the 8-bit noise no longer counts.
MAX_REL = ({"floor_db": -70.0, "W": 6, "rel_db": 50.0}, {"delta": 0.4})
#: Three flux-max onset functions (relative floor) merged: all bands at a high delta (the strong
#: onsets), bands 32-63 (above about 2.7 kHz: hats, rides) and bands 0-7 (below about 370 Hz: bass,
#: kick) at low deltas.  A mid-band burst inside a held electro kick (h-electro) reaches neither.
SPLIT = ((MAX_REL[0], {"delta": 3.0}), (dict(MAX_REL[0], bands=(32, 64)), {"delta": 0.6}),
         (dict(MAX_REL[0], bands=(0, 8)), {"delta": 1.2}))


def merge(*onsets, gap=0.03):
    out = []
    for v in sorted(np.concatenate([np.asarray(o, float) for o in onsets])):
        if not out or v >= out[-1] + gap:
            out.append(v)
    return np.asarray(out)


def flux_max_rel(x, sr):
    return _flux_onsets(x, sr, *MAX_REL)


def flux_split(x, sr):
    return merge(*(_flux_onsets(x, sr, *c) for c in SPLIT))


def flux_hold(x, sr):
    return _flux_onsets(x, sr, *HOLD)


def flux_max(x, sr):
    return _flux_onsets(x, sr, *MAX)


def hybrid(x, sr, tol=0.02, min_interval=0.05):
    h = detect_onsets(x, sr, threshold=0.058)
    conf = [v for v in flux_max(x, sr) if h.size and np.min(abs(h - v)) <= tol]
    out = []
    for s in sorted(list(flux_hold(x, sr)) + conf):
        if not out or s >= out[-1] + min_interval:
            out.append(s)
    return np.asarray(out)


def main():
    import mir_eval
    import soundfile

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default=str(Path(tempfile.gettempdir()) / "corob-musicset"))
    ap.add_argument("--no-librosa", action="store_true")
    args = ap.parse_args()
    files = []
    for p in musicset.build(Path(args.cache)):
        x, sr = soundfile.read(str(Path(args.cache) / p.wav), dtype="float64", always_2d=True)
        files.append((p.name, "render" if p.clear else "render (unclear)", x.mean(axis=1), sr,
                      np.asarray(p.onsets_s) if p.onsets_s else None))
        if p.name == "drums":  # as tests/test_app_music.py's odd formats write it
            buf = io.BytesIO()
            soundfile.write(buf, x, int(sr), subtype="PCM_U8", format="WAV")
            buf.seek(0)
            y, _ = soundfile.read(buf, dtype="float64", always_2d=True)
            files.append(("drums 8-bit", "render", y.mean(axis=1), sr, np.asarray(p.onsets_s)))
    steady_sr, steady = onsets_bench.steady_signals()
    for rec in realset.load("tune"):
        x, sr = realset.read(rec)
        files.append((rec.name, "tune", x, sr, rec.onsets_s))
    files += [(name, "steady", x, steady_sr, None) for name, x in steady.items()]
    dets = {"HFC 0.5 (main)": lambda x, sr: detect_onsets(x, sr, threshold=0.5),
            "HFC 0.058 (previous round)": lambda x, sr: detect_onsets(x, sr, threshold=0.058),
            "flux-max": flux_max, "flux-hold": flux_hold, "hybrid": hybrid, "flux-max-rel": flux_max_rel,
            "flux-split": flux_split}
    if not args.no_librosa:
        dets["librosa defaults"] = onsets_bench._librosa_onsets
    print("| file | set | " + " | ".join(dets) + " |\n|---|---|" + "---|" * len(dets))
    tune = {k: [] for k in dets}
    for name, group, x, sr, ref in files:
        cells = []
        for k, f in dets.items():
            est = np.asarray(f(x, sr))
            if ref is None:
                cells.append(f"{est.size} onsets")
                continue
            fm = mir_eval.onset.f_measure(ref, est, window=0.05)[0] if est.size else 0.0
            cells.append(f"{fm:.2f}")
            if group == "tune":
                tune[k].append(fm)
        print(f"| {name} | {group} | " + " | ".join(cells) + " |", flush=True)
    print("\nmean F on the tuning recordings: " + ", ".join(f"{k} {np.mean(v):.3f}" for k, v in tune.items()))


if __name__ == "__main__":
    main()
