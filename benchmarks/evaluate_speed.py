"""Throughput of the full CPG evaluation against bare MuJoCo, one core and all cores.

    .venv/bin/python benchmarks/evaluate_speed.py [--repeats 5]

Prints, for paper champions on their own body:

* the simulated seconds per wall second of one full CPG evaluation (8.3 s burn-in of the
  CPG alone + 30 s of body; counted as 38.3 s, and as the 30 s of physics alone);
* a bare ``mj_step`` loop on the same model with constant controls (the standing robot), in
  the same process; the ratio eval / bare (target >= 0.85), with the share of the
  evaluation's wall time spent outside ``mj_step`` (the controller's own overhead: a walking
  robot's contacts make each ``mj_step`` dearer than a standing one's, which the strict ratio
  also charges to the controller);
* evaluations per second with all cores (worker processes).

Targets (issue 3): ratio >= 0.85, >= 200 simulated s per wall s per core.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time

import mujoco
import numpy as np

import corob.sim.evaluate as ev
import corob.sim.body as body_mod
from corob.model.cpg import BURN_IN_STEPS
from corob.paper import data as paperdata
from corob.sim.body import Body, standing_pose

SIM_S = 30.0 + BURN_IN_STEPS * 0.1 / 12


_CACHE: dict = {}  # per worker: champions and compiled bodies, built once


def _one(name):
    if not _CACHE:
        _CACHE["champs"] = {x.name: x for x in paperdata.champions()}
    c = _CACHE["champs"][name]
    body = _CACHE.setdefault(c.body, Body(c.body))
    ev.evaluate_cpg_once(c.genome, body, 111)
    return name


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--names", nargs="+", default=["N5-4", "N1-1", "S3-4", "S5-2"])
    args = ap.parse_args()
    champs = {c.name: c for c in paperdata.champions()}
    real_step = mujoco.mj_step
    print(f"corob CPG evaluation throughput (one core; {SIM_S:.1f} s simulated per evaluation)")
    print(f"{'CPG':6} {'eval sim-s/s':>12} {'physics-only':>12} {'bare sim-s/s':>12} {'ratio':>6} "
          f"{'outside mj_step':>15}")
    ratios, rates = [], []
    for name in args.names:
        c = champs[name]
        body = Body(c.body)
        ev.evaluate_cpg_once(c.genome, body, 111)  # compile, warm
        walls, inside = [], []
        for _ in range(args.repeats):
            acc = [0.0]

            def timed(m, d, nstep=1, _acc=acc):
                t = time.perf_counter()
                real_step(m, d, nstep=nstep)
                _acc[0] += time.perf_counter() - t

            t0 = time.perf_counter()
            ev.evaluate_cpg_once(c.genome, body, 111)
            walls.append(time.perf_counter() - t0)
            body_mod.mujoco.mj_step = timed  # the one module object MuJoCo is: patched wherever called
            t0 = time.perf_counter()
            ev.evaluate_cpg_once(c.genome, body, 111)
            total = time.perf_counter() - t0
            body_mod.mujoco.mj_step = real_step
            inside.append(acc[0] / total)
        wall = float(np.median(walls))
        body.reset(*standing_pose(c.genome.body))
        bare_walls = []
        for _ in range(args.repeats):
            body.reset(*standing_pose(c.genome.body))
            t0 = time.perf_counter()
            real_step(body.model, body.data, nstep=int(round(30.0 / body.timestep_s)))
            bare_walls.append(time.perf_counter() - t0)
        bare = 30.0 / float(np.median(bare_walls))
        rate = SIM_S / wall
        ratio = rate / bare
        ratios.append(ratio)
        rates.append(rate)
        print(f"{name:6} {rate:12.0f} {30.0 / wall:12.0f} {bare:12.0f} {ratio:6.2f} "
              f"{1 - float(np.median(inside)):14.1%}")
    print(f"median: {np.median(rates):.0f} simulated s per wall s per core, ratio {np.median(ratios):.2f} "
          "(targets >= 200, >= 0.85)")
    n = os.cpu_count() or 1
    names = [args.names[i % len(args.names)] for i in range(8 * n)]
    with mp.get_context("spawn").Pool(n) as pool:
        pool.map(_one, names[:n])  # warm every worker
        t0 = time.perf_counter()
        pool.map(_one, names)
        wall = time.perf_counter() - t0
    print(f"all {n} cores: {len(names) / wall:.1f} evaluations/s = {len(names) * SIM_S / wall:.0f} simulated s per "
          f"wall s")


if __name__ == "__main__":
    from corob import fingerprint

    print(fingerprint.line(), flush=True)  # first, so that a copied output keeps where it was measured
    main()
