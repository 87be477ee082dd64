"""The ``corob`` command line.  Each subcommand is a thin shell over the library.

Bad input (a broken genome file, an unknown body, ...) is one line on stderr and exit
status 2, never a traceback (:class:`corob.errors.UserError`). Anything else is a bug in
corob: the command says so, writes the traceback to a log file and exits with status 1
(``--debug`` shows the traceback instead).
"""

from __future__ import annotations

import argparse
import json
import sys

from corob import checks
from corob.errors import EXIT_BUG, EXIT_USER_ERROR, UserError

__all__ = ["main", "build_parser", "dispatch", "UsageError"]


class UsageError(UserError):
    """A combination of options the command line refuses (one line, exit status 2)."""


def _cmd_cpg_props(args) -> int:
    from corob.measures.disembodied import cpg_properties
    from corob.model.genome import read_genome_file

    if args.max_lag is not None and args.max_lag >= args.steps:
        raise UsageError(f"--max-lag must be below --steps ({args.steps}), got {args.max_lag}")
    f = read_genome_file(args.path)
    alleles = [r.alleles for r in f.records if r.kind == "cpg"]
    if not alleles:
        if f.cpg_genome is None:
            raise UsageError(f"{args.path}: no CPG genomes (32 alleles) in this file; it holds filter genomes")
        # A filter-evolution file: its CPG is in the header.
        print(f"corob cpg-props: {args.path} holds filter genomes; measuring the CPG of its header",
              file=sys.stderr)
        alleles = [f.cpg_genome.alleles]
    props = cpg_properties(alleles, i_dc=args.i_dc, seed=args.seed, burn_in=args.burn_in,
                           steps=args.steps, max_lag=args.max_lag)
    for p in props:
        if args.json:
            print(json.dumps(p.as_dict()))
        else:
            print(f"{p.genome}  period_s={p.period_s:.4f}  period_steps={p.period_steps}  "
                  f"corrmax={p.corrmax:.3f}  corrind={p.corrind}  gait={p.gait}")
    return 0


def _champions_embodied(champs, args) -> int:
    """Each champion through the embodied evaluation on its own morphology, beside the paper's figures."""
    import numpy as np

    from corob import units
    from corob.measures import analysis
    from corob.measures.disembodied import cpg_properties
    from corob.paper import data as paperdata
    from corob.sim.body import Body
    from corob.sim.evaluate import evaluate_cpg

    bodies = {}
    rows = []
    recorded = {}
    for c in champs:
        key = (c.body, c.run)
        if key not in recorded:
            recorded[key] = {tuple(r.alleles): r.fitness for r in paperdata.evolution_final(c.body, c.run).records}
        b = bodies.setdefault(c.body, Body(c.body))
        res = evaluate_cpg(c.genome, b, seed=args.seed, repeats=args.repeats)
        ev = res.median_evaluation
        dis = cpg_properties([c.genome], i_dc=0.5, seed=args.seed)[0]
        upright = analysis.is_upright([s.height for s in ev.stages])
        rows.append({"name": c.name, "body": c.body, "F": [round(x, 3) for x in res.fitness],
                     "paper_F": [round(x, 3) for x in recorded[(c.body, c.run)][tuple(c.genome.alleles)]],
                     "upright": upright, "walks": upright and abs(ev.stages[2].y_m) > 0.5,
                     "period_s": ev.period_s, "disembodied_period_s": dis.period_s,
                     "period_match": abs(ev.period_s - dis.period_s) <= units.STEP_S + 1e-9,
                     "gait": ev.gait, "unstable": [e.unstable for e in res.evaluations if e.unstable]})
    if args.json:
        for r in rows:
            print(json.dumps(r))
        return 0
    print(f"The paper's champions on corob's MuJoCo bodies (median of {args.repeats}, seed {args.seed}); "
          "paper F: the Unity re-evaluation (_final).")
    print(f"{'name':6} {'F1..F4 (corob)':>31} {'F1..F4 (paper)':>31} {'upright':>7} {'walks':>5} "
          f"{'period':>7} {'disemb.':>7} gait")
    for r in rows:
        f = " ".join(f"{x:7.2f}" for x in r["F"])
        pf = " ".join(f"{x:7.2f}" for x in r["paper_F"])
        print(f"{r['name']:6} {f} {pf} {'yes' if r['upright'] else 'no':>7} {'yes' if r['walks'] else 'no':>5} "
              f"{r['period_s']:7.4f} {r['disembodied_period_s']:7.4f} {r['gait']}")
    n = len(rows)
    allpos = sum(min(r["F"]) > 0 for r in rows)
    corr = [float(np.corrcoef([r["F"][k] for r in rows], [r["paper_F"][k] for r in rows])[0, 1]) for k in range(4)]
    print(f"\n{sum(r['upright'] for r in rows)}/{n} upright, {sum(r['walks'] for r in rows)}/{n} walk (|y_3| > 0.5 m), "
          f"{allpos}/{n} all of F1..F4 positive; embodied period = disembodied (within one step) for "
          f"{sum(r['period_match'] for r in rows)}/{n}; correlation with the paper's F1..F4: "
          + ", ".join(f"{c:.2f}" for c in corr))
    return 0


