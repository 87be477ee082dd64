"""The paper's analyses of its own data: upright filter, gaits, mixed models, filter scores.

Pure functions over the shipped data (:mod:`corob.paper.data`, docs/model.md §8) that return
pandas DataFrames or plain dicts, so that ``notebooks/04_paper_analysis.ipynb`` stays thin
and its numbers are tested (``tests/test_paperstats.py``).  The definitions follow the
authors' analysis script ``paper2_results1`` as docs/model.md sections 5, 6.3, 6.4 and 10 describe it:

* Upright (docs/model.md §6.3): height > 0.75 at I_DC = 0.5 and at I_DC = 1, and period > 0, from
  ``cpg_{,short_}alldata_5runs_forward.txt``.
* Gait (docs/model.md §6.3): :func:`corob.measures.analysis.gait_labels` of (corrmax, corrind) at I_DC = 0.5.
* Mixed model of F3 (docs/model.md §6.4): ``F3 ~ diffperiod + diffcorr + sumcorr + sumperiod`` with the
  evolution run (replicate) as random intercept; the predictors are defined once, in
  :func:`add_predictors`.
* The morphology label swap (docs/model.md §10 item 2): ``labels="paper"`` reproduces the script's
  swapped labels; ``labels="correct"`` (the default) is right, because the genome sets of
  ``cpg_alldata`` are those of the normal robot's evolution runs (docs/model.md §8.3).
* Filter score and period flexibility (docs/model.md §5, 6.4; Fig 5B): :func:`best_filter`,
  :func:`period_flexibility`, :func:`champion_table`, :func:`filter_ols`.

pandas and statsmodels belong to the ``notebooks`` extra: they are imported inside the
functions, so ``import corob.paper.stats`` needs neither.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from corob.errors import UserError
from corob.measures import analysis
from corob.model.genome import read_genome_file, read_grid
from corob.paper import data as paperdata

__all__ = [
    "ALLDATA_COLUMNS",
    "BODIES",
    "UPRIGHT_HEIGHT",
    "MIXED_FORMULA",
    "PAPER_MIXED_FORMULA",
    "OLS_TERMS",
    "alldata_frame",
    "add_predictors",
    "upright_mask",
    "upright_frame",
    "swap_labels",
    "gait_counts",
    "label_evidence",
    "mixed_model",
    "params_frame",
    "mixed_models",
    "period_flexibility",
    "best_filter",
    "champion_table",
    "filter_ols",
    "corob_runs",
]

#: The 17 values after each genome in ``cpg_*alldata*`` (docs/model.md §8.3); suffix 2: I_DC = 1, else 0.5.
ALLDATA_COLUMNS: tuple[str, ...] = (
    "F1", "F2", "F3", "F4", "dist", "dist2", "period", "period2", "height", "height2",
    "tilt", "tilt2", "corrmax", "corrmax2", "corrind", "corrind2", "run",
)
BODIES: tuple[str, ...] = ("normal", "short")
#: Normalised height both constant-drive runs must exceed to count as upright (docs/model.md §6.3).
UPRIGHT_HEIGHT = analysis.UPRIGHT_H
#: The per-morphology (and pooled) mixed model of docs/model.md §6.4; groups = replicate.
MIXED_FORMULA = "F3 ~ diffperiod + diffcorr + sumcorr + sumperiod"
#: The script's pooled model with morphology interactions (``short`` = 1 for the short robot).
PAPER_MIXED_FORMULA = "F3 ~ (diffperiod + diffcorr + sumcorr + sumperiod) * short"
#: Regressors of the Fig 5B OLS fit, in order (docs/model.md §6.4).
OLS_TERMS: tuple[str, ...] = ("Intercept", "diffperiod", "diffcorr", "short", "corrmax")

# Grid cells (docs/model.md §8.5): rows I_DC = 0, 0.05, ..., 1; column 4 is theta_C = 0.
_ROW_I05, _ROW_I07, _COL_THETA0 = 10, 14, 4
_DI = 0.2  # I_DC step between the two rows
_FALLBACK_METHODS = ("powell", "nm")
_GRID_PREFIX = {"normal": "unity", "short": "unityshort"}


def _pd():
    try:
        import pandas as pd
    except ImportError as e:  # pragma: no cover - the notebooks extra is missing
        raise ImportError("corob.paper.stats needs pandas: pip install 'corob[notebooks]'") from e
    return pd


def _check_body(body: str) -> None:
    if body not in BODIES:
        raise UserError(f"unknown body {body!r}; valid: {', '.join(BODIES)}")


# ---------------------------------------------------------------------------------------
# CPG data, upright filter, gaits (docs/model.md §6.3, 8.3)


def add_predictors(df):
    """Add the mixed model's predictors to a frame with period(2) and corrmax(2); returns a copy.

    diffperiod = period2 - period (s), sumperiod = period + period2 (s),
    diffcorr = corrmax2 - corrmax, sumcorr = corrmax + corrmax2, where suffix 2 is I_DC = 1
    and no suffix I_DC = 0.5 (theta_C = 0.016).  These are the script's definitions (docs/model.md §6.4).
    """
    out = df.copy()
    out["diffperiod"] = out["period2"] - out["period"]
    out["sumperiod"] = out["period"] + out["period2"]
    out["diffcorr"] = out["corrmax2"] - out["corrmax"]
    out["sumcorr"] = out["corrmax"] + out["corrmax2"]
    return out


def alldata_frame(body: str, tilt: str = "forward"):
    """Every unique final CPG of one body's five runs, one row each (docs/model.md §8.3).

    Columns: :data:`ALLDATA_COLUMNS` (``run`` as int 1..5), ``alleles`` (tuple of 32),
    ``body``, ``short`` (0/1), ``replicate`` (``'normal-1'`` .. ``'short-5'``: the two bodies'
    runs are different replicates), ``gait`` (at I_DC = 0.5), ``gait2`` (at I_DC = 1) and the
    predictors of :func:`add_predictors`.  348 rows for normal, 362 for short.
    """
    pd = _pd()
    _check_body(body)
    f = paperdata.cpg_alldata(body, tilt)
    rows = []
    for r in f.records:
        if len(r.fitness) != len(ALLDATA_COLUMNS):
            raise UserError(f"{f.path}:{r.line}: expected {len(ALLDATA_COLUMNS)} values, got {len(r.fitness)}")
        rows.append(r.fitness)
    df = pd.DataFrame(rows, columns=list(ALLDATA_COLUMNS))
    df["run"] = df["run"].astype(int)
    df.insert(0, "alleles", [tuple(r.alleles) for r in f.records])
    df["body"] = body
    df["short"] = int(body == "short")
    df["replicate"] = [f"{body}-{k}" for k in df["run"]]
    df["gait"] = analysis.gait_labels(df["corrmax"].to_numpy(), df["corrind"].to_numpy())
    df["gait2"] = analysis.gait_labels(df["corrmax2"].to_numpy(), df["corrind2"].to_numpy())
    return add_predictors(df)


def upright_mask(df, threshold: float = UPRIGHT_HEIGHT):
    """Boolean Series: height > threshold and height2 > threshold and period > 0 (docs/model.md §6.3)."""
    return (df["height"] > threshold) & (df["height2"] > threshold) & (df["period"] > 0)


def swap_labels(df):
    """The frame with morphology labels as ``paper2_results1`` assigned them (docs/model.md §10 item 2).

    The script read ``cpg_short_alldata`` as its "normal" file and ``cpg_alldata`` as its
    "short" one, so ``body``, ``short`` and ``replicate`` are exchanged; the data are not.
    """
    out = df.copy()
    other = {"normal": "short", "short": "normal"}
    out["body"] = out["body"].map(other)
    out["short"] = 1 - out["short"]
    out["replicate"] = [f"{b}-{k}" for b, k in zip(out["body"], out["run"])]
    return out


def upright_frame(tilt: str = "forward", labels: str = "correct"):
    """The upright CPGs of both bodies, normal first (171 + 249 = 420 rows for ``forward``).

    ``labels="correct"``: each file under its true body; ``"paper"``: as the authors' script
    labelled them (:func:`swap_labels`).
    """
    pd = _pd()
    if labels not in ("correct", "paper"):
        raise UserError(f"labels must be 'correct' or 'paper', got {labels!r}")
    parts = []
    for body in BODIES:
        d = alldata_frame(body, tilt)
        parts.append(d[upright_mask(d)])
    df = pd.concat(parts, ignore_index=True)
    return swap_labels(df) if labels == "paper" else df


def gait_counts(df, by: str | None = "body", gait_col: str = "gait"):
    """Gait counts and percentages, one row per group (and ``'all'``), columns walk..bound.

    Returns a DataFrame indexed by group with columns ``n``, ``walk``, ``trot``, ``pace``,
    ``bound`` (counts) and ``walk_%`` .. ``bound_%`` (percent of the group's ``n``).
    """
    pd = _pd()
    groups = [("all", df)] if by is None else [(k, g) for k, g in df.groupby(by, sort=False)] + [("all", df)]
    rows = {}
    for k, g in groups:
        c = g[gait_col].value_counts()
        row = {"n": len(g)}
        row.update({gt: int(c.get(gt, 0)) for gt in analysis.GAITS})
        row.update({f"{gt}_%": 100.0 * row[gt] / len(g) if len(g) else math.nan for gt in analysis.GAITS})
        rows[k] = row
    return pd.DataFrame.from_dict(rows, orient="index")


def label_evidence():
    """Which body's evolution runs each ``cpg_*alldata`` file's genomes come from (docs/model.md §8.3).

    Returns a DataFrame indexed by file (``cpg_alldata``, ``cpg_short_alldata``) with columns
    ``genomes`` (unique genomes in the file), ``in_normal_runs`` and ``in_short_runs`` (how many
    of them are in the unique final populations of ``nsga_unity_t4_g200_*`` and
    ``nsga_unityshort_t4_g200_*``) and ``same_run`` (how many sit in the run their ``run``
    column names, among the matching body's runs).
    """
    pd = _pd()
    pops = {b: {k: {tuple(r.alleles) for r in paperdata.evolution_final(b, k).records} for k in range(1, 6)}
            for b in BODIES}
    union = {b: set().union(*pops[b].values()) for b in BODIES}
    rows = {}
    for body, name in (("normal", "cpg_alldata"), ("short", "cpg_short_alldata")):
        d = alldata_frame(body)
        g = list(d["alleles"])
        rows[name] = {"genomes": len(set(g)),
                      "in_normal_runs": sum(a in union["normal"] for a in set(g)),
                      "in_short_runs": sum(a in union["short"] for a in set(g)),
                      "same_run": int(sum(a in pops[body][k] for a, k in zip(g, d["run"])))}
    return pd.DataFrame.from_dict(rows, orient="index")


# ---------------------------------------------------------------------------------------
# Mixed model of F3 (docs/model.md §6.4)


def mixed_model(df, formula: str = MIXED_FORMULA, group: str = "replicate", reml: bool = True) -> dict:
    """Fit a linear mixed model with a random intercept per ``group``; results as a plain dict.

    statsmodels ``smf.mixedlm(formula, df, groups=df[group]).fit(reml=reml)``, as the paper.
    When statsmodels' default optimiser does not converge, the fit is repeated with the
    derivative-free ``powell`` and then ``nm`` methods (``method`` says which one was kept).
    Returns ``{"formula", "n", "n_groups", "params": {term: {"coef", "se", "z", "p"}},
    "group_var", "scale", "llf", "converged", "method", "warnings"}``; ``group_var`` is the
    variance of the random intercept, ``scale`` the residual variance.  Centring the predictors, as the script
    did for its per-morphology fits, moves only the intercept.
    """
    import statsmodels.formula.api as smf

    model = smf.mixedlm(formula, df, groups=df[group])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fit, method = model.fit(reml=reml), "default"
        for alt in _FALLBACK_METHODS:  # statsmodels' gradient methods fail on some fits
            if fit.converged:
                break
            fit, method = model.fit(reml=reml, method=alt, maxiter=5000), alt
    fixed = fit.fe_params.index
    params = {t: {"coef": float(fit.fe_params[t]), "se": float(fit.bse_fe[t]), "z": float(fit.tvalues[t]),
                  "p": float(fit.pvalues[t])} for t in fixed}
    return {"formula": formula, "n": int(fit.nobs), "n_groups": int(len(fit.model.group_labels)), "params": params,
            "group_var": float(fit.cov_re.iloc[0, 0]), "scale": float(fit.scale), "llf": float(fit.llf),
            "converged": bool(fit.converged), "method": method,
            "warnings": sorted({str(w.message) for w in caught})}


def params_frame(result: dict):
    """The ``params`` of a :func:`mixed_model` or :func:`filter_ols` result as a DataFrame (one row a term)."""
    pd = _pd()
    return pd.DataFrame.from_dict(result["params"], orient="index")


def mixed_models(df) -> dict:
    """The paper's F3 models on an upright frame: ``{"all", "interaction", <body>...}``.

    ``all``: :data:`MIXED_FORMULA` on both bodies pooled (10 replicates); ``interaction``:
    :data:`PAPER_MIXED_FORMULA` (the script's pooled model; its main effects belong to the
    body labelled ``short = 0``); one entry per body label present: that body alone (5 replicates).
    """
    out = {"all": mixed_model(df), "interaction": mixed_model(df, PAPER_MIXED_FORMULA)}
    for body in BODIES:
        sub = df[df["body"] == body]
        if len(sub):
            out[body] = mixed_model(sub)
    return out


# ---------------------------------------------------------------------------------------
# Filters of the 38 champions (docs/model.md §5, 6.4, 8.6; Fig 5B)


def period_flexibility(period_grid, *, no_period: float = 0.0) -> float:
    """dT/dI_DC in s per unit drive: (T(I=0.7) - T(I=0.5)) / 0.2 at theta_C = 0 (docs/model.md §6.4).

    ``period_grid``: shape (21, 9), the grid of :func:`corob.model.genome.read_grid` (s).  Undoes a
    period jump between the two cells: a relative change below -0.4 means T(0.7) halved
    (a period doubling was missed), so T(0.7) is doubled; above 0.8 it doubled, so it is halved.
    With no period at I = 0.5 the script set the slope to 0; ``no_period`` is what is returned.
    """
    g = np.asarray(period_grid, dtype=float)
    if g.shape != (21, 9):
        raise UserError(f"period_grid must have shape (21, 9), got {g.shape}")
    y0, y1 = g[_ROW_I05, _COL_THETA0], g[_ROW_I07, _COL_THETA0]
    if y0 == 0:
        return float(no_period)
    rel = (y1 - y0) / y0
    if rel < -0.4:
        y1 = 2.0 * y1
    elif rel > 0.8:
        y1 = y1 / 2.0
    return float((y1 - y0) / _DI)


def best_filter(records, min_height: float = UPRIGHT_HEIGHT) -> dict | None:
    """The best filter of a ``_final3`` file by the rule of docs/model.md §5, or None.

    ``records``: the file's records in file order (ascending by mean Q).  Walking from the
    end, the first record whose even columns (heights H_k) are all >= ``min_height`` wins.
    Returns ``{"rank_from_end", "alleles", "mean_q", "mean_h", "q", "h"}``: ``mean_q`` is the
    mean of its odd columns (Q over the 5 ratios).  Even/odd are 0-based; the columns carry
    the median-chunk mix-up of docs/model.md §10 item 5, as the paper used them.
    """
    from corob.presets import best_filter_record

    best = best_filter_record(list(records), min_height)
    if best is None:
        return None
    k, r = best
    f = np.asarray(r.fitness, dtype=float)
    h, q = f[0::2], f[1::2]
    return {"rank_from_end": k, "alleles": tuple(r.alleles), "mean_q": float(q.mean()),
            "mean_h": float(h.mean()), "q": tuple(q.tolist()), "h": tuple(h.tolist())}

def _grid(c, measure: str) -> np.ndarray:
    return read_grid(paperdata.path(f"{_GRID_PREFIX[c.body]}_run{c.run}_cpg{c.pick}_{measure}.txt"))


def champion_table(*, no_period: float = 0.0):
    """One row per champion (38, docs/model.md §8.6): grid measures at theta_C = 0 and the best filter.

    Columns: ``name``, ``body``, ``short``, ``run``, ``pick``, ``base_period_s`` (header T0),
    ``T05``/``T07`` (grid period at I_DC 0.5/0.7, s), ``diffperiod`` (dT/dI_DC, s, by
    :func:`period_flexibility`), ``corrmax`` (at I_DC 0.5), ``diffcorr`` (relative change of
    corrmax from I_DC 0.5 to 0.7, 0 where corrmax(0.5) = 0, as the script), ``height`` (grid
    height at I_DC 0.5), ``gait`` (grid corrmax/corrind at I_DC 0.5), ``brainscore`` (best
    filter's mean Q; NaN for S3-1, which has none), ``brainheight``, ``best_rank`` (rows from
    the file's end).
    """
    pd = _pd()
    rows = []
    for c in paperdata.champions():
        per, cm, ci, ht = (_grid(c, m) for m in ("period", "corrmax", "corrind", "height"))
        c0, c1 = cm[_ROW_I05, _COL_THETA0], cm[_ROW_I07, _COL_THETA0]
        bf = best_filter(read_genome_file(c.filter_file("_final3")).records)
        rows.append({
            "name": c.name, "body": c.body, "short": int(c.body == "short"), "run": c.run, "pick": c.pick,
            "base_period_s": c.base_period_s, "T05": per[_ROW_I05, _COL_THETA0], "T07": per[_ROW_I07, _COL_THETA0],
            "diffperiod": period_flexibility(per, no_period=no_period),
            "corrmax": c0, "diffcorr": 0.0 if c0 == 0 else (c1 - c0) / c0,
            "height": ht[_ROW_I05, _COL_THETA0],
            "gait": analysis.gait_label(c0, ci[_ROW_I05, _COL_THETA0]),
            "brainscore": math.nan if bf is None else bf["mean_q"],
            "brainheight": math.nan if bf is None else bf["mean_h"],
            "best_rank": 0 if bf is None else bf["rank_from_end"],
        })
    return pd.DataFrame(rows)


def filter_ols(table) -> dict:
    """OLS ``brainscore ~ 1 + diffperiod + diffcorr + short + corrmax`` (Fig 5B, docs/model.md §6.4).

    Rows with a NaN in the score or a regressor are dropped (S3-1, which has no filter; and,
    with ``champion_table(no_period=nan)``, N2-4).  Returns ``{"n", "r2",
    "params": {term: {"coef", "se", "t", "p"}}}`` with terms :data:`OLS_TERMS`.
    """
    import statsmodels.api as sm

    d = table.dropna(subset=["brainscore", *OLS_TERMS[1:]])
    x = np.column_stack([np.ones(len(d))] + [d[t].to_numpy(dtype=float) for t in OLS_TERMS[1:]])
    fit = sm.OLS(d["brainscore"].to_numpy(dtype=float), x).fit()
    params = {t: {"coef": float(fit.params[i]), "se": float(fit.bse[i]), "t": float(fit.tvalues[i]),
                  "p": float(fit.pvalues[i])} for i, t in enumerate(OLS_TERMS)}
    return {"n": int(fit.nobs), "r2": float(fit.rsquared), "params": params}


# ---------------------------------------------------------------------------------------
# corob's own runs, for comparison


def corob_runs(runs_dir) -> list[dict]:
    """corob's CPG evolution runs under ``runs_dir``, one dict per run folder; [] if none.

    A folder counts when it holds ``checkpoint.json`` or ``final.json`` of a CPG run.  With
    ``final.json`` (written by ``corob select``) the genomes carry re-evaluated fitness,
    period, corrmax and gait; otherwise the checkpoint's unique genomes carry their
    evolution-time fitness only (``period_s``, ``corrmax``, ``gait`` are None).  Each dict:
    ``{"name", "path", "body", "source" ('final' | 'checkpoint'), "generation",
    "generations", "genomes": [{"alleles", "fitness", "period_s", "corrmax", "gait"}]}``.
    Unreadable or non-CPG folders are skipped with a warning.
    """
    import json

    from corob.evolve import load_run, unique_genomes

    root = Path(runs_dir)
    if not root.is_dir():
        return []
    out = []
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        final, ckpt = d / "final.json", d / "checkpoint.json"
        if not (final.exists() or ckpt.exists()):
            continue
        try:
            state = load_run(d) if ckpt.exists() else None
            cfg = state.config if state is not None else None
            if final.exists():
                doc = json.loads(final.read_text())
                if doc.get("stage", "cpg") != "cpg":
                    continue
                genomes = [{"alleles": tuple(g["alleles"]), "fitness": tuple(g["fitness"]),
                            "period_s": g.get("period_s"), "corrmax": g.get("corrmax"), "gait": g.get("gait")}
                           for g in doc["genomes"]]
                body = doc.get("body", cfg.body if cfg else None)
                gen, source = doc.get("generation", state.generation if state else None), "final"
            else:
                if cfg.stage != "cpg":
                    continue
                al, fi = unique_genomes(state.population, state.fitness)
                genomes = [{"alleles": a, "fitness": f, "period_s": None, "corrmax": None, "gait": None}
                           for a, f in zip(al, fi)]
                body, gen, source = cfg.body, state.generation, "checkpoint"
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:  # e.g. another version's format
            warnings.warn(f"{d}: skipped ({type(e).__name__}: {e})", stacklevel=2)
            continue
        out.append({"name": d.name, "path": d, "body": body, "source": source, "generation": gen,
                    "generations": cfg.generations if cfg else None, "genomes": genomes})
    return out
