"""CPG kernel throughput: one CPG, one CPG with its filter, and a population of 168.

Prints steps per second on one core and the ratio to the plain NumPy step of
``corob.model.reference`` run in the same process (the machine is noisy; the ratio is not).
Targets (issue 2): >= 5 M steps/s for one CPG, >= 2 M with its filter, >= 20 M
network-steps/s for the batch of 168.

    python benchmarks/cpg_speed.py [--seconds 1.0]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from corob.model import reference  # noqa: E402
from corob.model.cpg import CPG, initial_cpg_state, pack_cpg, run_batch  # noqa: E402
from corob.model.genome import CPGGenome  # noqa: E402
from corob.paper.data import champions  # noqa: E402

N1_1_FILTER = [7, 2, 6, 4, 7, 9, 8, 3, 8, 5, 5, 4, 10, 2, 5, 6, 1, 3, 8, 5, 10, 3, 10, 6, 5, 5, 10, 7, 1, 9, 6, 6,
               10, 5, 4, 10, 9, 9, 5, 6, 7, 4, 10, 6, 9, 4, 8, 6, 9, 6, 9, 8, 3, 4, 1, 5, 6, 5, 10, 4, 8, 1]


def _rate(fn, units_per_call, seconds):
    fn()  # compile / warm
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        fn()
        n += 1
    return n * units_per_call / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    args = ap.parse_args()
    genome = champions("normal")[0].genome  # N1-1
    stim = np.zeros(100_000)
    stim[::32] = 1.0

    one = CPG(genome)
    st1 = one.stepper(one.initial_state(111))
    r_one = _rate(lambda: st1.step(100_000, 0.5), 100_000, args.seconds)

    filt = CPG(genome, N1_1_FILTER)
    st2 = filt.stepper(filt.initial_state(111))
    stim2 = np.ascontiguousarray(stim[:, None])
    r_filt = _rate(lambda: st2.step(100_000, 0.5, stim2), 100_000, args.seconds)

    rng = np.random.default_rng(0)
    pop = np.stack([pack_cpg(CPGGenome.from_alleles(rng.integers(1, 11, 32)).cpg) for _ in range(168)])
    u0, v0 = initial_cpg_state(111)
    u = np.broadcast_to(u0, (168, 4, 3))
    v = np.broadcast_to(v0, (168, 4, 3))
    r_batch = _rate(lambda: run_batch(pop, u, v, 2_000, 0.5), 168 * 2_000, args.seconds)

    p = genome.cpg
    r_np = _rate(lambda: reference.run(p, u0, v0, 2_000, 0.5), 2_000, args.seconds)
    fp = filt.filter.params
    fu, fv = np.zeros(6), np.zeros(6)
    r_np_f = _rate(lambda: reference.run(p, u0, v0, 2_000, 0.5, filt=fp, fu=fu, fv=fv, stimulus=stim), 2_000,
                   args.seconds)

    print("corob CPG kernel throughput (one core)")
    print(f"  one CPG            {r_one / 1e6:8.2f} M steps/s          x{r_one / r_np:9.0f} NumPy   (target >= 5 M)")
    print(f"  CPG + filter       {r_filt / 1e6:8.2f} M steps/s          x{r_filt / r_np_f:9.0f} NumPy   (target >= 2 M)")
    print(f"  batch of 168       {r_batch / 1e6:8.2f} M network-steps/s  x{r_batch / r_np:9.0f} NumPy   (target >= 20 M)")
    print(f"  NumPy reference    {r_np / 1e3:8.1f} k steps/s (plain), {r_np_f / 1e3:.1f} k steps/s (with filter)")


if __name__ == "__main__":
    from corob import fingerprint

    print(fingerprint.line(), flush=True)  # first, so that a copied output keeps where it was measured
    main()