def model_section(text: str, section: str | None) -> str:
    """docs/model.md whole (``section`` None) or one numbered section with its subsections ("10", "6.3")."""
    import re

    if section is None:
        return text
    if not re.fullmatch(r"\d+(\.\d+)?", section):
        raise UsageError(f"a section is a number like 10 or 6.3, got {section!r}")
    lines = text.splitlines()
    depth = 2 if "." not in section else 3
    start = next((i for i, s in enumerate(lines) if re.match(rf"#{{{depth}}} {re.escape(section)}\.? ", s)), None)
    if start is None:
        found = [m.group(1) for s in lines if (m := re.match(r"#{2,3} (\d+(?:\.\d+)?)", s))]
        raise UsageError(f"docs/model.md has no section {section}; sections: {', '.join(found)}")
    end = next((i for i in range(start + 1, len(lines)) if re.match(rf"#{{2,{depth}}} \d", lines[i])), len(lines))
    return "\n".join(lines[start:end]).rstrip() + "\n"


def _cmd_model(args) -> int:
    import importlib.resources

    text = (importlib.resources.files("corob") / "data" / "model.md").read_text(encoding="utf-8")
    sys.stdout.write(model_section(text, args.section))
    return 0


def _cmd_champions(args) -> int:
    from corob import units
    from corob.measures import analysis
    from corob.measures.disembodied import cpg_properties
    from corob.paper import data as paperdata

    champs = paperdata.champions(args.body)
    if getattr(args, "embodied", False):
        return _champions_embodied(champs, args)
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
    print("CPG step (8.3 ms) short by the reference's off-by-one (docs/model.md §10 item 3; `corob model 10`).\n")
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


def _resolve_body(args, preset) -> None:
    """``args.body`` as given, else the preset's, else normal; a note when it overrides the preset's."""
    if args.body is None:
        args.body = preset.body if preset is not None else "normal"
    elif preset is not None and args.body != preset.body:
        print(f"corob {args.command}: note: preset {preset.name} was measured on the {preset.body} body, "
              f"using the {args.body} body", file=sys.stderr)


def _genomes(args):
    """The CPG genome and optional filter genome named on the command line (or by ``--preset``).

    Sets ``args.body``: as given, else the preset's, else normal.
    """
    from corob import presets
    from corob.model.genome import CPGGenome, FilterGenome, parse_alleles

    if args.preset is not None:
        if args.genome is not None or args.filter is not None:
            raise UsageError("give either --preset or --genome/--filter, not both")
        p = presets.load(args.preset)
        _resolve_body(args, p)
        args.play_adaptive = p.adaptive  # the preset is run as it is played (corob.model.adaptive)
        return p.cpg, p.filter
    _resolve_body(args, None)
    if args.genome is None:
        raise UsageError("give a CPG genome: --genome 3,9,4,... (32 alleles in 1..10) or --preset NAME")
    cpg = CPGGenome.from_alleles(parse_alleles(args.genome))
    filt = None if args.filter is None else FilterGenome.from_alleles(parse_alleles(args.filter))
    return cpg, filt


def _ratios(text: str) -> tuple:
    """``--ratios``: comma-separated stimulus/natural period ratios, each :data:`corob.checks.RATIO`."""
    parts = [x for x in text.split(",") if x.strip()]
    try:
        vals = tuple(checks.RATIO(x) for x in parts)
    except argparse.ArgumentTypeError:
        vals = ()
    if not vals:
        raise argparse.ArgumentTypeError(f"must be comma-separated numbers, each {checks.RATIO.valid}, got {text!r}")
    return vals


_ratios.__name__ = "ratios"


def _cmd_evaluate(args) -> int:
    from corob.measures import analysis
    from corob.sim.body import Body
    from corob.sim.evaluate import evaluate_cpg, evaluate_filter, natural_gait

    cpg, filt = _genomes(args)
    ratios = args.ratios
    body = Body(args.body)
    res = evaluate_cpg(cpg, body, seed=args.seed, repeats=args.repeats, theta_c_amplitude=args.theta_c)
    out = {"genome": str(cpg), "body": args.body, "seed": args.seed, "repeats": args.repeats,
           "F": list(res.fitness)}
    ev = res.evaluations
    med = res.median_evaluation
    out["stages"] = [vars(s) for s in med.stages]
    out.update(period_s=med.period_s, corrmax=med.corrmax, corrind=med.corrind, gait=med.gait,
               unstable=[e.unstable for e in ev if e.unstable])
    if filt is not None:
        t0, free = natural_gait(cpg, body, seed=args.seed)
        t0 = args.t0 if args.t0 is not None else t0
        if t0 <= 0:
            raise UsageError("this CPG has no natural period on this body, so a stimulus period cannot be set")
        fr = evaluate_filter(cpg, filt, body, t0_s=t0, ratios=ratios, seed=args.seed,
                             repeats=args.filter_repeats, jitter=args.jitter,
                             adaptive=getattr(args, "play_adaptive", None))
        out["filter"] = {"genome": str(filt), "t0_s": t0, "sigma0": fr.sigma0, "ratios": list(fr.ratios),
                         "H": list(fr.height), "T_out_s": list(fr.t_out_s), "Q": list(fr.q), "HQ": list(fr.hq),
                         "free_swing": free, "swing_ratio": [analysis.swing_ratio(w, free) for w in fr.swing]}
    if args.json:
        print(json.dumps(out))
        return 0
    f = out["F"]
    print(f"body {args.body}, seed {args.seed}, median of {args.repeats}")
    print(f"F1 {f[0]:8.3f}   F2 {f[1]:8.3f}   F3 {f[2]:8.3f}   F4 {f[3]:8.3f}")
    for i, s in enumerate(out["stages"], 1):
        print(f"  stage {i}: y {s['y_m']:7.3f} m   x {s['x_m']:7.3f} m   H {s['height']:6.3f}   tilt {s['tilt']:6.3f}")
    print(f"period_s {out['period_s']:.4f}   corrmax {out['corrmax']:.3f}   gait {out['gait']}")
    for reason in out["unstable"]:
        print(f"  unstable evaluation: {reason}")
    if filt is not None:
        fo = out["filter"]
        print(f"filter: T0 {fo['t0_s']:.4f} s, sigma0 {fo['sigma0']:.3f}")
        for r, h, t, q, w in zip(fo["ratios"], fo["H"], fo["T_out_s"], fo["Q"], fo["swing_ratio"]):
            print(f"  ratio {r:6.3f}: H {h:6.3f}   T_out {t:.4f} s   Q {q:.3f}   swing {w:5.2f} of the free gait's")
    return 0


