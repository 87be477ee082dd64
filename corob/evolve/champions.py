"""The pipelines that make champion presets, beside the evolution (the store is :mod:`corob.presets`).

* :func:`measure`: corob's own figures of a CPG and filter on a body (T0, gait, F1..F4, and H,
  T_out, Q and the swing ratio at the five final ratios), what every preset records;
* :func:`build_paper_presets`: the paper's 38 champions with their best filters (docs/model.md §5, §8.6);
* :func:`build_run_presets`: a corob CPG run's F*_m picks, a filter evolved for each, kept when upright
  and entraining (``corob presets --from-run``);
* :func:`build_adaptive_preset`, :func:`record_tempo`: a preset played with corob's adaptive time
  scale, and a preset's recorded tempo map.

They evolve, evaluate and measure (MuJoCo, minutes to hours); the store only reads and writes files.
"""

from __future__ import annotations

import json
from pathlib import Path

from corob import fingerprint
from corob.measures import analysis
from corob.measures.analysis import MIN_SWING_RATIO, UPRIGHT_H
from corob.model.genome import CPGGenome, FilterGenome
from corob.presets import Preset, PresetError, entrains_upright, load, paper_best_filter

__all__ = ["measure", "remeasure", "with_tempo_map", "record_tempo", "build_adaptive_preset", "build_paper_presets", "build_run_presets"]


def measure(cpg, filter, body: str, *, seed: int = 111, repeats: int = 5, cpg_repeats: int = 3,
            ratios=None, adaptive=None) -> dict:
    """corob's own figures of a CPG (and filter) on a body: T0, gait, F1..F4, and H, T_out, Q per ratio."""
    import numpy as np

    from corob import __version__
    from corob.sim.body import Body
    from corob.sim.evaluate import FILTER_RATIOS_FINAL, evaluate_cpg, evaluate_filter, natural_gait

    ratios = FILTER_RATIOS_FINAL if ratios is None else ratios
    b = Body(body)
    t0, free_swing = natural_gait(cpg, b, seed=seed)
    res = evaluate_cpg(cpg, b, seed=seed, repeats=cpg_repeats)
    ev = res.median_evaluation
    out = {"t0_s": t0, "gait": ev.gait, "fitness": list(res.fitness), "filter_scores": None,
           "corob_version": __version__}
    if filter is not None and t0 > 0:
        fr = evaluate_filter(cpg, filter, b, t0_s=t0, ratios=ratios, seed=seed, repeats=repeats, adaptive=adaptive)
        per = len(fr.runs) // len(ratios)
        out["filter_scores"] = {
            "ratios": list(fr.ratios), "H": list(fr.height), "T_out_s": list(fr.t_out_s), "Q": list(fr.q),
            "mean_Q": float(np.mean(fr.q)), "sigma0": fr.sigma0, "repeats": repeats,
            # The gait's swing under the beats over its free swing: near 0 means the filter
            # silences the CPG (a perfect Q of the leftover ripple), near 1 that it entrains it.
            "swing_ratio": [analysis.swing_ratio(w, free_swing) for w in fr.swing],
            "Q_runs": [[r.q for r in fr.runs[k * per:(k + 1) * per]] for k in range(len(ratios))],
            "H_runs": [[r.height for r in fr.runs[k * per:(k + 1) * per]] for k in range(len(ratios))],
        }
    return out


def with_tempo_map(p: Preset, *, repeats: int = 3) -> Preset:
    """``p`` with its tempo map (:func:`corob.sim.tempo.preset_tempo_map`, both ranges, as it is played)
    recorded under ``tempo``, what the default rule ranks by."""
    from dataclasses import replace

    from corob.sim import tempo

    return replace(p, tempo=tempo.coverage_record(tempo.preset_tempo_map(p, repeats=repeats)))


def record_tempo(name: str, *, repeats: int = 3) -> Path:
    """Measure preset ``name``'s tempo map as it is played (:func:`with_tempo_map`, seed 111) and record it
    in its file under ``"tempo"`` (the other fields are kept as written)."""
    p = load(name)
    doc = json.loads(p.path.read_text())
    doc["tempo"] = with_tempo_map(p, repeats=repeats).tempo
    p.path.write_text(json.dumps(doc, indent=1, ensure_ascii=False) + "\n")  # as written: "§" stays "§"
    return p.path


