"""How far another machine moves corob's figures: the size of the drift test's cross-machine tolerance.

Runs every preset's CPG evaluation (F1..F4, its recorded seed, 3 repeats) and the first run at its
first ratio (Q, H) here and in a child process whose C library takes its other code path (glibc's
plain variants of exp, sin and cos instead of the FMA ones: what an x86-64 CPU without FMA gets,
and the one machine difference left once the kernels fuse only where they say so, docs/model.md
§13). A figure is "chaotic" when a one-ulp nudge of the CPG state moves it by more than 1e-6; for
the others the largest relative difference between the two C libraries is printed: the measured
size of ``MACHINE_RTOL`` in tests/test_presets.py.

    python benchmarks/machine_spread.py [--presets N1-1,S3-4,...]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

OTHER_LIBM = {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX512F,-AVX2,-FMA,-FMA4"}


def figures(names):
    from corob import presets
    from corob.model.stimulus import stimulus_period_steps
    from corob.seeds import run_seeds
    from corob.sim.body import Body
    from corob.sim.evaluate import evaluate_cpg, sigma0, stimulated_run

    out = {}
    bodies = {}
    for n in names:
        p = presets.load(n)
        b = bodies.setdefault(p.body, Body(p.body))
        seed = p.provenance.get("seed", 111)
        row = {}
        for nudge in (0, 1):
            f = list(evaluate_cpg(p.cpg, b, seed=seed, repeats=3, nudge_ulps=nudge).fitness)
            qh = []
            if p.filter_scores:
                r = p.filter_scores["ratios"][0]
                s0 = sigma0(p.cpg, p.filter, seed=seed)
                run = stimulated_run(p.cpg, p.filter, b, stimulus_period_steps(r, p.t0_s), r, p.t0_s, s0,
                                     seed=run_seeds(seed, 0).cpg, adaptive=p.adaptive, nudge_ulps=nudge)[0]
                qh = [run.q, run.height]
            row[f"nudge{nudge}"] = f + qh
        out[n] = row
    return out


def rel(a, b):
    return abs(a - b) / max(1.0, abs(a), abs(b))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default=None, help="comma-separated (default: every preset)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    from corob import presets

    names = args.presets.split(",") if args.presets else presets.available()
    if args.child:
        print(json.dumps(figures(names)))
        return
    cmd = [sys.executable, __file__, "--child"] + (["--presets", args.presets] if args.presets else [])
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env={**os.environ, **OTHER_LIBM})
    here = figures(names)
    other = json.loads(child.communicate()[0].strip().splitlines()[-1])
    labels = ["F1", "F2", "F3", "F4", "Q", "H"]
    worst, chaotic, steady, identical = 0.0, 0, 0, 0
    print(f"{'preset':32} {'figure':6} {'nudged':>10} {'other libm':>10}")
    for n in names:
        a, nudged, b = here[n]["nudge0"], here[n]["nudge1"], other[n]["nudge0"]
        for k, lab in enumerate(labels[:len(a)]):
            sens, diff = rel(a[k], nudged[k]), rel(a[k], b[k])
            if sens > 1e-6:
                chaotic += 1
                continue
            steady += 1
            identical += diff == 0.0
            worst = max(worst, diff)
            if diff > 1e-9:
                print(f"{n:32} {lab:6} {sens:10.1e} {diff:10.1e}")
    print(f"figures: {steady} steady under a one-ulp nudge ({identical} identical across C libraries), "
          f"{chaotic} chaotic")
    print(f"largest relative difference of a steady figure across C libraries: {worst:.2e}")


if __name__ == "__main__":
    from corob import fingerprint

    print(fingerprint.line(), flush=True)  # first, so that a copied output keeps where it was measured
    main()