def _cmd_tempo_map(args) -> int:
    from corob import presets
    from corob.model.adaptive import AdaptiveTimeScale
    from corob.sim import tempo

    p = presets.load(args.preset)
    try:
        lo, hi, n = tempo.parse_ratio_range(args.ratios)
        blo, bhi, bstep = tempo.parse_bpm_range(args.bpm)
    except ValueError as e:
        raise UsageError(str(e)) from None
    mode = {"preset": "preset", "off": None,
            "on": p.adaptive or AdaptiveTimeScale(base_period_s=p.t0_s)}[args.adaptive]
    tempos = tempo.ratio_tempos(p.t0_s, lo, hi, n) + tempo.bpm_tempos(blo, bhi, bstep)
    tm = tempo.preset_tempo_map(p, tempos=tempos, seed=args.seed, repeats=args.repeats, adaptive=mode,
                                person=args.person)
    if args.plot:
        tempo.plot_tempo_map(tm, args.plot)
    if args.json:
        print(json.dumps(tm.as_dict()))
        return 0
    how = "filter alone" if tm.adaptive is None else "filter and adaptive time scale"
    print(f"{p.name} ({p.body}, T0 {tm.t0_s:.3f} s), {how}; median of {tm.repeats} runs per tempo, seed {tm.seed}")
    print(f"  {'tempo':>11} {'period s':>8} {'locked':>6} {'n:m':>5} {'Q':>6} {'swing':>6} {'H':>5} {'beats to lock':>13}")
    for pt in tm.points:
        lab = f"{pt.value:6.3f} x T0" if pt.range == "ratio" else f"{pt.value:7.1f} BPM"
        lb = "-" if pt.lock_beats is None else f"{pt.lock_beats:.1f}"
        person = ""
        if pt.person_locked is not None:
            pb = "" if pt.person_lock_beats is None else f" ({pt.person_lock_beats:.1f} beats)"
            person = (f"   person: {'yes' if pt.person_locked else 'no'}{pb}, deaf: "
                      f"{'yes' if pt.person_deaf_locked else 'no'}")
        print(f"  {lab:>11} {pt.period_s:8.3f} {'yes' if pt.locked else 'no':>6} {pt.nm:>5} {pt.q:6.3f} "
              f"{pt.swing_ratio:6.2f} {pt.height:5.2f} {lb:>13}{person}")
    for rng, what in (("ratio", f"{n} ratios {lo:g}-{hi:g} x T0"), ("bpm", f"{blo:g}-{bhi:g} BPM")):
        cov, mlb = tm.coverage(rng), tm.median_lock_beats(rng)
        if cov is not None:
            print(f"coverage {what}: {cov:.0%} locked, median lock "
                  f"{'-' if mlb is None else f'{mlb:.1f}'} beats")
    if tm.person_coverage() is not None:
        print(f"a person's beat ({tempo.PERSON_WHAT}): {tm.person_coverage():.0%} of the BPM tempos locked; "
              f"the same robot deaf: {tm.person_coverage(deaf=True):.0%}")
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def _cmd_render(args) -> int:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from corob import units
    from corob.media.video import record_video
    from corob.model.stimulus import impulse_train, stimulus_period_steps
    from corob.sim.body import Body
    from corob.sim.evaluate import constant_schedule, cpg_schedule, natural_period_s

    from corob.media.video import check_output

    out = check_output(args.out, "--out")  # before anything is simulated
    if args.stim_off is not None and args.stim_off <= args.stim_on:
        raise UsageError(f"--stim-off must be after --stim-on ({args.stim_on:g} s), got {args.stim_off:g}")
    cpg, filt = _genomes(args)
    if args.ratio is not None and filt is None:
        raise UsageError("--ratio needs a filter (--filter, or a preset with one): only a filter hears the stimulus")
    body = Body(args.body)
    frames = int(round(args.duration / units.DECISION_S))
    if args.schedule == "cpg":
        sched = cpg_schedule(body.morphology.theta_c_amplitude)
        frames = sched.frames
    else:
        sched = constant_schedule(args.i_dc, args.theta_c, frames)
    stim = None
    if filt is not None and args.ratio is not None:
        t0 = args.t0 if args.t0 is not None else natural_period_s(cpg, body, seed=args.seed)
        p = stimulus_period_steps(args.ratio, t0)
        stim = impulse_train(p, frames * units.STEPS_PER_DECISION, skip_every=args.skip_every)
        off = args.stim_off if args.stim_off is not None else frames * units.DECISION_S
        on0, on1 = (int(round(x / units.STEP_S)) for x in (args.stim_on, off))
        stim[:on0] = 0.0
        stim[on1:] = 0.0
    path, r = record_video(cpg, body, sched, out, seed=args.seed, filter=filt, stimulus=stim, fps=args.fps,
                           adaptive=getattr(args, "play_adaptive", None),
                           width=args.width, height=args.height)
    print(f"wrote {path} ({r.frames * units.DECISION_S:.1f} s simulated{', unstable: ' + r.unstable if r.unstable else ''})")
    return 0


