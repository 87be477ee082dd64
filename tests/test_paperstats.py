"""Tests for corob.paper.stats: the paper's statistics reproduced from its shipped data.

Counts and best-filter scores are the published ones (docs/model.md §6.3, 8.6, 10 item 2).  The model
coefficients are pinned to what this code fits, so a change in the data path or the
definitions shows up; their signs are checked against what the fits say in the notebook.
"""

from __future__ import annotations

import json
import math
import sys
import warnings

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("statsmodels")

from corob.paper import stats as ps  # noqa: E402

# docs/model.md §8.6: best filter's mean Q over the 5 ratios (None: no filter with every H >= 0.75).
BEST_MEAN_Q = {
    "N1-1": 0.754, "N1-2": 0.587, "N1-3": 0.588, "N1-4": 0.754, "N2-1": 0.684, "N2-2": 0.613, "N2-3": 0.487,
    "N2-4": 0.485, "N3-1": 0.733, "N3-2": 0.667, "N3-3": 0.562, "N4-1": 0.566, "N4-2": 0.606, "N4-3": 0.603,
    "N4-4": 0.652, "N5-1": 0.613, "N5-2": 0.759, "N5-3": 0.584, "N5-4": 0.584,
    "S1-1": 0.514, "S1-2": 0.587, "S1-3": 0.490, "S1-4": 0.527, "S2-1": 0.657, "S2-2": 0.498, "S2-3": 0.663,
    "S2-4": 0.681, "S3-1": None, "S3-2": 0.584, "S3-3": 0.601, "S3-4": 0.721, "S4-1": 0.633, "S4-2": 0.810,
    "S4-3": 0.575, "S5-1": 0.595, "S5-2": 0.745, "S5-3": 0.558, "S5-4": 0.847,
}
# docs/model.md §8.6: T0 in CPG steps from each brain file's header.
T0_STEPS = {
    "N1-1": 32, "N1-2": 45, "N1-3": 36, "N1-4": 31, "N2-1": 42, "N2-2": 45, "N2-3": 63, "N2-4": 57, "N3-1": 28,
    "N3-2": 25, "N3-3": 28, "N4-1": 38, "N4-2": 37, "N4-3": 28, "N4-4": 28, "N5-1": 27, "N5-2": 34, "N5-3": 26,
    "N5-4": 26, "S1-1": 46, "S1-2": 31, "S1-3": 73, "S1-4": 60, "S2-1": 27, "S2-2": 31, "S2-3": 42, "S2-4": 43,
    "S3-1": 27, "S3-2": 26, "S3-3": 53, "S3-4": 51, "S4-1": 29, "S4-2": 42, "S4-3": 29, "S5-1": 26, "S5-2": 30,
    "S5-3": 25, "S5-4": 58,
}

# Fixed effects (coef, se) as fitted by mixed_model on the correctly labelled upright CPGs.
MIXED = {
    "all": {
        "Intercept": (-0.2792282488540114, 1.888665082925747),
        "diffperiod": (-2.74339024806312, 5.650128430993272),
        "diffcorr": (-13.205089570890328, 3.7250929685683407),
        "sumcorr": (-3.4406083453293808, 0.6288928836050691),
        "sumperiod": (8.011939168674157, 1.815088071750748),
    },
    "normal": {
        "Intercept": (-0.6902064340377039, 2.8450933106164364),
        "diffperiod": (-64.3990425968317, 23.70331587952577),
        "diffcorr": (-31.229951264045752, 9.449198691998557),
        "sumcorr": (1.3943243840643507, 1.0913230739924211),
        "sumperiod": (4.3509069689941136, 4.034567221459167),
    },
    "short": {
        "Intercept": (1.128015174834828, 1.6544732008509517),
        "diffperiod": (-1.7050933529154013, 6.0005881764914575),
        "diffcorr": (-9.309021613339224, 4.294578567736595),
        "sumcorr": (-5.694829861685756, 0.7030117630926911),
        "sumperiod": (5.149165833675107, 1.8921080669413393),
    },
}
# The interaction model needs a derivative-free optimiser; its likelihood is flat enough that
# optimisers agree to ~1e-4 only, so it is pinned more loosely.
INTERACTION = {
    "diffperiod": -58.80727392196585, "diffcorr": -28.710842412302718, "sumcorr": 1.1232986149326745,
    "sumperiod": 6.911415063950283, "short": 2.4847943063532787, "diffperiod:short": 58.08159288897038,
    "diffcorr:short": 17.758239797586427, "sumcorr:short": -6.5679518361519476,
    "sumperiod:short": -0.9692140075387449,
}
OLS = {"Intercept": 0.5929369453909944, "diffperiod": -0.4518267337536279, "diffcorr": -0.010304454071943995,
       "short": 0.017503338401919935, "corrmax": 0.05706440064593697}


