"""The causal beat tracker after a tempo change: how long until it is back on the beat.

A person's tempo drifts and jumps; the live tracker (:class:`app.beats.LiveBeatTracker`, aubio's
causal ``tempo``) has to follow.  The signal is a rock pattern from a Hydrogen kit's samples
(real drum recordings: kick, snare, closed hat on eighths) with a tempo step, the truth exact
from the sequencing; without the kits (``apt install hydrogen-drumkits``) clicks stand in.
The tracker is fed one hop at a time, as from a microphone.  Per step:

* before: beat F (mir_eval, 70 ms) over the 8 beats before the change (is it locked then?);
* back on the beat: the first true beat after the change from which 4 true beats in a row
  each get one declared beat within 70 ms and no beat falls between them, as seconds and as
  beats after the change ("never": not within the file);
* F after the change, and from 4 s after it;
* the longest wait from a beat's time to its declaration (its latency; negative: predicted).

    python benchmarks/live_beats.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

for _p in (Path(__file__).resolve().parent, Path(__file__).resolve().parents[1]):  # run as a script
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

import musicset  # noqa: E402
from streaming import hop_by_hop  # noqa: E402

from app.beats import LiveBeatTracker  # noqa: E402

SR = musicset.SR
TOL = 0.07  # mir_eval's beat window


def _sounds():
    kit = musicset.DRUMKITS / "ColomboAcousticDrumkit"
    if all((kit / f).exists() for f in musicset._COLOMBO):
        return "Hydrogen ColomboAcousticDrumkit", [musicset._sample(kit / f) for f in musicset._COLOMBO]
    t = np.arange(int(0.03 * SR)) / SR
    click = lambda f: (np.sin(2 * np.pi * f * t) * np.exp(-t / 0.005), 0)  # noqa: E731
    return "clicks (no Hydrogen kit here)", [click(80.0), click(1000.0), click(6000.0)]


def tempo_step(bpm_a, bpm_b, beats_a=16, beats_b=24, lead=0.3):
    """(signal, true beats, change time): ``beats_a`` beats at ``bpm_a``, then ``beats_b`` at ``bpm_b``."""
    _, (kick, snare, hat) = _sounds()
    beats = [lead + i * 60.0 / bpm_a for i in range(beats_a)]
    change = lead + beats_a * 60.0 / bpm_a
    beats += [change + i * 60.0 / bpm_b for i in range(beats_b)]
    beats = np.asarray(beats)
    hits = []
    for i, b in enumerate(beats):
        q = 60.0 / (bpm_a if i < beats_a else bpm_b)
        hits += [(b, hat, 0.35), (b + q / 2, hat, 0.3)]
        hits.append((b, kick if i % 2 == 0 else snare, 1.0 if i % 2 == 0 else 0.9))
    end = beats[-1] + 1.0
    x = np.zeros(int(end * SR))
    for t, (s, attack), g in hits:
        i = int(round(t * SR)) - attack
        seg = s[:max(0, x.size - i)]
        x[i:i + seg.size] += g * seg
    return 0.7 * x / np.abs(x).max(), beats, change


def live(x):
    """(beats, waits) of the live tracker fed hop by hop."""
    return hop_by_hop(LiveBeatTracker(SR), x, SR)


def beat_f(ref, est):
    import mir_eval

    if len(ref) == 0 or len(est) == 0:
        return 0.0
    return float(mir_eval.beat.f_measure(np.asarray(ref), np.asarray(est), f_measure_threshold=TOL))


def back_on_beat(ref, est, change, run=4):
    """(seconds, beats) after ``change`` until the first of ``run`` true beats in a row each matched
    by exactly one estimate within TOL, with no estimate between them; None: never."""
    after = np.flatnonzero(ref >= change - 1e-9)
    for n, k in enumerate(after):
        window = ref[k:k + run]
        if window.size < run:
            return None
        lo, hi = window[0] - TOL, window[-1] + TOL
        inside = est[(est >= lo) & (est <= hi)]
        if inside.size == run and np.all(np.abs(inside - window) <= TOL):
            return float(window[0] - change), n
    return None


def main():
    name, _ = _sounds()
    print(f"## Live beat tracker after a tempo step ({name}, fed one hop at a time)\n")
    print("| step (bpm) | F 8 beats before | back on the beat after (s / beats) | F after the change | "
          "F from 4 s after | beat wait max (ms) |")
    print("|---|---|---|---|---|---|")
    for a, b in ((100, 140), (140, 100), (90, 120), (120, 90), (100, 110)):
        x, ref, change = tempo_step(a, b)
        est, waits = live(x)
        before = beat_f(ref[(ref < change) & (ref >= ref[ref < change][-8])], est[(est < change - TOL)
                                                                                   & (est >= ref[ref < change][-8] - TOL)])
        back = back_on_beat(ref, est, change)
        back_s = "never" if back is None else f"{back[0]:.2f} s / {back[1]} beats"
        f_after = beat_f(ref[ref >= change], est[est >= change - TOL])
        f4 = beat_f(ref[ref >= change + 4.0], est[est >= change + 4.0 - TOL])
        print(f"| {a} -> {b} | {before:.2f} | {back_s} | {f_after:.2f} | {f4:.2f} | {1e3 * waits.max():.1f} |",
              flush=True)


if __name__ == "__main__":
    from corob import fingerprint

    print(fingerprint.line(), flush=True)
    main()