def _cmd_evolve(args) -> int:
    from corob.evolve import EvolutionConfig, evolve, resume

    checks.check_workers(args.workers, args.oversubscribe)
    if args.stage == "resume":
        st = resume(args.run, workers=args.workers, backend=args.backend, address=args.address,
                    generations=args.gens)
        print(f"{args.run}: generation {st.generation + 1}/{st.config.generations} done, "
              f"{st.evaluations} evaluations in {st.wall_s:.0f} s")
        return 0
    from corob.evolve.engine import check_run_folder

    check_run_folder(args.out, "--out")  # before anything is measured or written
    cpg = preset = None
    if args.stage == "filter":
        if args.cpg is None:
            raise UsageError("the filter stage needs --cpg GENOME (32 alleles) or a preset name")
        cpg, preset = _cpg_from_arg(args.cpg)  # a preset brings its body and its measured T0
    _resolve_body(args, preset)
    common = dict(body=args.body, seed=args.seed, init_files=tuple(args.init or ()))
    for name in ("pop", "gens", "repeats", "partitions", "cxpb"):
        v = getattr(args, name)
        if v is not None:
            common["generations" if name == "gens" else name] = v
    if args.stage == "cpg":
        cfg = EvolutionConfig(stage="cpg", theta_c_amplitude=args.theta_c, **common)
    else:
        from corob.sim.body import Body
        from corob.sim.evaluate import natural_period_s

        t0 = args.t0 if args.t0 is not None else (preset.t0_s if preset is not None and args.body == preset.body
                                                  else None)
        if t0 is None:
            t0 = natural_period_s(cpg, Body(args.body))
            if t0 <= 0:
                raise UsageError("this CPG has no natural period on this body; a filter cannot be evolved for it")
        free = None
        if args.objective in ("gait", "tempo"):
            from corob.evolve.engine import measured_free_swing

            free = measured_free_swing(cpg, args.body, args.surrogate)
            if not free > 0:
                raise UsageError("this CPG does not oscillate on its own, so it has no gait to keep; "
                                 "use --objective paper")
        cfg = EvolutionConfig.paper_filter(cpg=tuple(cpg.alleles), t0_s=t0, surrogate=args.surrogate,
                                           free_swing=free, tempo=args.objective == "tempo", **common)
    st = evolve(cfg, args.out, workers=args.workers, backend=args.backend, address=args.address)
    print(f"{args.out}: {st.generation + 1} generations, {st.evaluations} evaluations in {st.wall_s:.0f} s; "
          f"next: corob select {args.out}")
    return 0


def _cpg_from_arg(text: str):
    """(CPG genome, preset or None) from a genome string or a preset name."""
    from corob import presets
    from corob.model.genome import CPGGenome, parse_alleles

    if any(ch.isdigit() for ch in text) and "," in text:
        return CPGGenome.from_alleles(parse_alleles(text)), None
    p = presets.load(text)
    return p.cpg, p


def _cmd_select(args) -> int:
    from corob.evolve.final import finalize

    from corob.evolve import load_run

    checks.check_workers(args.workers, args.oversubscribe)
    st = load_run(args.run)
    if st.generation + 1 < st.config.generations:
        print(f"corob select: note: {args.run} is unfinished (generation {st.generation + 1} of "
              f"{st.config.generations}); the picks are from its latest checkpoint. Continue it with: "
              f"corob evolve resume {args.run}", file=sys.stderr)
    picks = finalize(args.run, repeats=args.repeats, seed=args.seed, workers=args.workers, backend=args.backend)
    if args.json:
        print(json.dumps(picks))
        return 0
    print(f"{args.run}: {picks['rule']}")
    for p in picks["picks"]:
        if picks["stage"] == "cpg":
            f = p["fitness"]
            print(f"  F{p['m']}*  F = ({f[0]:.3f}, {f[1]:.3f}, {f[2]:.3f}, {f[3]:.3f})  period {p['period_s']:.4f} s  "
                  f"{p['gait']}  genome {','.join(map(str, p['alleles']))}")
        else:
            print(f"  mean Q {p['mean_q']:.3f}  H {['%.2f' % h for h in p['H']]}  Q {['%.2f' % q for q in p['Q']]}"
                  f"  genome {','.join(map(str, p['alleles']))}")
    if not picks["picks"]:
        print("  nothing qualifies")
    return 0


def _report_default(folder) -> int:
    """Apply the default rule to the presets (writing ``folder/DEFAULT``) and say which won."""
    from corob import presets

    print(f"default preset (upright, keeps its gait; the most tempos covered, then mean Q): {presets.write_default(folder)}")
    return 0


