"""The ``corob`` command line.  Each subcommand is a thin shell over the library.

Bad input (a broken genome file, an unknown body, ...) is one line on stderr and exit
status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys

from corob.genome import GenomeError

__all__ = ["main"]


class UsageError(Exception):
    """A user error the CLI reports in one line with exit status 2."""


def _cmd_cpg_props(args) -> int:
    from corob.disembodied import cpg_properties
    from corob.genome import read_genome_file

    f = read_genome_file(args.path)
    cpgs = [r for r in f.records if r.kind == "cpg"]
    if not cpgs:
        raise UsageError(f"{args.path}: no CPG genomes (32 alleles) in this file; it holds filter genomes")
    props = cpg_properties([r.alleles for r in cpgs], i_dc=args.i_dc, seed=args.seed, burn_in=args.burn_in,
                           steps=args.steps, max_lag=args.max_lag)
    for p in props:
        if args.json:
            print(json.dumps(p.as_dict()))
        else:
            print(f"{p.genome}  period_s={p.period_s:.4f}  period_steps={p.period_steps}  "
                  f"corrmax={p.corrmax:.3f}  corrind={p.corrind}  gait={p.gait}")
    return 0


def _cmd_champions(args) -> int:
    from corob import analysis, paperdata, units
    from corob.disembodied import cpg_properties

    champs = paperdata.champions(args.body)
    props = cpg_properties([c.genome for c in champs], i_dc=args.i_dc, seed=args.seed)
    rows = []
    for c, p in zip(champs, props):
        ref = units.steps_to_s(analysis.reference_period_steps(p.period_steps))
        rows.append({"name": c.name, "body": c.body, "paper_T0_s": round(c.base_period_s, 5),
                     "period_s": round(p.period_s, 5), "period_steps": p.period_steps,
                     "reference_convention_s": round(ref, 5), "corrmax": round(p.corrmax, 3),
                     "gait": p.gait, "genome": p.genome})
    if args.json:
        for r in rows:
            print(json.dumps(r))
        return 0
    print(f"The paper's {len(rows)} champion CPGs, disembodied at I_DC={args.i_dc} (seed {args.seed}).")
    print("period: corob's true autocorrelation lag; paper T0: the brain file's header, which is one")
    print("CPG step (8.3 ms) short by the reference's off-by-one (MODEL 10, item 3).\n")
    print(f"{'name':6} {'body':6} {'period_s':>9} {'paper T0':>9} {'match':>6} {'corrmax':>8}  gait")
    n_match = 0
    for r in rows:
        match = abs(r["reference_convention_s"] - r["paper_T0_s"]) < 1e-6
        n_match += match
        print(f"{r['name']:6} {r['body']:6} {r['period_s']:9.4f} {r['paper_T0_s']:9.4f} {'yes' if match else 'no':>6} "
              f"{r['corrmax']:8.3f}  {r['gait']}")
    gaits = {g: sum(r["gait"] == g for r in rows) for g in analysis.GAITS}
    print(f"\n{n_match} of {len(rows)} periods equal the paper's T0 plus one step; gaits: "
          + ", ".join(f"{k} {v}" for k, v in gaits.items()))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="corob", description="A quadruped robot that falls into step with a rhythm.")
    sub = p.add_subparsers(dest="command", required=True)

    q = sub.add_parser("cpg-props", help="disembodied period, correlation and gait of every CPG genome in a file")
    q.add_argument("path", help="a genome file (the paper's formats, or corob's JSON)")
    q.add_argument("--i-dc", type=float, default=0.5, help="brain-stem drive I_DC")
    q.add_argument("--seed", type=int, default=111, help="seed of the initial state")
    q.add_argument("--burn-in", type=int, default=1000, help="steps before recording")
    q.add_argument("--steps", type=int, default=3600, help="steps recorded and analysed")
    q.add_argument("--max-lag", type=int, default=None, help="largest lag searched, in steps (inclusive)")
    q.add_argument("--json", action="store_true", help="one JSON object a line")
    q.set_defaults(func=_cmd_cpg_props)

    c = sub.add_parser("champions", help="the paper's 38 champion CPGs: periods and gaits")
    c.add_argument("--body", choices=("normal", "short"), default=None)
    c.add_argument("--i-dc", type=float, default=0.5)
    c.add_argument("--seed", type=int, default=111)
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=_cmd_champions)

    d = sub.add_parser("demo", help="the embedded default job: the paper's champions, analysed")
    d.set_defaults(func=_cmd_champions, body=None, i_dc=0.5, seed=111, json=False)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (GenomeError, UsageError, ValueError, FileNotFoundError) as e:
        print(f"corob {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"corob {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into head and the like
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
