"""A benchmark run against an earlier revision of corob, interleaved, so "no slower" is a ratio.

    .venv/bin/python benchmarks/against.py REV benchmarks/cpg_speed.py [--rounds 5] [-- ARGS]

REV (a commit, tag or branch) is exported with ``git archive`` to a temporary folder; each round
runs the benchmark once from that tree and once from this one, in fresh processes, alternating
which goes first, so that a machine that gets busier or quieter charges both alike. Every line
of the benchmark's output that carries a figure is matched between the two by its words; for
each, the median figure of each side and the median of the per-round ratios (this / REV) with
their range are printed. A ratio above 1 means a bigger figure now: faster, for rates.

Each side imports its own ``corob``: the tree's root goes first on ``sys.path`` and the editable
install's import hook (if any) is taken out, so REV's code is what runs for REV.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import numpy as np

from corob import fingerprint

ROOT = Path(__file__).resolve().parent.parent
NUMBER = re.compile(r"(?<![A-Za-z_])[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")

#: Run a benchmark script with one tree's corob: that tree first on sys.path, no editable hook.
PRELUDE = """
import runpy, sys
tree, script, *args = sys.argv[1:]
sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in type(f).__module__ + repr(f)]
sys.path[:] = [tree] + [p for p in sys.path if p and not p.rstrip("/").endswith(tuple({roots!r}))]
sys.argv = [script, *args]
runpy.run_path(script, run_name="__main__")
"""


def export(rev: str, into: Path) -> Path:
    """REV's code (corob/, app/, benchmarks/) under ``into``, with this tree's presets; a clear error when
    REV is not a revision."""
    try:
        sha = subprocess.run(["git", "rev-parse", "--verify", f"{rev}^{{commit}}"], cwd=ROOT, check=True,
                             capture_output=True, text=True).stdout.strip()
    except subprocess.CalledProcessError:
        raise SystemExit(f"against: {rev!r} is not a revision of this repository (a commit, tag or branch)")
    archive = into / "rev.tar"
    subprocess.run(["git", "archive", "-o", str(archive), sha, "corob", "benchmarks", "app"], cwd=ROOT, check=True)
    tree = into / sha[:10]
    with tarfile.open(archive) as t:
        t.extractall(tree, filter="fully_trusted")
    # The data links (corob/data/presets -> ../../presets) point outside what was exported: reuse ours.
    presets = tree / "corob" / "data" / "presets"
    if presets.is_symlink() or not presets.exists():
        presets.unlink(missing_ok=True)
        presets.symlink_to(ROOT / "presets")
    return tree


def run_once(tree: Path, script: str, args: list[str]) -> str:
    roots = [str(ROOT), str(tree)]
    out = subprocess.run([sys.executable, "-c", PRELUDE.format(roots=roots), str(tree), str(tree / script), *args],
                         cwd=tree, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"against: {script} failed in {tree}:\n{out.stdout}{out.stderr}")
    return out.stdout


def figures(text: str) -> dict[str, list[float]]:
    """Each output line's words (its numbers blanked, spaces collapsed) -> its numbers."""
    out = {}
    for line in text.splitlines():
        nums = NUMBER.findall(line)
        if nums and not line.startswith(fingerprint.LINE_PREFIX):  # the machine's versions, not a figure
            out[" ".join(NUMBER.sub("#", line).split())] = [float(n) for n in nums]
    return out


def measured(runs: list[dict], key: str) -> int | None:
    """The position of a line's figure: its first number that differs between runs (a label such as
    "batch of 168" or a target "(>= 5 M)" is the same in every run)."""
    rows = [r[key] for r in runs]
    if len({len(r) for r in rows}) != 1:
        return None
    for i in range(len(rows[0])):
        if len({r[i] for r in rows}) > 1:
            return i
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="the earlier revision (commit, tag, branch)")
    ap.add_argument("script", help="the benchmark, a path inside the repository (benchmarks/cpg_speed.py)")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds (default 5)")
    ap.add_argument("--then-script", default=None, metavar="FILE",
                    help="run this file for REV instead of REV's own copy of the benchmark (where REV's copy was "
                         "broken, or predates the figures compared)")
    argv = sys.argv[1:] if argv is None else list(argv)
    args = argv[argv.index("--") + 1:] if "--" in argv else []  # after --: the benchmark's own arguments
    a = ap.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    if a.rounds < 1:
        ap.error("--rounds must be at least 1")
    with tempfile.TemporaryDirectory(prefix="corob-against-") as tmp:
        old = export(a.rev, Path(tmp))
        then_script = a.script
        if a.then_script is not None:
            then_script = str(Path(a.then_script).resolve())
            if not Path(then_script).is_file():
                raise SystemExit(f"against: --then-script {a.then_script}: no such file")
        elif not (old / a.script).is_file():
            raise SystemExit(f"against: {a.script} does not exist at {a.rev}; give --then-script")
        now, then = [], []
        for k in range(a.rounds):
            order = [(ROOT, a.script, now), (old, then_script, then)]
            for tree, script, sink in (order if k % 2 == 0 else order[::-1]):
                sink.append(figures(run_once(tree, script, args)))
            print(f"round {k + 1}/{a.rounds} done", file=sys.stderr)
    keys = [k for k in now[0] if all(k in r for r in now + then)]
    if not keys:
        print("against: no line of figures in common between the two trees' outputs", file=sys.stderr)
    print(f"{a.script}: this tree against {a.rev}, {a.rounds} interleaved rounds (ratio = this / {a.rev})")
    for key in keys:
        i = measured(now + then, key)
        if i is None:
            continue
        x = np.array([r[key][i] for r in now])
        y = np.array([r[key][i] for r in then])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = x / y
        ok = np.isfinite(ratio)
        if not ok.any():
            continue
        r = ratio[ok]
        print(f"  {key[:70]:70}  now {np.median(x):10.4g}  then {np.median(y):10.4g}  "
              f"ratio {np.median(r):6.3f} [{r.min():.3f}-{r.max():.3f}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