@pytest.fixture(scope="module")
def upright():
    return ps.upright_frame()


@pytest.fixture(scope="module")
def models(upright):
    return ps.mixed_models(upright)


@pytest.fixture(scope="module")
def champs():
    return ps.champion_table()


def test_import_needs_neither_pandas_nor_statsmodels():
    import subprocess

    code = ("import sys, corob.paper.stats; "
            "print(int('pandas' in sys.modules), int('statsmodels' in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["0", "0"]


# --- CPG data, upright filter, gaits -----------------------------------------------------


def test_alldata_frames():
    n = ps.alldata_frame("normal")
    s = ps.alldata_frame("short")
    assert (len(n), len(s)) == (348, 362)
    assert set(n.run) == set(s.run) == {1, 2, 3, 4, 5}
    assert n.alleles.map(len).eq(32).all()
    assert n.alleles.is_unique and s.alleles.is_unique
    np.testing.assert_allclose(n.diffperiod, n.period2 - n.period)
    np.testing.assert_allclose(s.sumcorr, s.corrmax + s.corrmax2)
    with pytest.raises(ValueError, match="unknown body"):
        ps.alldata_frame("tall")


def test_upright_counts(upright):
    assert len(upright) == 420
    assert upright.groupby("body").size().to_dict() == {"normal": 171, "short": 249}
    assert (upright.height > 0.75).all() and (upright.height2 > 0.75).all() and (upright.period > 0).all()
    assert upright.replicate.nunique() == 10


def test_gait_counts(upright):
    c = ps.gait_counts(upright)
    assert c.loc["all", ["walk", "trot", "pace", "bound"]].tolist() == [83, 310, 10, 17]
    assert c.loc["normal", ["walk", "trot", "pace", "bound"]].tolist() == [10, 151, 10, 0]
    assert c.loc["short", ["walk", "trot", "pace", "bound"]].tolist() == [73, 159, 0, 17]
    # docs/model.md §10 item 2: short 29.3 % walk and 6.8 % bound; normal 5.8 % walk, 5.8 % pace, 0 % bound.
    assert round(c.loc["short", "walk_%"], 1) == 29.3 and round(c.loc["short", "bound_%"], 1) == 6.8
    assert round(c.loc["normal", "walk_%"], 1) == 5.8 and round(c.loc["normal", "pace_%"], 1) == 5.8
    assert c.loc["normal", "bound_%"] == 0.0
    assert [round(c.loc["all", f"{g}_%"], 1) for g in ("walk", "trot", "pace", "bound")] == [19.8, 73.8, 2.4, 4.0]


def test_paper_labels_swap_bodies_not_data(upright):
    p = ps.upright_frame(labels="paper")
    c = ps.gait_counts(p)
    assert c.loc["normal", "n"] == 249 and round(c.loc["normal", "walk_%"], 1) == 29.3
    assert c.loc["short", "n"] == 171 and c.loc["short", "bound"] == 0
    assert (p.F3.to_numpy() == upright.F3.to_numpy()).all()
    assert (p.short == 1 - upright.short).all()
    with pytest.raises(ValueError, match="labels"):
        ps.upright_frame(labels="swapped")


def test_label_evidence_ties_cpg_alldata_to_normal_runs():
    ev = ps.label_evidence()
    assert ev.loc["cpg_alldata"].tolist() == [348, 348, 0, 348]
    assert ev.loc["cpg_short_alldata"].tolist() == [362, 0, 362, 362]


# --- mixed models ------------------------------------------------------------------------


@pytest.mark.parametrize("key", ["all", "normal", "short"])
def test_mixed_model_coefficients(models, key):
    m = models[key]
    assert m["converged"]
    assert m["n"] == {"all": 420, "normal": 171, "short": 249}[key]
    assert m["n_groups"] == {"all": 10, "normal": 5, "short": 5}[key]
    for term, (coef, se) in MIXED[key].items():
        got = m["params"][term]
        assert got["coef"] == pytest.approx(coef, rel=1e-6, abs=1e-9), term
        assert got["se"] == pytest.approx(se, rel=1e-6), term
        assert got["z"] == pytest.approx(got["coef"] / got["se"], rel=1e-9)
        assert 0.0 <= got["p"] <= 1.0


def test_mixed_model_signs(models):
    # F3 rises when the inter-limb correlation falls with the drive, in both robots (p < 0.05).
    for key in ("all", "normal", "short"):
        d = models[key]["params"]["diffcorr"]
        assert d["coef"] < 0 and d["p"] < 0.05
    # A period shortening with the drive goes with a high F3 in the normal robot only.
    assert models["normal"]["params"]["diffperiod"]["coef"] < 0 and models["normal"]["params"]["diffperiod"]["p"] < 0.01
    assert models["short"]["params"]["diffperiod"]["p"] > 0.5
    # Strongly coupled legs go with a low F3 in the short robot only.
    assert models["short"]["params"]["sumcorr"]["z"] < -8 and models["normal"]["params"]["sumcorr"]["p"] > 0.1


def test_interaction_model(models):
    m = models["interaction"]
    assert m["converged"] and m["n"] == 420
    for term, coef in INTERACTION.items():
        assert m["params"][term]["coef"] == pytest.approx(coef, rel=1e-3), term
    # Main effects are the normal robot's (short = 0); they agree with its own fit in sign.
    assert m["params"]["diffperiod"]["coef"] < 0 and m["params"]["sumcorr:short"]["z"] < -4


def test_paper_convention_exchanges_the_per_body_fits(models):
    pm = ps.mixed_models(ps.upright_frame(labels="paper"))
    for a, b in (("normal", "short"), ("short", "normal")):
        for term in MIXED[a]:
            assert pm[a]["params"][term]["coef"] == pytest.approx(models[b]["params"][term]["coef"], rel=1e-9)
    for term in MIXED["all"]:
        assert pm["all"]["params"][term]["coef"] == pytest.approx(models["all"]["params"][term]["coef"], rel=1e-9)


def test_params_frame(models):
    f = ps.params_frame(models["all"])
    assert list(f.columns) == ["coef", "se", "z", "p"]
    assert list(f.index) == ["Intercept", "diffperiod", "diffcorr", "sumcorr", "sumperiod"]


# --- filters, period flexibility ---------------------------------------------------------


def _grid(t05, t07):
    g = np.zeros((21, 9))
    g[10, 4], g[14, 4] = t05, t07
    return g


@pytest.mark.parametrize("t05, t07, want", [
    (0.25, 0.30, 0.25),      # plain slope: 0.05 s over 0.2 drive
    (0.30, 0.30, 0.0),
    (0.40, 0.20, 0.0),       # -50 %: T(0.7) doubled -> 0.40
    (0.40, 0.22, 0.2),       # doubled -> 0.44
    (0.20, 0.40, 0.0),       # +100 %: T(0.7) halved -> 0.20
    (0.20, 0.35, 0.75),      # +75 %: below the 80 % limit, kept
    (0.0, 0.3, 0.0),         # no period at I = 0.5: the script's 0
])
def test_period_flexibility(t05, t07, want):
    assert ps.period_flexibility(_grid(t05, t07)) == pytest.approx(want, abs=1e-12)


def test_period_flexibility_no_period_and_shape():
    assert math.isnan(ps.period_flexibility(_grid(0.0, 0.3), no_period=math.nan))
    with pytest.raises(ValueError, match="shape"):
        ps.period_flexibility(np.zeros((9, 21)))


class _Rec:
    def __init__(self, fitness, alleles=(1,) * 62):
        self.fitness, self.alleles = fitness, alleles


def test_best_filter_rule():
    recs = [_Rec((0.9, 0.2, 0.9, 0.3)), _Rec((0.8, 0.5, 0.76, 0.6)), _Rec((0.74, 1.0, 0.99, 1.0))]  # ascending mean Q
    bf = ps.best_filter(recs)  # the last row has an H below 0.75: the one before it wins
    assert bf["rank_from_end"] == 2 and bf["mean_q"] == pytest.approx(0.55) and bf["mean_h"] == pytest.approx(0.78)
    assert ps.best_filter([_Rec((0.5, 1.0))]) is None


def test_champion_best_filter_scores(champs):
    assert len(champs) == 38 and champs.name.is_unique
    got = champs.set_index("name")
    assert set(got.index) == set(BEST_MEAN_Q)
    for name, q in BEST_MEAN_Q.items():
        if q is None:
            assert math.isnan(got.loc[name, "brainscore"]), name
        else:
            assert round(got.loc[name, "brainscore"], 3) == q, name
            assert got.loc[name, "brainheight"] >= 0.75
    assert got.loc["N1-1", "brainscore"] == pytest.approx(0.754, abs=5e-4)
    assert got.loc["S5-4", "brainscore"] == pytest.approx(0.847, abs=5e-4)


def test_champion_grid_measures(champs):
    got = champs.set_index("name")
    steps = (got.base_period_s * 120).round().astype(int)  # 120 CPG steps per second
    assert steps.to_dict() == T0_STEPS
    # docs/model.md §8.6: the header T0 equals grid cell [10, 4] for all but N2-4 and N4-4.
    differ = sorted(got.index[~np.isclose(got.base_period_s, got.T05)])
    assert differ == ["N2-4", "N4-4"]
    assert got.loc["N2-4", "diffperiod"] == 0.0 and got.loc["N2-4", "T05"] == 0.0
    # S4-2: T halves from 0.35 to 0.175 s; undone, so no slope.
    assert got.loc["S4-2", "T07"] == pytest.approx(0.175) and got.loc["S4-2", "diffperiod"] == pytest.approx(0.0)
    assert got.loc["S3-4", "diffperiod"] == pytest.approx(got.diffperiod.min())


def test_filter_ols(champs):
    o = ps.filter_ols(champs)
    assert o["n"] == 37
    for term, coef in OLS.items():
        assert o["params"][term]["coef"] == pytest.approx(coef, rel=1e-6), term
    assert o["params"]["diffperiod"]["coef"] < 0 and o["params"]["diffperiod"]["p"] < 0.05
    assert all(o["params"][t]["p"] > 0.3 for t in ("diffcorr", "short", "corrmax"))
    assert ps.filter_ols(ps.champion_table(no_period=math.nan))["n"] == 36


# --- corob's own runs --------------------------------------------------------------------


def test_corob_runs_empty(tmp_path):
    assert ps.corob_runs(tmp_path / "missing") == []
    (tmp_path / "not-a-run").mkdir()
    assert ps.corob_runs(tmp_path) == []


def test_corob_runs_checkpoint_and_final(tmp_path):
    from corob.evolve import EvolutionConfig, RunState

    g1, g2 = [1] * 32, [2] * 32
    state = RunState(config=EvolutionConfig(body="short", pop=4, generations=10), generation=3,
                     population=[g1, g1, g2, g2], fitness=[[1, 2, 3, 4], [1, 2, 3, 4], [5, 6, 7, 8], [5, 6, 7, 8]],
                     seeds=[0, 1, 2, 3])
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "checkpoint.json").write_text(json.dumps(state.to_json()))
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "final.json").write_text(json.dumps({"stage": "cpg", "body": "normal", "generation": 200,
        "genomes": [{"alleles": g1, "fitness": [0, 1, 2, 3], "period_s": 0.25, "corrmax": 0.8, "gait": "trot"}]}))
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "checkpoint.json").write_text("{broken")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        runs = ps.corob_runs(tmp_path)
    assert any("skipped" in str(w.message) for w in caught)
    assert [r["name"] for r in runs] == ["a", "b"]
    a, b = runs
    assert (a["source"], a["body"], a["generation"], a["generations"]) == ("checkpoint", "short", 3, 10)
    assert [g["alleles"] for g in a["genomes"]] == [tuple(g1), tuple(g2)] and a["genomes"][1]["fitness"][2] == 7
    assert a["genomes"][0]["gait"] is None
    assert (b["source"], b["body"], b["generation"]) == ("final", "normal", 200)
    assert b["genomes"][0]["gait"] == "trot" and b["genomes"][0]["period_s"] == 0.25