def _cmd_presets(args) -> int:
    import numpy as np

    from corob import presets
    from corob.evolve import champions

    checks.check_workers(args.workers, args.oversubscribe)
    if args.from_run:
        out = presets.search_path()[0] if presets.search_path() else None
        if out is None:
            raise UsageError("no presets/ folder found; set COROB_PRESETS to one")
        written = champions.build_run_presets(args.from_run, out / "corob", filter_gens=args.filter_gens,
                                              filter_pop=args.filter_pop, repeats=args.repeats, workers=args.workers,
                                              min_presets=args.min_presets, objective=args.objective,
                                              progress=True)
        print(f"wrote {len(written)} presets: " + ", ".join(p.stem for p in written))
        return _report_default(out)
    if args.build_paper:
        out = presets.search_path()[0] / "paper" if presets.search_path() else None
        if out is None:
            raise UsageError("no presets/ folder found; set COROB_PRESETS to one")
        written = champions.build_paper_presets(out, seed=args.seed, repeats=args.repeats)
        print(f"wrote {len(written)} presets to {out}")
        return _report_default(out.parent)
    if args.set_default:
        return _report_default(None)
    if args.adaptive:
        path = champions.build_adaptive_preset(args.adaptive, repeats=args.repeats)
        print(f"wrote {path}")
        return _report_default(path.parent.parent)
    if args.remeasure:
        from corob import fingerprint

        names = presets.available() if args.remeasure == "all" else args.remeasure.split(",")
        for n in names:
            presets.load(n)  # every name checked before hours of work
        print(f"measuring on {fingerprint.describe(fingerprint.current())}")
        for n in names:
            p = presets.load(champions.remeasure(n).stem)
            cov = presets.tempo_coverage(p)
            print(f"{n}: T0 {p.t0_s or 0:.3f} s, F1..F4 " + " ".join(f"{x:.3f}" for x in p.fitness or ())
                  + (f", mean Q {p.filter_scores['mean_Q']:.3f}" if p.filter_scores else "")
                  + (f", coverage {cov[0]:.0%} / {cov[1]:.0%}" if p.tempo else ""), flush=True)
        return _report_default(None)
    if args.record_person:
        names = presets.available() if args.record_person == "all" else args.record_person.split(",")
        names = [n for n in names if presets.load(n).tempo]  # every name checked before the work
        for n in names:
            cov = presets.load(champions.record_person(n).stem).tempo["coverage"]
            print(f"{n}: a person's beat locked at {cov['person']:.0%} of 60-200 BPM "
                  f"(the same robot deaf: {cov['person_deaf']:.0%})", flush=True)
        return 0
    if args.record_tempo:
        names = presets.available() if args.record_tempo == "all" else args.record_tempo.split(",")
        for n in names:
            p = presets.load(n)
            if p.filter is None or not p.t0_s:
                continue
            cov = presets.load(champions.record_tempo(n).stem).tempo["coverage"]
            print(f"{n}: coverage {cov['ratio']:.0%} of 0.5-2.0 x T0, {cov['bpm']:.0%} of 60-200 BPM")
        return 0
    names = presets.available()
    if not names:
        print("no presets found (search path: $COROB_PRESETS, presets/ beside corob)")
        return 0
    default = presets.default_name()
    rows = presets.load_all()  # a broken file is a warning, never the end of the listing
    if args.json:
        for p in rows:
            print(json.dumps({**p.to_json(), "default": p.name == default}))
        return 0
    w = max(10, *(len(p.name) for p in rows))
    print(f"{'':2}{'name':{w}} {'body':6} {'T0 s':>6} {'gait':6} {'F1..F4':>31} {'mean Q':>7} {'min H':>6} {'swing':>6} "
          f"{'x T0':>5} {'BPM':>5} {'lock':>5}  filter")
    for p in rows:
        fs = p.filter_scores or {}
        f = " ".join(f"{x:7.2f}" for x in p.fitness) if p.fitness else " " * 31
        mq = f"{fs['mean_Q']:7.3f}" if fs.get("mean_Q") is not None else "      -"
        mh = f"{min(fs['H']):6.2f}" if fs.get("H") else "     -"
        sw = f"{min(fs['swing_ratio']):6.2f}" if fs.get("swing_ratio") else "     -"
        t0 = f"{p.t0_s:6.3f}" if p.t0_s else "     -"
        tm = p.tempo or {}
        cov = tm.get("coverage") or {}
        lb = [t["lock_beats"] for t in tm.get("tempos", ()) if t["locked"] and t["lock_beats"] is not None]
        cv = (f"{cov['ratio']:5.0%} {cov['bpm']:5.0%} " + (f"{float(np.median(lb)):5.1f}" if lb else "    -")
              if cov else "    -     -     -")
        how = ("yes" if p.filter else "none") + (", adaptive" if p.adaptive is not None else "")
        print(f"{'*' if p.name == default else ' '} {p.name:{w}} {p.body:6} {t0} {p.gait or '-':6} {f} {mq} {mh} {sw} "
              f"{cv}  {how}")
    print("\n* the default preset of corob play; swing: the least share of the free gait's swing kept under the "
          "beats (near 0: the filter silences the CPG); x T0, BPM: tempo coverage, the share of 19 tempos 0.5-2.0 x T0 "
          "and of 15 tempos 60-200 BPM it falls into step with (corob tempo-map); lock: median beats to lock")
    return 0


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``corob play: error: argument --i-dc: must be ..., got '1e6'``.

    The usage block argparse prints first would push the one line that matters off a small
    terminal; ``--help`` still shows it.  Subcommand parsers are of this class too.
    """

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {single_line(message)} (see {self.prog} --help)\n")

    def parse_known_args(self, args=None, namespace=None):
        ns, rest = super().parse_known_args(args, namespace)
        # Python 3.11's argparse drops a value of "--" (``--workers=--``) and stores [] without calling
        # the option's type: refuse it here like any other bad value.
        for a in self._actions:
            if a.option_strings and a.nargs is None and getattr(ns, a.dest, None) == []:
                self.error(f"argument {'/'.join(a.option_strings)}: expected a value, got '--'")
        return ns, rest


def single_line(text) -> str:
    """``text`` with line breaks and other control characters escaped: a message quoting a user's value
    (a file name, a word) stays the one line it is meant to be."""
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in str(text))


def _workers_args(p) -> None:
    p.add_argument("--workers", type=checks.workers_arg, default=None,
                   help=f"parallel evaluations (default: the {checks.available_cores()} cores available)")
    p.add_argument("--oversubscribe", action="store_true", help="allow --workers above the cores available")


def build_parser(extra_commands=()) -> argparse.ArgumentParser:
    """The ``corob`` parser; each of ``extra_commands`` is called with the subcommands' action to add its own
    (the app adds ``play`` this way)."""
    p = Parser(prog="corob", description="A quadruped robot that falls into step with a rhythm.")
    p.add_argument("--debug", action="store_true",
                   help="show the traceback of an internal error (a bug) instead of writing it to a log file")
    sub = p.add_subparsers(dest="command", required=True)

    q = sub.add_parser("cpg-props", help="disembodied period, correlation and gait of every CPG genome in a file")
    q.add_argument("path", help="a genome file (the paper's formats, or corob's JSON)")
    q.add_argument("--i-dc", type=checks.I_DC, default=0.5, help="brain-stem drive I_DC")
    q.add_argument("--seed", type=checks.SEED, default=111, help="seed of the initial state")
    q.add_argument("--burn-in", type=checks.BURN_IN, default=1000, help="steps before recording")
    q.add_argument("--steps", type=checks.CPG_STEPS, default=3600,
                   help=f"steps recorded and analysed (at most {checks.MAX_CPG_STEPS})")
    q.add_argument("--max-lag", type=checks.MAX_LAG, default=None, help="largest lag searched, in steps (inclusive)")
    q.add_argument("--json", action="store_true", help="one JSON object a line")
    q.set_defaults(func=_cmd_cpg_props)

    c = sub.add_parser("champions", help="the paper's 38 champion CPGs: periods and gaits")
    c.add_argument("--body", choices=("normal", "short"), default=None)
    c.add_argument("--i-dc", type=checks.I_DC, default=0.5)
    c.add_argument("--seed", type=checks.SEED, default=111)
    c.add_argument("--json", action="store_true")
    c.add_argument("--embodied", action="store_true", help="evaluate each on its MuJoCo body, beside the paper's F")
    c.add_argument("--repeats", type=checks.REPEATS, default=3, help="evaluations per champion with --embodied")
    c.set_defaults(func=_cmd_champions)

    def genome_args(p):
        p.add_argument("--preset", type=checks.nonempty_name,
                       help="a preset's CPG, filter and body (corob presets lists them)")
        p.add_argument("--genome", help="CPG genome: 32 comma-separated alleles in 1..10")
        p.add_argument("--filter", help="filter genome: 62 comma-separated alleles in 1..10")
        p.add_argument("--body", default=None, help="morphology: normal or short (default: the preset's, else normal)")
        p.add_argument("--seed", type=checks.SEED, default=111)

    e = sub.add_parser("evaluate", help="F1..F4 of a CPG on the MuJoCo body; with --filter, H, T_out, Q per ratio")
    genome_args(e)
    e.add_argument("--repeats", type=checks.REPEATS, default=3,
                   help="evaluations (seeds seed, seed+1, ...); median reported")
    e.add_argument("--theta-c", type=checks.THETA_C_AMPLITUDE, default=None,
                   help="theta_C amplitude, action units (default: the body's)")
    e.add_argument("--ratios", type=_ratios, default=(0.618, 1.0, 1.618),
                   help="stimulus period / natural period, comma-separated (default 0.618,1,1.618)")
    e.add_argument("--t0", type=checks.T0_S, default=None, help="natural period in s (default: measured on the body)")
    e.add_argument("--filter-repeats", type=checks.REPEATS, default=1, help="runs per ratio (median)")
    e.add_argument("--jitter", type=checks.JITTER, default=0.0, help="stimulus jitter, fraction of the period")
    e.add_argument("--json", action="store_true")
    e.set_defaults(func=_cmd_evaluate)

    tm = sub.add_parser("tempo-map", help="at which tempos a preset falls into step: locked, n:m, Q, beats to lock")
    tm.add_argument("--preset", required=True, help="the preset (played as it records: filter, adaptive mode)")
    tm.add_argument("--ratios", default="0.5:2.0:19", metavar="LOW:HIGH:COUNT",
                    help="log-spaced stimulus / natural period ratios (default 0.5:2.0:19)")
    tm.add_argument("--bpm", default="60:200:10", metavar="LOW:HIGH:STEP",
                    help="beats per minute, LOW to HIGH in STEPs (default 60:200:10, 15 tempos)")
    tm.add_argument("--repeats", type=int, default=3, help="runs per tempo (seeds seed + 3i; median)")
    tm.add_argument("--seed", type=int, default=111)
    tm.add_argument("--adaptive", choices=("preset", "off", "on"), default="preset",
                    help="the adaptive time scale: as the preset plays (default), off (filter alone), on")
    tm.add_argument("--person", action="store_true",
                    help="also the person column: each BPM tempo played as a person plays it (5 %% jitter, a tempo "
                         "wandering by 5 %%), judged by the phase lock, beside the same robot deaf")
    tm.add_argument("--plot", default=None, metavar="FILE.png", help="draw the map to a PNG")
    tm.add_argument("--json", action="store_true")
    tm.set_defaults(func=_cmd_tempo_map)

    r = sub.add_parser("render", help="a headless video (MP4/GIF) or PNG strip of the robot")
    genome_args(r)
    r.add_argument("--out", required=True, help="output file: .mp4, .gif or .png")
    r.add_argument("--schedule", choices=("cpg", "constant"), default="constant",
                   help="cpg: the 30 s three-stage evaluation; constant: --i-dc and --theta-c held")
    r.add_argument("--duration", type=checks.RENDER_S, default=10.0, help="seconds (constant schedule)")
    r.add_argument("--i-dc", type=checks.I_DC, default=0.5)
    r.add_argument("--theta-c", type=checks.THETA_C, default=0.0)
    r.add_argument("--ratio", type=checks.RATIO, default=None, help="stimulate at this ratio of T0 (needs --filter)")
    r.add_argument("--t0", type=checks.T0_S, default=None, help="natural period in s (default: measured)")
    r.add_argument("--stim-on", type=checks.TIME_S, default=0.0, help="stimulus on at this time, s")
    r.add_argument("--stim-off", type=checks.TIME_S, default=None, help="stimulus off at this time, s")
    r.add_argument("--skip-every", type=checks.SKIP_EVERY, default=0, help="drop every n-th impulse (0: none)")
    r.add_argument("--fps", type=checks.FPS, default=20, help="frames per second; must divide the physics rate")
    r.add_argument("--width", type=checks.PIXELS, default=640)
    r.add_argument("--height", type=checks.PIXELS, default=480)
    r.set_defaults(func=_cmd_render)

    ev = sub.add_parser("evolve", help="NSGA-III evolution of CPGs or filters (resumable)")
    evs = ev.add_subparsers(dest="stage", required=True)
    for stage in ("cpg", "filter"):
        sp = evs.add_parser(stage, help=f"evolve {stage}s")
        sp.add_argument("--body", default=None, help="normal or short (default: the preset's, else normal)")
        sp.add_argument("--seed", type=checks.SEED, default=1, help="the one seed that decides the run")
        sp.add_argument("--out", required=True, help="run folder (checkpoints, logbook); new or empty")
        sp.add_argument("--pop", type=checks.POP, default=None)
        sp.add_argument("--gens", type=checks.GENERATIONS, default=None)
        sp.add_argument("--repeats", type=checks.REPEATS, default=None, help="evaluations per individual (median)")
        sp.add_argument("--partitions", type=checks.PARTITIONS, default=None,
                        help="NSGA-III reference-point partitions")
        sp.add_argument("--cxpb", type=checks.PROBABILITY, default=None)
        sp.add_argument("--init", nargs="+", help="genome files to seed the initial population")
        _workers_args(sp)
        sp.add_argument("--backend", choices=("processes", "ray"), default="processes")
        sp.add_argument("--address", default=None, help="Ray cluster address (backend ray)")
        if stage == "cpg":
            sp.add_argument("--theta-c", type=checks.THETA_C_AMPLITUDE, default=None,
                            help="theta_C amplitude (default: the body's)")
        else:
            sp.add_argument("--cpg", help="the CPG genome (32 alleles) or a preset name")
            sp.add_argument("--t0", type=checks.T0_S, default=None, help="its natural period in s (default: measured)")
            sp.add_argument("--surrogate", choices=("disembodied",), default=None,
                           help="score filters on the disembodied CPG (fast); re-score embodied with corob select")
            sp.add_argument("--objective", choices=("gait", "paper", "tempo"), default="gait",
                            help="gait (default): H_k Q_k times the share of the free leg swing kept under the "
                                 "beats, so filters entrain the gait rather than silence it; paper: H_k Q_k; "
                                 "tempo: gait's objective at three stimulus periods drawn afresh each generation "
                                 "across both tempo ranges (0.5-2.0 x T0, 60-200 BPM), picked by coverage")
        sp.set_defaults(func=_cmd_evolve)
    sp = evs.add_parser("resume", help="continue a run from its checkpoint")
    sp.add_argument("run")
    sp.add_argument("--gens", type=checks.GENERATIONS, default=None, help="extend to this many generations")
    _workers_args(sp)
    sp.add_argument("--backend", choices=("processes", "ray"), default="processes")
    sp.add_argument("--address", default=None)
    sp.set_defaults(func=_cmd_evolve)

    se = sub.add_parser("select", help="re-evaluate a run's final population and pick (F*_m, best filter)")
    se.add_argument("run")
    se.add_argument("--repeats", type=checks.REPEATS, default=None,
                    help="re-evaluations per genome (default 15 CPG, 5 filter)")
    se.add_argument("--seed", type=checks.SEED, default=111)
    _workers_args(se)
    se.add_argument("--backend", choices=("processes", "ray"), default="processes")
    se.add_argument("--json", action="store_true")
    se.set_defaults(func=_cmd_select)

    pr = sub.add_parser("presets", help="list the champion presets with their key figures")
    pr.add_argument("--json", action="store_true")
    pr.add_argument("--build-paper", action="store_true", help="(re)build presets/paper from the paper's data")
    pr.add_argument("--seed", type=checks.SEED, default=111)
    pr.add_argument("--repeats", type=checks.REPEATS, default=5)
    pr.add_argument("--from-run", default=None, metavar="RUN",
                    help="make presets from a CPG run's F*_m picks (evolves their filters; upright ones kept)")
    pr.add_argument("--set-default", action="store_true",
                    help="apply the default rule (upright at every ratio, keeps its gait; the most tempos covered, then "
                         "mean Q) to presets/DEFAULT")
    pr.add_argument("--adaptive", default=None, metavar="NAME",
                    help="make NAME-adaptive: preset NAME played with corob's adaptive time scale, measured")
    pr.add_argument("--record-person", default=None, metavar="NAMES",
                    help="add the person column (corob tempo-map --person) to these presets' recorded tempo maps (or all)")
    pr.add_argument("--record-tempo", default=None, metavar="NAMES",
                    help="measure the tempo map of these presets (comma-separated, or all) and record it in their files")
    pr.add_argument("--remeasure", default=None, metavar="NAMES",
                    help="measure these presets again as they were measured (comma-separated, or all) and rewrite their "
                         "figures and tempo maps, recording where (after a change of the locked versions)")
    pr.add_argument("--min-presets", type=checks.COUNT, default=3,
                    help="with --from-run: try further genomes of the run after the F*_m picks until this many are kept")
    pr.add_argument("--objective", choices=("gait", "tempo"), default="gait",
                    help="with --from-run: the filter evolutions' objective (gait: the paper's three training ratios "
                         "and the gait kept; tempo: fresh ratios every generation, picked by tempo coverage)")
    pr.add_argument("--filter-gens", type=checks.GENERATIONS, default=150)
    pr.add_argument("--filter-pop", type=checks.POP, default=92)
    _workers_args(pr)
    pr.set_defaults(func=_cmd_presets)

    d = sub.add_parser("demo", help="the embedded default job: the paper's champions, analysed")
    d.set_defaults(func=_cmd_champions, body=None, i_dc=0.5, seed=111, json=False)

    m = sub.add_parser("model", help="print docs/model.md (shipped with corob), or one section: the model and corob's choices")
    m.add_argument("section", nargs="?", help="a section number such as 10 or 6.3 (the references say docs/model.md §N)")
    m.set_defaults(func=_cmd_model)
    for add in extra_commands:
        add(sub)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    return dispatch(parser.parse_args(argv))


def _terminate_as_interrupt(signum, frame):
    raise KeyboardInterrupt


def _quiet_stdout() -> None:
    """After a broken pipe, point stdout at /dev/null so Python's exit flush cannot complain."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # stdout without a descriptor (captured in a test)
        pass


