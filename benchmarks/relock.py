"""How fast the default falls into step with a person's beat, and back after a tempo step.

Three figures, each beside its control (the same robot deaf: same beats, nothing heard):

* **first lock**: ``metronome:BPM:jitter0.03`` (a person's scatter) at tempos drawn in
  60-200 BPM, 3 seeds each, 16 s: beats from the first beat until ``locked_since_s``;
* **re-lock**: ``metronome:A:stepB@10`` for steps of 10-60 % up and down within 60-200 BPM,
  20 s: beats from the first beat at the new tempo until ``locked_since_s`` (0 when the lock
  held through the step); never locked counts as never;
* **jitter 5 %**: the filter evaluation (``corob evaluate --jitter 0.05``, 40 s, every 4th
  beat skipped) at drawn tempos: share with Q >= 0.9, upright, keeping its gait, and share
  locked (``beat_lock``) for the second half.

The lock is :func:`corob.measures.analysis.beat_lock` on limb 0's gait events, what
``corob play --headless --json`` reports.  ``--before REV`` runs the adaptive time scale of
git revision REV (its ``corob/model/adaptive.py``) on the same beats, for the figures before.

    python benchmarks/relock.py [--before REV] [--quick]
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import subprocess
import sys
import tempfile
import time
from dataclasses import fields
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from app.metronome import Metronome, parse_metronome  # noqa: E402
from corob import fingerprint, presets, units  # noqa: E402
from corob.measures import analysis  # noqa: E402
from corob.seeds import run_seeds  # noqa: E402
from corob.sim.body import Body  # noqa: E402
from corob.sim import tempo  # noqa: E402
from corob.sim.evaluate import evaluate_filter, natural_gait  # noqa: E402


def adaptive_of(preset, rev: str | None):
    """The preset's adaptive time scale, as this tree has it or as revision ``rev`` had it."""
    if rev is None:
        return preset.adaptive
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:corob/model/adaptive.py"], check=True,
                         capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp()) / "adaptive_before.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("adaptive_before", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    names = {f.name for f in fields(mod.AdaptiveTimeScale)}
    return mod.AdaptiveTimeScale(**{k: v for k, v in preset.adaptive.to_json().items() if k in names})


def lock_of(preset, body, adaptive, onsets, duration_s, seed, deaf=False):
    frames = int(round(duration_s / units.DECISION_S))
    return tempo.lock_run(preset.cpg, preset.filter, body, onsets, frames=frames, seed=seed, adaptive=adaptive,
                          deaf=deaf)[1]


def summary(beats) -> str:
    b = np.asarray(beats, dtype=float)
    ok = np.isfinite(b)
    if not ok.any():
        return f"never locked ({b.size} runs)"
    # Never locked counts as never: the median and percentile over all runs, inf included.
    med, p90 = np.median(b), np.quantile(b, 0.9, method="higher")
    show = lambda x: "never" if not math.isfinite(x) else f"{x:.1f}"  # noqa: E731
    return (f"median {show(med)}, 90th percentile {show(p90)}, worst {show(b.max())}; "
            f"locked at the end {ok.sum()}/{b.size}")


def first_lock(preset, body, adaptive, tempos, seeds, deaf=False):
    out = []
    for bpm in tempos:
        for s in seeds:
            on = Metronome(parse_metronome(f"metronome:{bpm:.2f}:jitter0.03"), seed=s).offline(16.0)
            lk = lock_of(preset, body, adaptive, on, 16.0, 111 + s, deaf)
            b = lk.beats_after(on[0])
            out.append(math.inf if b is None else b)
    return out


def relock(preset, body, adaptive, pairs, deaf=False):
    out = []
    for a, b in pairs:
        on = Metronome(parse_metronome(f"metronome:{a:.2f}:step{b:.2f}@10")).offline(20.0)
        lk = lock_of(preset, body, adaptive, on, 20.0, 112, deaf)
        first_new = on[on >= 10.0][0]
        k = lk.beats_after(first_new)
        out.append(math.inf if k is None else k)
    return out


def jitter_eval(preset, body, adaptive, tempos, jitter=0.05):
    ratios = tuple(60.0 / b / preset.t0_s for b in tempos)
    fr = evaluate_filter(preset.cpg, preset.filter, body, t0_s=preset.t0_s, ratios=ratios, seed=111, repeats=1,
                         jitter=jitter, adaptive=adaptive)
    _, free = natural_gait(preset.cpg, body, seed=111)
    q_ok = sum(analysis.is_upright(h) and q >= 0.9 and analysis.swing_ratio(w, free) >= analysis.MIN_SWING_RATIO
               for h, q, w in zip(fr.height, fr.q, fr.swing))
    return q_ok, len(tempos)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default=None, metavar="REV", help="also run revision REV's adaptive time scale")
    ap.add_argument("--quick", action="store_true", help="fewer tempos (a smoke run)")
    ap.add_argument("--preset", default=None)
    args = ap.parse_args(argv)
    print(fingerprint.line())
    p = presets.load(args.preset or presets.default_name())
    body = Body(p.body)
    rng = np.random.default_rng(20261219)  # tempos no grid in the repository holds
    n = 4 if args.quick else 12
    tempos = np.sort(rng.uniform(60, 200, n))
    seeds = (1, 2) if args.quick else (1, 2, 3)
    pairs = []
    for a in np.sort(rng.uniform(60, 200, 3 if args.quick else 8)):
        for size in (0.1, 0.2, 0.3, 0.45, 0.6):
            for sign in (1, -1):
                b = a * (1 + sign * size) if sign > 0 else a / (1 + size)
                if 60 <= b <= 200:
                    pairs.append((float(a), float(b)))
    jt = np.sort(rng.uniform(60, 200, 8 if args.quick else 29))
    print(f"{p.name}: T0 {p.t0_s:.3f} s; {len(tempos)} tempos x {len(seeds)} seeds, {len(pairs)} tempo steps, "
          f"{len(jt)} tempos at 5 % jitter")
    runs = [("now", p.adaptive)] + ([(f"before ({args.before})", adaptive_of(p, args.before))] if args.before else [])
    for label, ad in runs:
        t = time.perf_counter()
        print(f"[{label}]")
        print(f"  first lock, beats from the first beat (jitter 3 %): {summary(first_lock(p, body, ad, tempos, seeds))}")
        print(f"  re-lock, beats after a tempo step of 10-60 %:       {summary(relock(p, body, ad, pairs))}")
        q_ok, nt = jitter_eval(p, body, ad, jt)
        print(f"  jitter 5 %, locked by Q >= 0.9 (corob evaluate):    {q_ok}/{nt} ({q_ok / nt:.0%})")
        print(f"  ({time.perf_counter() - t:.0f} s)")
    print("[control: the same robot deaf]")
    print(f"  first lock: {summary(first_lock(p, body, None, tempos, seeds, deaf=True))}")
    print(f"  re-lock:    {summary(relock(p, body, None, pairs, deaf=True))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
