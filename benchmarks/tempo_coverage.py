"""Tempo coverage: the share of tempos a preset falls into step with, and how fast (corob.sim.tempo).

    .venv/bin/python benchmarks/tempo_coverage.py [--presets A,B,...] [--repeats 3] [--compare] [--json]

Without ``--presets``: the default preset and, per body, the preset with the best recorded
coverage (both ranges, then mean Q; the recorded figures come from ``corob tempo-map`` as the
presets were built).  Each is measured afresh on both ranges (19 log-spaced ratios 0.5-2.0 x
T0, and 60-200 BPM in steps of 10), played as its preset says.  ``--compare`` also measures
each with its filter alone and with the adaptive time scale on, side by side.  ``--random N
--draw-seed S`` measures N tempos per range drawn at random (log-uniform 0.5-2.0 x T0,
uniform 60-200 BPM, seeded) instead of the grids: a champion tuned to a grid shows it.  Prints per
preset the coverage of both ranges and the median beats to lock (issue 16's targets: the
default >= 95 % on both with a median lock <= 4 beats, one preset per body >= 90 %).

``--after`` measures instead what each adaptive preset does once the beats stop (Figure 6's
"after" segment, :func:`corob.sim.tempo.after_the_beats`, beats from 8 to 16 s at 0.8 and
1.25 x T0): with its filter alone, whether the gait returns to within 10 % of T0 within 4 s;
with the adaptive time scale, whether it stays within 5 % of the beat-locked period for the 4 s
after the last beat, and for 4 s from 1 s after it (the adapter can tell that the beats have
stopped only 2.5 beats after the last: until then it still corrects for the filter's pull).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from corob import presets, units
from corob.model.adaptive import AdaptiveTimeScale
from corob.sim import tempo


def _rank(p) -> tuple:
    t = p.tempo or {}
    cov = t.get("coverage") or {}
    return (min(cov.get("ratio") or 0.0, cov.get("bpm") or 0.0), t.get("mean_Q") or 0.0)


def default_names() -> list[str]:
    rows = [presets.load(n) for n in presets.available()]
    names = [presets.default_name()]
    for body in ("normal", "short"):
        mine = [p for p in rows if p.body == body and p.filter is not None]
        if mine:
            best = max(mine, key=_rank)
            if best.name not in names:
                names.append(best.name)
    return names


def random_tempos(t0_s: float, n: int, seed: int) -> tuple:
    """``n`` ratios log-uniform in 0.5-2.0 x T0 and ``n`` tempos uniform in 60-200 BPM, from ``default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    ratios = np.exp(rng.uniform(np.log(0.5), np.log(2.0), n))
    bpms = rng.uniform(60.0, 200.0, n)
    return (tuple(tempo.Tempo("ratio", float(r), units.period_steps(float(r) * t0_s)) for r in np.sort(ratios))
            + tuple(tempo.Tempo("bpm", float(b), units.period_steps(60.0 / float(b))) for b in np.sort(bpms)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presets", default=None, help="comma-separated preset names (default: see above)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--compare", action="store_true", help="also the filter alone and the adaptive time scale on")
    ap.add_argument("--random", type=int, default=0, metavar="N", help="N random tempos per range instead of the grids")
    ap.add_argument("--draw-seed", type=int, default=2026, help="seed of the random tempos")
    ap.add_argument("--after", action="store_true", help="after the beats stop: return to T0, or keep the tempo")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.after:
        return after(args.presets.split(",") if args.presets else
                     [n for n in presets.available() if presets.load(n).adaptive is not None])
    names = args.presets.split(",") if args.presets else default_names()
    modes = [("as played", "preset")]
    if args.compare:
        modes = [("filter alone", None), ("adaptive", "on")]
    rows = []
    for name in names:
        p = presets.load(name)
        for label, mode in modes:
            ad = (p.adaptive or AdaptiveTimeScale(base_period_s=p.t0_s)) if mode == "on" else mode
            t = time.perf_counter()
            tempos = random_tempos(p.t0_s, args.random, args.draw_seed) if args.random else None
            tm = tempo.preset_tempo_map(p, tempos=tempos, repeats=args.repeats, adaptive=ad)
            rows.append({"preset": name, "body": p.body, "mode": label if mode != "preset" else
                         ("adaptive" if p.adaptive else "filter alone"),
                         "coverage_ratio": tm.coverage("ratio"), "coverage_bpm": tm.coverage("bpm"),
                         "median_lock_beats": tm.median_lock_beats(), "mean_Q": tm.mean_q(),
                         "wall_s": time.perf_counter() - t})
    if args.json:
        for r in rows:
            print(json.dumps(r))
        return 0
    print(f"{'preset':30} {'body':6} {'mode':13} {'0.5-2.0 x T0':>12} {'60-200 BPM':>10} {'median lock':>11} "
          f"{'mean Q':>6} {'wall s':>6}")
    for r in rows:
        mlb = "-" if r["median_lock_beats"] is None else f"{r['median_lock_beats']:.1f} beats"
        print(f"{r['preset']:30} {r['body']:6} {r['mode']:13} {r['coverage_ratio']:12.0%} {r['coverage_bpm']:10.0%} "
              f"{mlb:>11} {r['mean_Q']:6.3f} {r['wall_s']:6.0f}")
    return 0


def after(names, ratios=(0.8, 1.25)) -> int:
    print(f"{'preset':30} {'ratio':>5} {'filter alone: back to T0':>24} {'adaptive: keeps the tempo':>25} "
          f"{'from 1 s on':>11}")
    back = kept = later = n = 0
    for name in names:
        p = presets.load(name)
        for ratio in ratios:
            fixed = tempo.after_the_beats(p.cpg, p.filter, p.body, t0_s=p.t0_s, ratio=ratio)
            ad = tempo.after_the_beats(p.cpg, p.filter, p.body, t0_s=p.t0_s, ratio=ratio,
                                       adaptive=p.adaptive or AdaptiveTimeScale(base_period_s=p.t0_s))
            from_1s = ad.holds_tempo(from_s=1)
            back += fixed.returns_to_own
            kept += ad.keeps_tempo
            later += from_1s
            n += 1
            print(f"{name:30} {ratio:5.2f} {'yes' if fixed.returns_to_own else 'no':>24} "
                  f"{'yes' if ad.keeps_tempo else 'no':>25} {'yes' if from_1s else 'no':>11}")
    print(f"filter alone back to within 10 % of T0 within 4 s: {back} of {n}; adaptive within 5 % of the locked "
          f"period for the 4 s after the last beat: {kept} of {n}, for 4 s from 1 s after it: {later} of {n}")
    return 0


if __name__ == "__main__":
    from corob import fingerprint

    print(fingerprint.line(), flush=True)  # first, so that a copied output keeps where it was measured
    raise SystemExit(main())