def record_person(name: str) -> Path:
    """Measure preset ``name``'s person column (:mod:`corob.sim.tempo`: its BPM tempos played as a person
    plays them, beside the same robot deaf) and add it to its recorded tempo map, the rest kept as written."""
    from corob.sim import tempo

    p = load(name)
    if not p.tempo:
        raise PresetError(f"preset {name} has no recorded tempo map to add the person column to "
                          f"(corob presets --record-tempo {name})")
    rec = p.tempo
    bpm = [tempo.Tempo(t["range"], t["value"], t["period_steps"]) for t in rec["tempos"] if t["range"] == "bpm"]
    tm = tempo.preset_tempo_map(p, tempos=bpm, seed=int(rec["seed"]), repeats=int(rec["repeats"]), person=True)
    got = {pt.value: pt for pt in tm.points}
    doc = json.loads(p.path.read_text(encoding="utf-8"))
    for t in doc["tempo"]["tempos"]:
        if t["range"] == "bpm":
            pt = got[t["value"]]
            t.update(person_locked=pt.person_locked, person_lock_beats=pt.person_lock_beats,
                     person_deaf_locked=pt.person_deaf_locked)
    doc["tempo"]["coverage"].update(person=tm.person_coverage(), person_deaf=tm.person_coverage(deaf=True))
    p.path.write_text(json.dumps(doc, indent=1, ensure_ascii=False) + "\n")  # as written: "§" stays "§"
    return p.path


def remeasure(name: str) -> Path:
    """Measure preset ``name`` again as it was measured and rewrite its figures in its file.

    The same seed, repeats and ratios, played as it records (filter, adaptive mode): T0, gait,
    F1..F4, the filter scores and, where it has one, the tempo map (its recorded repeats).  The
    genomes, the play settings, the paper's figures and the notes are kept; the provenance gains
    where it was measured (``measured_on``, :func:`corob.fingerprint.current`).  After a change of
    the locked versions (README, "Reproducibility") this re-records what the drift test checks.
    """
    from dataclasses import replace

    from corob.sim import tempo

    p = load(name)
    doc = json.loads(p.path.read_text(encoding="utf-8"))
    fs = p.filter_scores or {}
    m = measure(p.cpg, p.filter, p.body, seed=p.provenance.get("seed", 111), repeats=fs.get("repeats", 5),
                ratios=fs.get("ratios"), adaptive=p.adaptive)
    doc.update(t0_s=m["t0_s"], gait=m["gait"], fitness=m["fitness"], filter_scores=m["filter_scores"])
    doc["provenance"] = {**doc.get("provenance", {}), "measured_on": fingerprint.current()}
    if p.tempo:
        q = replace(p, t0_s=m["t0_s"], filter_scores=m["filter_scores"])
        doc["tempo"] = tempo.coverage_record(tempo.preset_tempo_map(q, repeats=int(p.tempo.get("repeats", 3)),
                                                                    person="person" in p.tempo["coverage"]))
    p.path.write_text(json.dumps(doc, indent=1, ensure_ascii=False) + "\n")  # as written: "§" stays "§"
    return p.path


def build_adaptive_preset(name: str, out_dir=None, *, settings=None, repeats: int = 5, tempo_repeats: int = 3) -> Path:
    """``out_dir/<name>-adaptive.json`` (default: beside preset ``name``): it, played with corob's adaptive time scale.

    The same CPG and filter; ``play.adaptive`` holds ``settings`` (default
    :class:`corob.model.adaptive.AdaptiveTimeScale` with the preset's T0 as its base period); the
    filter scores and the tempo map are measured as it is played.
    """
    from dataclasses import replace

    from corob import __version__
    from corob.model.adaptive import AdaptiveTimeScale

    src = load(name)
    if src.filter is None or not src.t0_s:
        raise PresetError(f"preset {name} has no filter or no natural period: nothing to adapt to")
    settings = settings or AdaptiveTimeScale(base_period_s=src.t0_s)
    m = measure(src.cpg, src.filter, src.body, repeats=repeats, adaptive=settings)
    # Beside its source (a paper champion stays with the paper's, keeping their recorded figures).
    p = replace(src, name=f"{name}-adaptive", filter_scores=m["filter_scores"],
                play={"adaptive": settings.to_json()}, path=None,
                provenance={"source": f"{src.provenance.get('source', name)}; preset {name} played with corob's "
                                      f"adaptive time scale (corob.model.adaptive)",
                            "command": f"corob presets --adaptive {name}", "seed": 111,
                            "corob_version": __version__, "measured_on": fingerprint.current(),
                            "from": src.provenance},
                notes=f"{name}'s CPG and filter; the CPG's time scale adapts to the beat (play.adaptive).")
    folder = Path(out_dir if out_dir is not None else src.path.parent)
    return with_tempo_map(p, repeats=tempo_repeats).save(folder / f"{p.name}.json")


