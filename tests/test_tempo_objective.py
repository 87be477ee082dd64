"""The broad-tempo filter objective (evolve filter --objective tempo): fresh ratios per generation, pick by coverage."""

from __future__ import annotations

import json

import pytest

from corob import presets
from corob.evolve import EvolutionConfig, evolve, load_run
from corob.evolve.engine import EvolutionError, generation_ratios, tempo_range
from corob.evolve.final import TEMPO_RULE, finalize, tempo_rank


@pytest.fixture(scope="module")
def default():
    return presets.load("cpg-normal-seeded-m4")


def _cfg(p, **kw):
    return EvolutionConfig.paper_filter(cpg=tuple(p.cpg.alleles), t0_s=p.t0_s, body=p.body, surrogate="disembodied",
                                        free_swing=1.0, tempo=True, **kw)


def test_each_generation_draws_its_own_ratios_across_both_tempo_ranges(default):
    cfg = _cfg(default, seed=3)
    lo, hi = tempo_range(default.t0_s)
    assert lo == 0.5 and hi == pytest.approx(1 / default.t0_s)  # 60 BPM is 4.3 x this T0
    draws = [generation_ratios(cfg, g) for g in range(6)]
    assert len(set(draws)) == 6 and draws == [generation_ratios(cfg, g) for g in range(6)]  # fresh, and seeded
    for d in draws:
        assert lo <= d[0] < d[1] < d[2] <= hi  # one in each third of the range
    assert generation_ratios(_cfg(default, seed=4), 1) != draws[1]
    plain = EvolutionConfig.paper_filter(cpg=tuple(default.cpg.alleles), t0_s=default.t0_s)
    assert generation_ratios(plain, 5) == (0.618, 1.0, 1.618)  # the gait and paper objectives are unchanged
    with pytest.raises(EvolutionError, match="broad-tempo objective .* filter stage only"):
        EvolutionConfig(tempo=True)


def test_a_tiny_tempo_run_evolves_resumes_and_picks_by_coverage(tmp_path, default):
    out = tmp_path / "ftempo"
    evolve(_cfg(default, pop=8, generations=2, seed=1, init_files=()), out, workers=1, progress=False)
    st = load_run(out)
    assert st.config.tempo and st.generation == 1 and len(st.fitness) == 8
    assert json.loads((out / "config.json").read_text())["tempo"] is True
    picks = finalize(out, repeats=1, workers=1, top=1)
    row = json.loads((out / "final.json").read_text())["genomes"][0]
    assert set(row["coverage"]) == {"ratio", "bpm"} and 0 <= row["coverage"]["ratio"] <= 1
    assert picks["rule"] == TEMPO_RULE
    qualifies = min(row["H"]) > 0.75 and min(row["swing_ratio"]) >= 0.5
    assert (picks["picks"] == [row]) == qualifies and tempo_rank(row)[0] == min(row["coverage"].values())
