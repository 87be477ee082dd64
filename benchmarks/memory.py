"""Memory of long runs: peak RSS of ``corob play --headless`` over an hour and of ``cpg-props`` at its bound.

    .venv/bin/python benchmarks/memory.py [--duration 3600] [--quick]

Each command runs as its own process; its peak resident set (``ru_maxrss`` of the child) is what
the table shows, with the wall time and what the command said last.  Targets (issue 15): an
hour of ``play --headless`` stays under 500 MB (the metronome's beats are generated as the run
reads them, the recording streams to disk); ``cpg-props --steps 100000000`` is refused at once
with the bound stated, and a run at that bound (``--steps 1000000``, 168 genomes) stays within
1 GB (the genomes are measured in batches sized to the series' length).

``--quick``: a 60 s play and 200 000 steps, to check the script itself.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GENOMES = ROOT / "corob" / "data" / "paper" / "nsga_unity_t4_g200_1_final.txt"


def peak(argv, timeout_s: float) -> dict:
    """Run ``corob ARGV`` in a fresh process (via a wrapper that reports its own child's peak RSS)."""
    code = ("import resource, subprocess, sys, time;"
            "t = time.perf_counter();"
            "p = subprocess.run(sys.argv[1:], capture_output=True, text=True);"
            "dt = time.perf_counter() - t;"
            "rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss;"
            "last = (p.stderr.strip().splitlines() or [''])[-1];"
            "print(f'{p.returncode}\\t{rss}\\t{dt:.1f}\\t{last}')")
    out = subprocess.run([sys.executable, "-c", code, sys.executable, "-m", "app.cli", *map(str, argv)],
                         capture_output=True, text=True, timeout=timeout_s, cwd=ROOT)
    rc, rss_kb, wall, last = out.stdout.rstrip("\n").split("\t", 3)
    return {"rc": int(rc), "peak_mb": int(rss_kb) / 1024, "wall_s": float(wall), "said": last}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated seconds of corob play --headless")
    ap.add_argument("--steps", type=int, default=1_000_000, help="cpg-props --steps at the bound")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    if args.quick:
        args.duration, args.steps = 60.0, 200_000
    with tempfile.TemporaryDirectory() as d:
        rows = [
            (f"play --headless --duration {args.duration:g}",
             peak(["play", "--headless", "--duration", args.duration, "--rrd", Path(d) / "long.rrd"], 4 * 3600),
             500),
            ("cpg-props --steps 100000000 (refused)", peak(["cpg-props", GENOMES, "--steps", 100_000_000], 120), 1024),
            (f"cpg-props --steps {args.steps} (168 genomes)",
             peak(["cpg-props", GENOMES, "--steps", args.steps, "--json"], 4 * 3600), 1024),
        ]
        rrd_mb = (Path(d) / "long.rrd").stat().st_size / 2**20 if (Path(d) / "long.rrd").exists() else float("nan")
    print(f"{'command':48} {'exit':>4} {'peak RSS MB':>11} {'bound MB':>8} {'wall s':>7}  last line")
    ok = True
    for name, r, bound in rows:
        within = r["peak_mb"] < bound
        ok &= within
        print(f"{name:48} {r['rc']:4d} {r['peak_mb']:11.0f} {bound:8d} {r['wall_s']:7.1f}  {r['said'][:90]}")
    print(f"\nthe recording of the play run: {rrd_mb:.0f} MB on disk; "
          f"{'every run within its bound' if ok else 'A RUN EXCEEDED ITS BOUND'}")
    return 0 if ok else 1


if __name__ == "__main__":
    from corob import fingerprint

    print(fingerprint.line(), flush=True)  # first, so that a copied output keeps where it was measured
    sys.exit(main())