def build_paper_presets(out_dir, *, seed: int = 111, repeats: int = 5, names=None) -> list[Path]:
    """Write ``presets/paper/NAME.json`` for the paper's 38 champions with their best filters.

    Each holds the paper's recorded figures (header T0, the best filter's final3 row and mean
    Q, the _final F1..F4) beside corob's own measurement on its MuJoCo body.
    """
    import numpy as np

    from corob import __version__
    from corob.paper import data as paperdata

    out_dir = Path(out_dir)
    written = []
    for c in paperdata.champions():
        if names and c.name not in names:
            continue
        best = paper_best_filter(c.filter_file())
        recorded = {tuple(r.alleles): r.fitness for r in paperdata.evolution_final(c.body, c.run).records}
        paper = {"t0_s": c.base_period_s, "fitness": list(recorded[tuple(c.genome.alleles)]),
                 "brain_file": c.brain_file.name}
        filt = None
        notes = ("The paper's champion and its best filter (docs/model.md §5 rule applied to _final3 as the paper did, "
                 "although its columns mix H and Q, docs/model.md §10 item 5).")
        if best is None:
            notes = "The paper's champion; no filter of its final3 file keeps every height >= 0.75, so it has none."
        else:
            filt = FilterGenome.from_alleles(best[0])
            paper.update(filter_final3=list(best[1]), filter_mean_q=float(np.mean(best[1][1::2])))
        m = measure(c.genome, filt, c.body, seed=seed, repeats=repeats)
        preset = Preset(name=c.name, body=c.body, cpg=c.genome, filter=filt, t0_s=m["t0_s"], gait=m["gait"],
                        fitness=tuple(m["fitness"]), filter_scores=m["filter_scores"], paper=paper,
                        provenance={"source": "paper (Szorkovszky, Veenstra, Glette), data MIT: "
                                              "corob/data/paper/LICENSE",
                                    "command": f"corob presets --build-paper --seed {seed} --repeats {repeats}",
                                    "seed": seed, "corob_version": __version__,
                                    "measured_on": fingerprint.current()},
                        notes=notes)
        written.append(preset.save(out_dir / f"{c.name}.json"))
    return written


def _run_candidates(run_dir: Path, picks: dict):
    """(tag, how it was chosen, alleles): the F*_m picks, then the other re-evaluated genomes with
    every F_m >= 0 by their sum F1 + .. + F4 (the F*_m score at z = 0)."""
    from corob.evolve.final import FINAL

    for p in picks["picks"]:
        yield f"m{p['m']}", f"F*_m pick m={p['m']}", p["alleles"]
    final = run_dir / FINAL
    if not final.exists():
        return
    chosen = {tuple(p["alleles"]) for p in picks["picks"]}
    rest = [r for r in json.loads(final.read_text())["genomes"]
            if min(r["fitness"]) >= 0 and tuple(r["alleles"]) not in chosen]
    rest.sort(key=lambda r: -sum(r["fitness"]))
    for k, r in enumerate(rest, 1):
        yield f"r{k}", f"rank {k} by F1+..+F4 of the re-evaluated genomes with every F_m >= 0, after the F*_m picks", \
            r["alleles"]


