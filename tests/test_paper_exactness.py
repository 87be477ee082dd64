"""corob against the paper's own numbers (docs/model.md §6, 8): periods, gaits and the worked examples.

The paper's periods were measured in Unity with a body, ours disembodied; docs/model.md §8.6 and the
data README say the walking period is almost always the CPG's own.  So these are thresholds
on agreement, plus exact equality for the three worked examples of docs/model.md §8.7.
"""

from __future__ import annotations

import numpy as np
import pytest

from corob import units
from corob.measures import analysis
from corob.measures.disembodied import cpg_properties
from corob.paper import data as paperdata

# docs/model.md §8.7: the worked examples and their recorded T0 (the reference's one-step-short lag).
WORKED = {
    "N1-1": ([3, 9, 4, 1, 7, 7, 4, 4, 10, 10, 3, 10, 1, 1, 8, 2, 1, 10, 2, 10, 10, 9, 5, 7, 9, 8, 9, 9, 6, 8, 9, 1],
             5.12, 32),
    "N5-4": ([2, 7, 5, 2, 3, 3, 4, 4, 10, 10, 3, 3, 10, 8, 10, 10, 10, 10, 1, 4, 10, 8, 3, 7, 7, 10, 4, 7, 4, 8, 9, 2],
             4.16, 26),
    "S3-4": ([1, 10, 1, 2, 8, 5, 5, 3, 10, 10, 5, 9, 8, 8, 9, 6, 4, 9, 1, 2, 8, 8, 5, 9, 10, 7, 2, 10, 2, 1, 1, 2],
             8.16, 51),
}

# Tuple columns of cpg_*alldata_5runs_*.txt (docs/model.md §8.3).
PERIOD, PERIOD2, HEIGHT, HEIGHT2, CORRMAX, CORRIND = 6, 7, 8, 9, 12, 14


@pytest.fixture(scope="module")
def champions():
    return {c.name: c for c in paperdata.champions()}


@pytest.fixture(scope="module")
def worked_properties(champions):
    return dict(zip(WORKED, cpg_properties([champions[n].genome for n in WORKED])))


def test_there_are_38_champions(champions):
    assert len(champions) == 38
    assert "N3-4" not in champions and "S4-4" not in champions


@pytest.mark.parametrize("name", list(WORKED))
def test_worked_example_is_the_champion(champions, name):
    genome, t0_cu, t0_steps = WORKED[name]
    c = champions[name]
    assert list(c.genome.alleles) == genome
    assert c.base_period_s == pytest.approx(t0_cu / 19.2, rel=1e-12)
    assert round(units.s_to_steps(c.base_period_s)) == t0_steps
    assert units.cu_to_steps(t0_cu) == pytest.approx(t0_steps)


@pytest.mark.parametrize("name", list(WORKED))
def test_disembodied_period_is_recorded_t0_plus_one(champions, worked_properties, name):
    _, _, t0_steps = WORKED[name]
    p = worked_properties[name]
    assert p.period_steps == t0_steps + 1  # 32 -> 33, 26 -> 27, 51 -> 52: docs/model.md §6.1's off-by-one
    assert analysis.reference_period_steps(p.period_steps) == t0_steps
    assert p.period_s == pytest.approx(units.steps_to_s(t0_steps + 1))
    ref_s = units.steps_to_s(analysis.reference_period_steps(p.period_steps))
    assert ref_s == pytest.approx(champions[name].base_period_s, abs=1e-9)


def test_most_champions_match_their_header_period(champions):
    # 36 of 38 headers equal the notilt Unity period (docs/model.md §8.6); disembodied, 33 match exactly.
    names = sorted(champions)
    props = cpg_properties([champions[n].genome for n in names])
    match = [analysis.reference_period_steps(p.period_steps) == round(units.s_to_steps(champions[n].base_period_s))
             for n, p in zip(names, props)]
    assert sum(match) >= 33


@pytest.fixture(scope="module", params=["normal", "short"])
def notilt_upright(request):
    """(body, records with height > 0.75, disembodied true periods in steps)."""
    f = paperdata.cpg_alldata(request.param, "notilt")
    recs = [r for r in f.records if r.fitness[HEIGHT] > 0.75]
    props = cpg_properties([r.alleles for r in recs])
    return request.param, recs, np.array([p.period_steps for p in props])


def test_disembodied_periods_match_the_unity_periods(notilt_upright):
    body, recs, ours = notilt_upright
    denominator, at_least = {"normal": (271, 260), "short": (334, 290)}[body]
    assert len(recs) == denominator
    recorded = np.array([round(r.fitness[PERIOD] / units.STEP_S) for r in recs])
    agree = analysis.reference_period_steps(ours) == recorded
    assert agree.sum() >= at_least, f"{body}: {agree.sum()} of {len(recs)}"


def test_recorded_periods_are_whole_steps():
    # docs/model.md §6.1: every recorded period is a multiple of 1/120 s.
    for body in ("normal", "short"):
        periods = np.array([r.fitness[PERIOD] for r in paperdata.cpg_alldata(body, "notilt").records])
        np.testing.assert_allclose(periods / units.STEP_S, np.round(periods / units.STEP_S), atol=1e-6)


def test_gait_counts_of_the_upright_cpgs():
    labels, upright = [], {}
    for body in ("normal", "short"):
        recs = paperdata.cpg_alldata(body, "forward").records
        up = [r.fitness for r in recs
              if r.fitness[HEIGHT] > 0.75 and r.fitness[HEIGHT2] > 0.75 and r.fitness[PERIOD] > 0]
        upright[body] = len(up)
        labels.extend(analysis.gait_labels([x[CORRMAX] for x in up], [x[CORRIND] for x in up]))
    assert upright == {"normal": 171, "short": 249}
    counts = {g: labels.count(g) for g in analysis.GAITS}
    assert counts == {"walk": 83, "trot": 310, "pace": 10, "bound": 17}
