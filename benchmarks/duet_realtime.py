"""The duet's real-time budget: compute per 0.1 s frame for N robots that hear each other.

    .venv/bin/python benchmarks/duet_realtime.py [--seconds 10] [--max-robots 8] [--rrd]

For N = 2 .. --max-robots, a wall-clock paced :class:`app.duet.DuetSession` (as the window runs
it, without the window: every physics step's qpos recorded and mapped into the display scene,
the live scores on their worker thread), the presets m1 and m2 in turn, coupled all-to-all:

* **compute**: a decision's robots, heard impulses, footstep sounds and score hand-off (the
  session's ``compute_times``), median and 99th percentile, against a 5 ms target for two robots;
* **frame**: compute plus the sinks' share (the scene's qpos for the window's playback, and with
  ``--rrd`` the Rerun logging), the time the decision holds the loop;
* **CPU**: the loop thread's own CPU time per decision (``time.thread_time``, sinks included): what
  the frame costs without the time other processes took the core away, which on a loaded machine
  is most of the wall-clock 99th percentile.

Real time means the frame's 99th percentile fits the window's margin (``app.loop.DISPLAY_MARGIN_S``,
30 ms): the window and the speaker trail the session clock by one decision plus that margin, so a
frame slower than it shows late.  The largest N up to which every N meets it is reported.  The
machine's load is printed too: the numbers are only as good as the cores were free (on the 2-core
development machine, with two evolutions running, the load was 9-11 and the 99th percentiles are
the scheduler's more than corob's).

Measured there (load 8.2, 10 s per N, no Rerun): two robots compute median 1.80 ms, p99 10.8 ms
wall-clock but 3.97 ms of the loop's own CPU (sinks included); real time up to N = 7 (frame p99
29 ms), N = 8 not (33 ms); another run at load 10.6 held up to N = 2 only by the consecutive rule
(N = 3 had one 48 ms outlier, N = 4-6 passed).  Rerun logging adds about 8-12 ms a frame for two
robots (27 body poses and 3 per-step series each decision).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from corob import presets
from corob.sim import duet

from app.duet import DuetSession
from app.loop import DISPLAY_MARGIN_S


class _SceneSink:
    """What the window costs the session's loop: the scene's qpos for every physics step."""

    def __init__(self):
        self.frames = 0

    def frame(self, rec, scores, body):
        self.frames += 1

    def event(self, text, level="INFO"):
        pass


def measure(n: int, seconds: float, rrd: bool) -> dict:
    pa, pb = presets.load("cpg-normal-seeded-m1"), presets.load("cpg-normal-seeded-m2")
    chosen = [pa if i % 2 == 0 else pb for i in range(n)]
    robots, _ = duet.ensemble_robots(chosen)
    ens = duet.Ensemble(robots, duet.Coupling(), record_steps=True)
    scene = duet.Scene([r.body for r in robots])
    sinks = [_SceneSink()]
    tmp = None
    if rrd:
        from app.rerun_log import DuetLogger

        tmp = tempfile.TemporaryDirectory()
        sinks.append(DuetLogger(scene, [p.name for p in chosen], rrd=os.path.join(tmp.name, "bench.rrd")))
    frame_s = []

    cpu_s = []

    class Timed(DuetSession):
        def _decision(self, t_frame, behind):
            c = time.thread_time()
            super()._decision(t_frame, behind)
            cpu_s.append(time.thread_time() - c)

        def sinks_frame(self, fr, used, t_frame, compute, behind):
            t = time.perf_counter()
            super().sinks_frame(fr, used, t_frame, compute, behind)
            frame_s.append(compute + time.perf_counter() - t)

    s = Timed(ens, scene, None, seeds=[111 + 7 * i for i in range(n)], sinks=sinks, realtime=True,
              duration_s=seconds)
    s.run()
    if rrd:
        sinks[1].close()
        tmp.cleanup()
    ct = np.array(s.compute_times[10:]) * 1000  # the first frames compile and warm caches
    ft = np.array(frame_s[10:]) * 1000
    cpu = np.array(cpu_s[10:]) * 1000
    return {"n": n, "compute_median_ms": float(np.median(ct)), "compute_p99_ms": float(np.percentile(ct, 99)),
            "cpu_p99_ms": float(np.percentile(cpu, 99)),
            "frame_median_ms": float(np.median(ft)), "frame_p99_ms": float(np.percentile(ft, 99)),
            "frames": len(s.compute_times)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--max-robots", type=int, default=8)
    ap.add_argument("--rrd", action="store_true", help="log to Rerun too (an .rrd in a temporary folder)")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; {args.seconds:g} s per N, paced to the "
          f"wall clock; Rerun {'on' if args.rrd else 'off'}")
    print(f"{'N':>3} {'compute median':>15} {'compute p99':>12} {'frame median':>13} {'frame p99':>10} "
          f"{'CPU p99':>9}  real time")
    largest = None
    failed = False
    for n in range(2, args.max_robots + 1):
        r = measure(n, args.seconds, args.rrd)
        ok = r["frame_p99_ms"] < 1000 * DISPLAY_MARGIN_S
        failed = failed or not ok
        if ok and not failed:  # the largest N up to which every N kept real time
            largest = n
        print(f"{n:>3} {r['compute_median_ms']:>12.2f} ms {r['compute_p99_ms']:>9.2f} ms {r['frame_median_ms']:>10.2f} ms "
              f"{r['frame_p99_ms']:>7.2f} ms {r['cpu_p99_ms']:>6.2f} ms  {'yes' if ok else 'no'}", flush=True)
        if n == 2:
            print(f"    two robots: compute p99 {r['compute_p99_ms']:.2f} ms against the 5 ms target: "
                  f"{'met' if r['compute_p99_ms'] < 5 else 'NOT met'}", flush=True)
    print(f"largest N in real time (frame p99 < {1000 * DISPLAY_MARGIN_S:.0f} ms): {largest}")


if __name__ == "__main__":
    from corob import fingerprint

    print(fingerprint.line(), flush=True)  # first, so that a copied output keeps where it was measured
    main()