def build_run_presets(run_dir, out_dir, *, filter_pop: int = 92, filter_gens: int = 150, seed: int = 1,
                      repeats: int = 5, workers: int | None = None, min_height: float = UPRIGHT_H,
                      min_swing: float = MIN_SWING_RATIO, min_presets: int = 3, max_extra: int = 4,
                      objective: str = "gait", progress: bool = False) -> list[Path]:
    """Champions of a corob CPG run as presets: pick, evolve a filter for each pick, keep the upright ones.

    ``run_dir`` is a CPG evolution folder; its ``picks.json`` (``corob select``) is made if
    missing.  For each F*_m pick: its natural period on the run's body, a filter evolution
    with the disembodied surrogate (paper settings by default, corob's gait-keeping objective:
    :attr:`corob.evolve.EvolutionConfig.free_swing`) in ``run_dir/filter-m<M>``, the embodied
    final re-evaluation of that population (``corob select``), and its best filter.  A pick is
    kept as ``out_dir/<run name>-m<M>.json`` when its filter keeps H above ``min_height`` at
    all five ratios and the gait's swing under the beats at least ``min_swing`` of its free
    swing (a filter that silences the CPG scores Q = 1 on the leftover ripple while the robot
    stops); the others are not saved.  While fewer than ``min_presets`` are kept, up to
    ``max_extra`` further genomes of the re-evaluated population follow (by F1 + .. + F4 among
    those with every F_m >= 0; ``<run name>-r<K>``), since F*_m gives at most four picks and
    fewer when z runs out before they differ.

    ``objective`` is the filter evolution's: ``"gait"`` (three fixed training ratios, in
    ``filter-m<M>``) or ``"tempo"`` (corob's broad-tempo objective, fresh ratios each generation,
    the pick ranked by tempo coverage first; in ``filter-tempo-m<M>``).  A ``"tempo"`` preset
    records its tempo map (``"tempo"``), which the default rule ranks by.
    """
    if objective not in ("gait", "tempo"):
        raise ValueError(f"objective must be 'gait' or 'tempo', not {objective!r}")
    from corob import __version__
    from corob.evolve import EvolutionConfig, evolve, load_run, resume
    from corob.evolve.engine import measured_free_swing
    from corob.evolve.final import PICKS, finalize
    from corob.sim.body import Body
    from corob.sim.evaluate import natural_period_s

    run_dir, out_dir = Path(run_dir), Path(out_dir)
    state = load_run(run_dir)
    body = state.config.body
    picks_path = run_dir / PICKS
    picks = json.loads(picks_path.read_text()) if picks_path.exists() else finalize(run_dir, workers=workers)
    written = []
    extra = 0
    for tag, how, alleles in _run_candidates(run_dir, picks):
        if tag.startswith("r"):
            if len(written) >= min_presets or extra >= max_extra:
                break
            extra += 1
        cpg = CPGGenome.from_alleles(alleles)
        t0 = natural_period_s(cpg, Body(body), seed=111)
        if t0 <= 0:
            continue  # no natural period: no stimulus period to entrain to
        fdir = run_dir / (f"filter-{tag}" if objective == "gait" else f"filter-{objective}-{tag}")
        cfg = EvolutionConfig.paper_filter(cpg=tuple(cpg.alleles), t0_s=t0, body=body, seed=seed,
                                           pop=filter_pop, generations=filter_gens, surrogate="disembodied",
                                           free_swing=measured_free_swing(cpg, body, "disembodied"),
                                           tempo=objective == "tempo")
        if (fdir / "checkpoint.json").exists():
            old = load_run(fdir).config
            if old != cfg:
                raise PresetError(f"{fdir} holds a filter run with another configuration (an earlier pick or "
                                  f"other settings); move it away to evolve this pick's filter afresh")
            resume(fdir, workers=workers, progress=progress)
        else:
            evolve(cfg, fdir, workers=workers, progress=progress)
        fpicks = finalize(fdir, repeats=repeats, workers=workers)
        if not fpicks["picks"]:
            continue
        filt = FilterGenome.from_alleles(fpicks["picks"][0]["alleles"])
        m = measure(cpg, filt, body, repeats=repeats)
        if not entrains_upright(m["filter_scores"], min_height, min_swing):
            continue  # the recorded figures must meet the rule: upright, and entraining rather than silencing
        preset = Preset(
            name=f"{run_dir.name}-{tag}", body=body, cpg=cpg, filter=filt, t0_s=m["t0_s"], gait=m["gait"],
            fitness=tuple(m["fitness"]), filter_scores=m["filter_scores"], paper=None,
            provenance={"source": f"corob evolution {run_dir.name}, generation {state.generation + 1}, {how}; "
                                  f"filter: surrogate evolution {fdir.name}",
                        "command": f"corob presets --from-run {run_dir}", "seed": 111,
                        "cpg_run_seed": state.config.seed, "filter_run_seed": seed,
                        "filter_objective": objective, "corob_version": __version__,
                        "measured_on": fingerprint.current()},
            notes=f"Evolved in corob's {body} body ({state.config.pop} x {state.generation + 1} generations).")
        if objective == "tempo":
            preset = with_tempo_map(preset)
        written.append(preset.save(out_dir / f"{preset.name}.json"))
    return written