#: Where a user reports a bug (the message of an internal error names it).
BUG_REPORT = "the corob maintainers (the repository's issue tracker), with the command line and the log file"


def _report_bug(args, e: BaseException) -> int:
    """An exception that is not a user error: say it is a bug, keep the traceback, exit 1."""
    import os
    import tempfile
    import time
    import traceback

    import corob

    tb = "".join(traceback.format_exception(type(e), e, e.__traceback__))
    if getattr(args, "debug", False) or os.environ.get("COROB_DEBUG"):
        sys.stderr.write(tb)
        where = "the traceback is above"
    else:
        fd, log = tempfile.mkstemp(prefix=f"corob-{time.strftime('%Y%m%d-%H%M%S')}-", suffix=".log")
        with os.fdopen(fd, "w") as f:
            f.write(f"corob {corob.__version__}, Python {sys.version.split()[0]}\ncommand: {' '.join(sys.argv)}\n\n{tb}")
        where = f"the traceback is in {log} (corob --debug {args.command} ... shows it)"
    print(f"corob {args.command}: internal error, a bug in corob (not in your input): {type(e).__name__}: {e}\n"
          f"  {where}; please report it to {BUG_REPORT}", file=sys.stderr)
    return EXIT_BUG


def dispatch(args, extra_errors=()) -> int:
    """Run a parsed command; user errors become one line on stderr and exit status 2, bugs exit 1.

    A user error is a :class:`corob.errors.UserError` (``GenomeError``, ``PresetError``,
    ``EvolutionError``, :class:`UsageError`, the app's input errors), an ``OSError`` (a file or
    device the user named) or one of ``extra_errors``; any other exception is reported as a bug
    (:func:`_report_bug`).

    SIGTERM is turned into KeyboardInterrupt while the command runs, so ``kill`` (a batch
    system, a closed terminal's job control) unwinds as Ctrl-C does: checkpoints and
    recordings are finished and moved into place rather than cut off.
    """
    import signal
    import threading

    import warnings

    old = None
    if threading.current_thread() is threading.main_thread():
        old = signal.signal(signal.SIGTERM, _terminate_as_interrupt)
    shown = warnings.showwarning

    said = set()  # a skipped preset is found by every lookup: say it once

    def one_line(message, category, filename, lineno, file=None, line=None):
        from corob.errors import PresetWarning

        if issubclass(category, PresetWarning):
            if str(message) not in said:
                said.add(str(message))
                print(f"corob {args.command}: warning: {single_line(message)}", file=sys.stderr)
        else:
            shown(message, category, filename, lineno, file, line)

    try:
        with warnings.catch_warnings():
            from corob.errors import PresetWarning

            # Every run of a command says its warnings (deduplicated above), even in one process.
            warnings.simplefilter("always", PresetWarning)
            warnings.showwarning = one_line
            return args.func(args)
    except BrokenPipeError:  # output piped into head and the like; before OSError, which it is
        _quiet_stdout()
        return 0
    except (UserError, OSError, *extra_errors) as e:
        print(f"corob {args.command}: error: {single_line(e)}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print(f"corob {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 (everything else is a bug, and says so)
        return _report_bug(args, e)
    finally:
        warnings.showwarning = shown
        if old is not None:
            signal.signal(signal.SIGTERM, old)


if __name__ == "__main__":
    sys.exit(main())
