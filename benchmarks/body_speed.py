"""Simulated seconds per wall second of the bare MuJoCo body, single core.

    .venv/bin/python benchmarks/body_speed.py [--sim-s 20] [--timestep 0.005 0.0025]

Two loops per morphology and timestep:

* ``bare``: ``mj_step(model, data, nstep=N)`` with constant controls, the robot standing
  in its nominal pose (4 foot contacts);
* ``decisions``: a 10 Hz trot-like target change (``set_targets`` then ``step_decision``)
  each 0.1 s, so Python's per-decision overhead and a moving contact set are included.

The whole controller-body loop later targets >= 200 simulated s per wall s per core, so
the bare model should stay well above that (>= 400).  Shared machines are noisy: the best
of several runs is reported, with the median beside it.
"""

from __future__ import annotations

import argparse
import math
import time

import mujoco
import numpy as np

from corob import units
from corob.sim import body as B


def _timings(fn, repeats: int) -> np.ndarray:
    """Wall seconds of each of ``repeats`` runs of ``fn``."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return np.array(out)


def bench(name: str, timestep_s: float, sim_s: float, repeats: int) -> None:
    body = B.Body(name, timestep_s=timestep_s)
    m, d = body.model, body.data
    nsteps = int(round(sim_s / timestep_s))

    body.reset()
    body.step(body.substeps * 5)  # settle onto the floor
    bare = sim_s / _timings(lambda: mujoco.mj_step(m, d, nstep=nsteps), repeats)
    ncon, nefc = d.ncon, d.nefc
    assert body.instability() is None

    hip, leg, knee = B.nominal_pose(body.morphology)
    trot = np.array([1.0, -1.0, -1.0, 1.0])  # LH+RF against RH+LF
    ndec = int(round(sim_s / units.DECISION_S))

    def decisions():
        body.reset()
        for k in range(ndec):
            s = 0.25 * math.sin(2 * math.pi * k * units.DECISION_S / 0.4)
            body.set_targets(hip, leg + s * trot, knee - s * trot)
            body.step_decision()

    moving = sim_s / _timings(decisions, repeats)
    print(f"{name:7s} dt {timestep_s * 1e3:5.2f} ms  substeps {body.substeps:3d}  nq {m.nq} nv {m.nv} nu {m.nu} "
          f"ngeom {m.ngeom}  standing ncon {ncon} nefc {nefc}  |  bare {bare.max():5.0f} x "
          f"(median {np.median(bare):4.0f}; {timestep_s / bare.max() * 1e6:5.2f} us/step)  "
          f"decisions {moving.max():5.0f} x (median {np.median(moving):4.0f})  [{body.instability() or 'stable'}]")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sim-s", type=float, default=10.0, help="simulated seconds per measurement")
    p.add_argument("--repeats", type=int, default=7, help="best of this many measurements")
    p.add_argument("--timestep", type=float, nargs="+", default=[B.Morphology().timestep_s],
                   help="physics timesteps to measure, s (must divide 0.1 s)")
    p.add_argument("--morphology", nargs="+", default=list(B.MORPHOLOGIES))
    args = p.parse_args(argv)
    print(f"mujoco {mujoco.__version__}; simulated s per wall s, best of {args.repeats}, {args.sim_s:g} s each")
    for dt in args.timestep:
        for name in args.morphology:
            bench(name, dt, args.sim_s, args.repeats)


if __name__ == "__main__":
    from corob import fingerprint

    print(fingerprint.line(), flush=True)  # first, so that a copied output keeps where it was measured
    main()
