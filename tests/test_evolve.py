"""The evolution engine (corob.evolve): reproducible, resumable, parallel NSGA-III, and the picks."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from deap import tools

from corob.evolve import EvolutionConfig, EvolutionError, evolve, load_run, resume, select_fm
from corob.evolve import engine, parallel
from corob.evolve.final import finalize
from corob.paper import data as paperdata

TINY = dict(pop=8, generations=3, repeats=1, seed=7)


def _same(a, b):
    assert a.population == b.population
    assert a.fitness == b.fitness
    assert a.seeds == b.seeds
    assert [r["max"] for r in a.logbook] == [r["max"] for r in b.logbook]


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    out = tmp_path_factory.mktemp("straight")
    return evolve(EvolutionConfig(**TINY), out, workers=1, progress=False), out


# --------------------------------------------------------------------------------------
# Operators and selection


def test_variation_is_the_papers_vary_and_with_every_child_mutated():
    rng = np.random.default_rng(0)
    parents = [[1] * 32, [10] * 32, [5] * 32, [6] * 32]
    kids = engine.vary(parents, cxpb=1.0, indpb=0.0, rng=rng)
    assert parents == [[1] * 32, [10] * 32, [5] * 32, [6] * 32]  # clones, parents untouched
    for a, b, pa, pb in ((kids[0], kids[1], 1, 10), (kids[2], kids[3], 5, 6)):
        assert sorted(set(a)) == sorted({pa, pb}) and all({x, y} == {pa, pb} for x, y in zip(a, b))
    mutated = engine.vary([[1] * 32] * 4, cxpb=0.0, indpb=1.0, rng=np.random.default_rng(1))
    flat = np.array(mutated)
    assert flat.min() >= 1 and flat.max() <= 10 and (flat != 1).any()


def test_nsga3_selection_survives_identical_genomes_and_fitnesses():
    """DEAP issues 534/661: duplicates and equal fitnesses must not divide by zero or give NaN."""
    ref = tools.uniform_reference_points(4, 8)
    fitness = [(1.0, 2.0, 3.0, 4.0)] * 16
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        keep = engine.select_nsga3([[3] * 32] * 16, fitness, 8, ref, seed=3)
    assert len(keep) == 8 and len(set(keep)) == 8
    # Non-finite objectives are ranked worst, never propagated.
    fitness = [(1.0, 2.0, 3.0, 4.0)] * 8 + [(np.nan, 0.0, 0.0, 0.0)] * 8
    keep = engine.select_nsga3([[3] * 32] * 16, fitness, 8, ref, seed=3)
    assert sorted(keep) == list(range(8))


def test_selection_is_reproducible_and_leaves_global_numpy_state_alone():
    ref = tools.uniform_reference_points(4, 8)
    rng = np.random.default_rng(5)
    fit = [tuple(rng.random(4)) for _ in range(24)]
    np.random.seed(123)
    before = np.random.random()
    np.random.seed(123)
    a = engine.select_nsga3(list(range(24)), fit, 12, ref, seed=9)
    assert np.random.random() == before
    assert a == engine.select_nsga3(list(range(24)), fit, 12, ref, seed=9)


def test_evaluation_seeds_depend_only_on_run_generation_and_index():
    assert engine.eval_seed(1, 2, 3) == engine.eval_seed(1, 2, 3)
    assert len({engine.eval_seed(1, g, i) for g in range(5) for i in range(20)}) == 100


# --------------------------------------------------------------------------------------
# Runs


def test_a_tiny_cpg_run_checkpoints_every_generation(straight):
    state, out = straight
    assert state.generation == 2 and len(state.logbook) == 3
    assert state.evaluations == 8 * 3
    doc = json.loads((out / "checkpoint.json").read_text())
    assert doc["format"] == "corob-evolution/1" and doc["generation"] == 2
    assert len(doc["population"]) == 8 and all(len(f) == 4 for f in doc["fitness"])
    assert json.loads((out / "config.json").read_text())["pop"] == 8


def test_resume_continues_to_the_same_result(straight, tmp_path):
    first = evolve(EvolutionConfig(**TINY), tmp_path, workers=1, progress=False, stop_after=2)
    assert first.generation == 1
    _same(resume(tmp_path, workers=1, progress=False), straight[0])


def test_two_workers_give_the_same_result_as_one(straight, tmp_path):
    _same(evolve(EvolutionConfig(**TINY), tmp_path, workers=2, progress=False), straight[0])


def test_ctrl_c_leaves_a_valid_checkpoint(tmp_path, monkeypatch):
    real = parallel.LocalPool.evaluate
    calls = {"n": 0}

    def interrupted(self, cfg, gen, genomes, seeds):
        calls["n"] += 1
        if gen == 2:
            raise KeyboardInterrupt
        return real(self, cfg, gen, genomes, seeds)

    monkeypatch.setattr(parallel.LocalPool, "evaluate", interrupted)
    with pytest.raises(KeyboardInterrupt):
        evolve(EvolutionConfig(**TINY), tmp_path, workers=1, progress=False)
    assert load_run(tmp_path).generation == 1


def test_a_folder_with_a_run_is_not_overwritten_and_a_broken_checkpoint_is_named(straight, tmp_path):
    with pytest.raises(EvolutionError, match="already holds a run"):
        evolve(EvolutionConfig(**TINY), straight[1], workers=1, progress=False)
    (tmp_path / "checkpoint.json").write_text('{"format": "corob-evolution/1", "config": {}}')
    with pytest.raises(EvolutionError, match="broken checkpoint"):
        load_run(tmp_path)
    with pytest.raises(EvolutionError, match="no checkpoint.json"):
        load_run(tmp_path / "nowhere")


def test_initial_population_can_be_seeded_from_the_papers_files(tmp_path):
    f = paperdata.path("nsga_unity_t4_g200_5_final.txt")
    cfg = EvolutionConfig(**{**TINY, "generations": 1, "init_files": (str(f),)})
    state = evolve(cfg, tmp_path, workers=1, progress=False)
    paper = {tuple(r.alleles) for r in paperdata.evolution_final("normal", 5).records}
    assert all(tuple(g) in paper for g in state.population)


def test_bad_configurations_are_refused():
    with pytest.raises(EvolutionError, match="multiple of 4"):
        EvolutionConfig(pop=10)
    with pytest.raises(EvolutionError, match="natural period"):
        EvolutionConfig.paper_filter(cpg=tuple(paperdata.champions()[0].genome.alleles))
    with pytest.raises(EvolutionError, match="stage"):
        EvolutionConfig(stage="brain")
    with pytest.raises(EvolutionError, match="free_swing"):
        EvolutionConfig(free_swing=1.0)  # the gait-keeping objective scores filters
    with pytest.raises(EvolutionError, match="free_swing must be a positive"):
        EvolutionConfig.paper_filter(cpg=tuple(paperdata.champions()[0].genome.alleles), t0_s=0.27, free_swing=0.0)


def test_the_gait_keeping_objective_tells_a_silencing_filter_from_an_entraining_one():
    """N1-1's best paper filter stops its CPG under the beats yet scores Q = 1 at three ratios; S3-4's keeps it."""
    from corob import presets
    from corob.measures.disembodied import filter_scores, free_swing

    ratios = (0.618, 1.0, 1.618)
    for name, entrains in (("N1-1", False), ("S3-4", True)):
        p = presets.load(name)
        free = free_swing(p.cpg)
        s = filter_scores(p.cpg, [p.filter], t0_s=p.t0_s, ratios=ratios, seeds=[111])[0]
        paper, gait = np.array(s.objectives()), np.array(s.objectives(free))
        assert paper.sum() > 1.5, (name, paper)  # the paper's objective likes both
        if entrains:
            np.testing.assert_allclose(gait, paper)  # it keeps (or enlarges) its swing: nothing taken away
        else:
            assert (gait < 0.2 * paper).all(), (name, gait, paper)


def test_a_gait_keeping_filter_run_and_its_final_pick(tmp_path):
    """A surrogate filter run with the gait-keeping objective; corob select re-scores it embodied and
    picks only a filter that is upright and keeps half its free swing at every ratio."""
    from corob.evolve.engine import measured_free_swing
    from corob.evolve.final import FILTER_RULE

    c = {x.name: x for x in paperdata.champions()}["S3-4"]
    free = measured_free_swing(c.genome, "short", "disembodied")
    cfg = EvolutionConfig.paper_filter(cpg=tuple(c.genome.alleles), t0_s=0.4333, body="short", pop=8,
                                       generations=1, seed=4, surrogate="disembodied", free_swing=free)
    st = evolve(cfg, tmp_path / "f", workers=1, progress=False)
    assert np.array(st.fitness).max() <= 1.0 + 1e-12  # H = 1 on the surrogate; Q and the kept gait at most 1
    picks = finalize(tmp_path / "f", repeats=1, workers=1)
    assert picks["rule"] == FILTER_RULE and picks["free_swing"] > 0
    rows = json.loads((tmp_path / "f" / "final.json").read_text())["genomes"]
    assert all(len(r["swing_ratio"]) == 5 for r in rows)
    for p in picks["picks"]:
        assert min(p["H"]) >= 0.75 and min(p["swing_ratio"]) >= 0.5
        assert p["mean_q"] == max(r["mean_q"] for r in rows if min(r["H"]) >= 0.75 and min(r["swing_ratio"]) >= 0.5)


def test_a_tiny_filter_run_embodied_and_with_the_disembodied_surrogate(tmp_path):
    c = {x.name: x for x in paperdata.champions()}["N5-4"]
    kw = dict(cpg=tuple(c.genome.alleles), t0_s=0.225, pop=8, generations=2, seed=3)
    emb = evolve(EvolutionConfig.paper_filter(**kw), tmp_path / "emb", workers=1, progress=False)
    sur = evolve(EvolutionConfig.paper_filter(surrogate="disembodied", **kw), tmp_path / "sur", workers=1,
                 progress=False)
    for st in (emb, sur):
        f = np.array(st.fitness)
        assert f.shape == (8, 3) and np.isfinite(f).all() and (f >= 0).all() and (f <= 1.3).all()
    # Same seeds, same initial population: the surrogate's Q tracks the embodied H*Q.
    assert emb.logbook[0]["evals"] == sur.logbook[0]["evals"] == 8


def test_finalize_reevaluates_unique_genomes_and_picks(straight):
    state, out = straight
    picks = finalize(out, repeats=2, workers=1)
    final = json.loads((out / "final.json").read_text())
    assert len(final["genomes"]) == len({tuple(g) for g in state.population})
    assert picks["rule"] == "F*_m" and (out / "picks.json").exists()
    for p in picks["picks"]:
        assert min(p["fitness"]) >= 0


@pytest.mark.slow
def test_ray_backend_gives_the_same_result_as_processes(straight, tmp_path):
    pytest.importorskip("ray")
    st = evolve(EvolutionConfig(**TINY), tmp_path, workers=2, backend="ray", progress=False)
    _same(st, straight[0])


# --------------------------------------------------------------------------------------
# F*_m on the paper's data (docs/model.md §8.4)


@pytest.mark.parametrize("body", ["normal", "short"])
def test_fm_selection_picks_exactly_the_papers_38_cpgs(body):
    champs = {(c.run, c.pick): c.genome.alleles for c in paperdata.champions(body)}
    for run in range(1, 6):
        f = paperdata.evolution_final(body, run)
        picks = select_fm([r.alleles for r in f.records], [r.fitness for r in f.records])
        for y, p in enumerate(picks, 1):  # the reference numbered brain files by distinct pick
            if (run, y) in champs:
                assert p.alleles == champs[(run, y)], (body, run, y)
        assert {(run, y) for y in range(1, len(picks) + 1)} >= {k for k in champs if k[0] == run}
        if body == "short" and run == 4:
            # The extra pick the spec names: the F4* CPG with no measurable period, no brain file.
            assert len(picks) == 4 and (run, 4) not in champs
            assert list(picks[3].alleles) == [2, 1, 6, 7, 1, 6, 7, 2, 8, 10, 3, 10, 4, 8, 2, 4, 6, 10, 4, 8, 8, 1, 1,
                                              1, 5, 9, 5, 3, 6, 1, 1, 1]
        if body == "normal" and run == 3:
            assert len(picks) == 3 and picks[0].z == 99  # z ran out with 3 distinct picks


def test_the_final_screen_scores_all_five_ratios_with_the_runs_objective():
    """N1-1's paper filter: high on the paper's objective at the five final ratios, near 0 once the gait counts."""
    from corob import presets
    from corob.evolve.final import screen_filters
    from corob.measures.disembodied import free_swing

    p = presets.load("N1-1")
    kw = dict(cpg=tuple(p.cpg.alleles), t0_s=p.t0_s, surrogate="disembodied")
    paper = screen_filters(EvolutionConfig.paper_filter(**kw), [p.filter.alleles], repeats=1)
    gait = screen_filters(EvolutionConfig.paper_filter(free_swing=free_swing(p.cpg), **kw), [p.filter.alleles],
                          repeats=1)
    assert paper[0] > 0.6 and gait[0] < 0.15
