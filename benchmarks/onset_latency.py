"""Onset detector latency, cost and accuracy on a generated click track.

Prints, for the default ``OnsetDetector`` settings at each sample rate:
the algorithmic latency bound (``latency_s``: the longest an onset can wait before it is
declared), the waits measured when the track is fed one hop at a time (from the onset's true
sample to the last sample fed when it was declared), the processing time per hop fed one hop
at a time (the live case) and per hop offline, and the timing error statistics against the
truth (clicks and noise bursts at 100 then 150 bpm, white noise at the given SNR).

    python benchmarks/onset_latency.py [--snr-db 20] [--seconds 30]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from streaming import hop_by_hop

from app.onsets import OnsetDetector, detect_onsets


def click_track(sr, seconds, kind, snr_db, seed=0):
    rng = np.random.default_rng(seed)
    half = seconds / 2
    times = np.concatenate([np.arange(1.0, half, 0.6), np.arange(half, seconds - 1.0, 0.4)])
    n = np.arange(int(0.02 * sr))
    if kind == "click":
        ev = np.sin(2 * np.pi * 2500 * n / sr) * np.exp(-n / (0.001 * sr))
    else:
        ev = rng.standard_normal(n.size) * np.exp(-n / (0.005 * sr))
    ev *= 0.5 / np.abs(ev).max()
    idx = np.round(times * sr).astype(int)
    x = np.zeros(int(seconds * sr))
    for i in idx:
        x[i:i + ev.size] += ev
    rms = np.sqrt(np.mean(ev[:int(0.005 * sr)] ** 2))
    x += rng.standard_normal(x.size) * rms / 10 ** (snr_db / 20)
    return x, idx / sr


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--snr-db", type=float, default=20.0)
    ap.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args()
    for sr in (44100, 48000):
        det = OnsetDetector(sr)
        print(f"== {sr} Hz: hop {det.hop} ({det.hop / sr * 1e3:.2f} ms), frame {det.frame} "
              f"({det.frame / sr * 1e3:.1f} ms); latency bound {det.latency_s * 1e3:.2f} ms")
        for kind in ("click", "burst"):
            x, truth = click_track(sr, args.seconds, kind, args.snr_db, seed=sr)
            det.reset()
            t_start = time.perf_counter()
            events, waits = hop_by_hop(det, x, sr)
            live_us = (time.perf_counter() - t_start) / (x.size / det.hop) * 1e6
            declared = [(t, t + w) for t, w in zip(events, waits) if t > 0.05]  # the noise floor's own start at 0 s
            t_start = time.perf_counter()
            offline = detect_onsets(x, sr)
            offline_us = (time.perf_counter() - t_start) / (x.size / det.hop) * 1e6
            got = np.array([t for t, _ in declared])
            if got.size == 0:
                print(f"  {kind:5s} SNR {args.snr_db:g} dB, {truth.size} onsets: none found")
                continue
            d = np.abs(got[None, :] - truth[:, None])
            j = d.argmin(axis=1)
            hit = d[np.arange(truth.size), j] <= 0.010
            err = (got[j] - truth)[hit] * 1e3
            waits = np.array([w - truth[np.abs(truth - t).argmin()] for t, w in declared]) * 1e3
            misses, extras = int((~hit).sum()), got.size - len(set(j[hit].tolist()))
            print(f"  {kind:5s} SNR {args.snr_db:g} dB, {truth.size} onsets: {misses} missed, {extras} extra; "
                  f"error mean {err.mean():+.3f} ms, |error| median {np.median(np.abs(err)):.3f} "
                  f"p95 {np.percentile(np.abs(err), 95):.3f} max {np.abs(err).max():.3f} ms")
            print(f"        wait to declare: median {np.median(waits):.2f} ms, max {waits.max():.2f} ms; "
                  f"per hop {live_us:.0f} us live (hop by hop), {offline_us:.1f} us offline; "
                  f"streaming == offline: {np.array_equal(got, offline[offline > 0.05])}")


if __name__ == "__main__":
    from corob import fingerprint

    print(fingerprint.line(), flush=True)  # first, so that a copied output keeps where it was measured
    main()
