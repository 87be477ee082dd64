"""Presets (corob.presets): the format, the paper's 38, and that no preset drifts from the code."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from corob import fingerprint, presets, units
from corob.evolve import champions
from corob.paper import data as paperdata
from corob.sim.body import Body
from corob.model.stimulus import stimulus_period_steps
from corob.seeds import run_seeds
from corob.sim.evaluate import evaluate_cpg, natural_period_s, sigma0, stimulated_run

NAMES = presets.available()
PAPER = [c.name for c in paperdata.champions()]


def test_every_paper_champion_is_a_preset_with_its_best_filter():
    assert set(PAPER) <= set(NAMES)
    for c in paperdata.champions():
        p = presets.load(c.name)
        assert p.body == c.body and p.cpg.alleles == c.genome.alleles
        assert p.paper["t0_s"] == pytest.approx(c.base_period_s)
        if c.name == "S3-1":
            assert p.filter is None and "no filter" in p.notes  # docs/model.md §5: none qualifies
        else:
            assert p.filter is not None
            assert p.paper["filter_mean_q"] == pytest.approx(np.mean(p.paper["filter_final3"][1::2]))
    # S3-4's best filter is the paper's Fig 6 filter, the top row of its brain4_final3 file (docs/model.md §8.6).
    top = paperdata.path("unityshort_run3_brain4_final3.txt")
    from corob.model.genome import read_genome_file

    assert presets.load("S3-4").filter.alleles == read_genome_file(top).records[-1].alleles


def test_the_best_filter_rule_reproduces_the_papers_table():
    table = {"N1-1": 0.754, "N4-4": 0.652, "N5-4": 0.584, "S3-4": 0.721, "S4-2": 0.810, "S5-4": 0.847}
    for name, q in table.items():
        c = {x.name: x for x in paperdata.champions()}[name]
        alleles, row = presets.paper_best_filter(c.filter_file())
        assert np.mean(row[1::2]) == pytest.approx(q, abs=5e-4)
    s31 = {x.name: x for x in paperdata.champions()}["S3-1"]
    assert presets.paper_best_filter(s31.filter_file()) is None


def test_unknown_and_broken_presets_are_named(tmp_path, monkeypatch):
    with pytest.raises(presets.PresetError, match="unknown preset 'nope'; available: .*S3-4"):
        presets.load("nope")
    (tmp_path / "bad.json").write_text(json.dumps({"name": "bad", "body": "normal", "cpg": [1, 2]}))
    monkeypatch.setenv("COROB_PRESETS", str(tmp_path))
    with pytest.raises(presets.PresetError, match="bad.json: broken preset"):
        presets.load("bad")


def test_presets_are_the_data_package_and_in_a_clone_the_repositorys_folder():
    """A wheel ships the presets as corob.data.presets; in a clone that package links presets/."""
    import importlib.resources
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    pkg = Path(importlib.resources.files("corob") / "data" / "presets")
    assert pkg.resolve() == (root / "presets").resolve()
    assert presets.search_path()[0] == (root / "presets").resolve()
    assert presets.load("S3-4").path.resolve().is_relative_to((root / "presets").resolve())


def test_the_wheel_ships_every_file_of_the_presets_and_paper_data_folders():
    import fnmatch
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    cfg = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    data = cfg["package-data"]
    for folder, package in (("presets", "corob.data.presets"), ("corob/data/paper", "corob.data.paper")):
        files = [p.relative_to(root / folder) for p in (root / folder).rglob("*") if p.is_file()]
        missed = []
        for f in files:
            sub = ".".join((package, *f.parts[:-1]))
            if sub not in cfg["packages"] or not any(fnmatch.fnmatch(f.name, g) for g in data.get(sub, ())):
                missed.append(f.as_posix())
        assert files and not missed, (folder, missed)


def test_the_default_preset_is_upright_keeps_its_gait_and_falls_into_step_at_the_most_tempos():
    default = presets.load(presets.default_name())
    rows = [presets.load(n) for n in presets.available()]
    ok = [p for p in rows if p.filter_scores and min(p.filter_scores["H"]) > 0.75
          and min(p.filter_scores["swing_ratio"]) >= 0.5]
    assert default.name in [p.name for p in ok]
    # Coverage first (the worse of the two ranges), then mean Q (issue 16).
    best = max(min(presets.tempo_coverage(p)) for p in ok)
    assert min(presets.tempo_coverage(default)) == best > 0
    assert presets.default_rank(default) == max(presets.default_rank(p) for p in ok)
    assert default.filter_scores["mean_Q"] >= 0.8
    # Filters that win Q by silencing the gait exist among the paper's (docs/model.md §5's Q cannot tell).
    silencers = [p for p in rows if p.filter_scores and min(p.filter_scores["swing_ratio"]) < 0.5]
    assert max(p.filter_scores["mean_Q"] for p in silencers) > 0.8


@pytest.fixture(scope="module")
def bodies():
    return {"normal": Body("normal"), "short": Body("short")}


#: How the drift test compares (docs/model.md §13): ``auto`` is exact where the preset was measured on the
#: same bits key (corob.fingerprint) and across machines elsewhere; ``exact`` or ``cross`` force one.
DRIFT_MODE = os.environ.get("COROB_DRIFT", "auto")
HERE = fingerprint.current()
#: The relative difference a machine may make to a figure of a run that is not chaotic: benchmarks/
#: machine_spread.py measured at most 4e-13 across C libraries (glibc's FMA and plain variants of exp,
#: sin, cos), docs/model.md §13; a changed model moves such figures by 1e-4 and more.
MACHINE_RTOL = 1e-9


def _exact_here(p) -> bool:
    if DRIFT_MODE in ("exact", "cross"):
        return DRIFT_MODE == "exact"
    return fingerprint.same_bits(p.provenance.get("measured_on"), HERE)


def _close(a, b) -> bool:
    return abs(a - b) <= MACHINE_RTOL * max(1.0, abs(a), abs(b))


@pytest.mark.parametrize("name", NAMES)
def test_a_preset_never_drifts_from_the_code(name, bodies):
    """Re-measure each preset as it was measured: T0, F1..F4, and Q, H at the five ratios.

    Where it was measured on the same bits key the numbers are the same bits (first seed of each
    ratio).  Elsewhere a figure must agree to a machine's difference, unless its run is chaotic
    here (a one-ulp nudge moves it further than that), when it is checked by its distribution.
    Either way a change of the code, such as the neuron's adaptation constant scaled by 1.001,
    fails: it moves the figures of runs that are not chaotic far more than a machine does.
    """
    p = presets.load(name)
    b = bodies[p.body]
    seed = p.provenance.get("seed", 111)
    exact = _exact_here(p)
    where = ("exact: measured on these bits" if exact else
             "across machines: " + "; ".join(fingerprint.differences(p.provenance.get("measured_on"), HERE)))
    t0 = natural_period_s(p.cpg, b, seed=seed)
    assert abs(t0 - p.t0_s) <= units.STEP_S + 1e-9, where
    res = evaluate_cpg(p.cpg, b, seed=seed, repeats=3)
    if exact:
        np.testing.assert_allclose(res.fitness, p.fitness, rtol=1e-9, atol=1e-9, err_msg=where)
    else:
        _fitness_holds_across_machines(p, b, seed, res, where)
    fs = p.filter_scores
    if fs is None:
        return
    # Each ratio's first recorded run again, with its own seeds (run k * repeats of the evaluation,
    # ratio-major) and played as the preset records.
    s0 = sigma0(p.cpg, p.filter, seed=seed)
    assert s0 == pytest.approx(fs["sigma0"], abs=1e-12 if exact else 1e-9), where
    for k, ratio in enumerate(fs["ratios"]):
        def run(i, nudge=0):
            return stimulated_run(p.cpg, p.filter, b, stimulus_period_steps(ratio, p.t0_s), ratio, p.t0_s, s0,
                                  seed=run_seeds(seed, k * fs["repeats"] + i).cpg, adaptive=p.adaptive,
                                  nudge_ulps=nudge)[0]
        first = run(0)
        if exact:
            assert first.q == fs["Q_runs"][k][0], (name, ratio, where)
            assert first.height == pytest.approx(fs["H_runs"][k][0], abs=1e-9), (name, ratio, where)
            continue
        if _close(first.q, fs["Q_runs"][k][0]) and _close(first.height, fs["H_runs"][k][0]):
            continue
        nudged = run(0, nudge=1)
        assert not (_close(first.q, nudged.q) and _close(first.height, nudged.height)), (
            f"{name} at ratio {ratio}: Q {first.q} H {first.height} against the recorded {fs['Q_runs'][k][0]} "
            f"{fs['H_runs'][k][0]}, in a run that is not chaotic here (a nudge gives Q {nudged.q}): the code "
            f"changed ({where})")
        # Chaotic here: the recorded median Q and H against the same seeds' runs on this machine.
        runs = [first] + [run(i) for i in range(1, fs["repeats"])]
        _within_spread(f"{name} Q at {ratio}", fs["Q"][k], [r.q for r in runs], fs["Q_runs"][k], where)
        _within_spread(f"{name} H at {ratio}", fs["H"][k], [r.height for r in runs], fs["H_runs"][k], where)


def _within_spread(what, recorded_median, here, recorded_runs, where):
    """A chaotic figure's recorded median lies within what its runs spread over here and when it was
    recorded, widened by half that spread: a machine reshuffles a chaotic run's outcome; a changed
    model moves the whole distribution."""
    pooled = list(here) + list(recorded_runs)
    lo, hi = min(pooled), max(pooled)
    pad = 0.5 * (hi - lo) + 1e-9
    assert min(here) - pad <= recorded_median <= max(here) + pad, (
        f"{what}: recorded median {recorded_median:.4f} outside this machine's runs {sorted(here)} ({where})")


def _fitness_holds_across_machines(p, b, seed, res, where):
    """F1..F4 to a machine's difference, or, where a nudge moves a figure further (chaotic here), the
    recorded median within the spread of this machine's runs with and without the nudge."""
    if all(_close(a, r) for a, r in zip(res.fitness, p.fitness)):
        return
    nudged = evaluate_cpg(p.cpg, b, seed=seed, repeats=3, nudge_ulps=1)
    for k, (a, r) in enumerate(zip(res.fitness, p.fitness)):
        if _close(a, r):
            continue
        assert not _close(a, nudged.fitness[k]), (
            f"{p.name}: F{k + 1} {a} against the recorded {r}, in runs that are not chaotic here: the code changed "
            f"({where})")
        here = [e.fitness[k] for e in res.evaluations + nudged.evaluations]
        _within_spread(f"{p.name} F{k + 1}", r, here, [], where)


def test_a_corob_run_becomes_presets_of_its_upright_champions(tmp_path):
    """The whole pipeline at a tiny size: CPG run -> F*_m picks -> surrogate filter evolution -> embodied check."""
    from corob.evolve import EvolutionConfig, evolve, load_run
    from corob.evolve.final import finalize

    seed_file = str(paperdata.path("nsga_unity_t4_g200_5_final.txt"))
    run = tmp_path / "cpg-tiny"
    evolve(EvolutionConfig(pop=8, generations=1, repeats=1, seed=2, init_files=(seed_file,)), run, workers=1,
           progress=False)
    picks_doc = finalize(run, repeats=1, workers=1)
    assert len(picks_doc["picks"]) >= 2
    # Suppose F*_m had run out of z after the first pick: the other one is now just a genome of
    # the population with every F_m >= 0, and is tried after the picks when more presets are wanted.
    dropped = picks_doc["picks"].pop()
    (run / "picks.json").write_text(json.dumps(picks_doc))
    picks = picks_doc["picks"]
    final = json.loads((run / "final.json").read_text())["genomes"]
    chosen = {tuple(p["alleles"]) for p in picks}
    rest = sorted((r for r in final if min(r["fitness"]) >= 0 and tuple(r["alleles"]) not in chosen),
                  key=lambda r: -sum(r["fitness"]))
    assert rest[0]["alleles"] == dropped["alleles"]
    written = champions.build_run_presets(run, tmp_path / "out", filter_pop=8, filter_gens=1, repeats=1, workers=1,
                                        min_presets=99, max_extra=1)
    assert len(written) <= len(picks) + 1
    assert sorted(f.name for f in run.glob("filter-*")) == sorted([f"filter-m{p['m']}" for p in picks] + ["filter-r1"])
    assert load_run(run / "filter-r1").config.cpg == tuple(dropped["alleles"])
    for path in written:
        p = presets.Preset.from_json(json.loads(path.read_text()), path)
        assert p.body == "normal" and p.filter is not None and p.t0_s > 0
        assert min(p.filter_scores["H"]) > 0.75  # only upright champions are kept
        assert min(p.filter_scores["swing_ratio"]) >= 0.5  # ... that keep their gait under the beats
        assert "corob evolution cpg-tiny" in p.provenance["source"]
    # Each filter run used the gait-keeping objective, with the CPG's disembodied free swing.
    fruns = sorted(run.glob("filter-m*"))
    assert fruns
    for f in fruns:
        assert load_run(f).config.free_swing > 0
    # A later pass meets the earlier pick's run: resumed when it is the same run, refused when not.
    champions.build_run_presets(run, tmp_path / "out", filter_pop=8, filter_gens=1, repeats=1, workers=1, min_presets=0)
    with pytest.raises(presets.PresetError, match="another configuration"):
        champions.build_run_presets(run, tmp_path / "out", filter_pop=8, filter_gens=1, repeats=1, workers=1, seed=9)


def test_the_readme_links_figure_6_videos_of_the_default_preset():
    """The default's headless Figure 6 renders (0.8 and 1.25 x T0) exist where the README links them."""
    import re
    from pathlib import Path

    iio = pytest.importorskip("imageio.v3")
    root = Path(__file__).resolve().parent.parent
    readme = (root / "README.md").read_text()
    name = presets.default_name()
    for ratio in ("0.8", "1.25"):
        rel = f"docs/media/{name}-fig6-{ratio}.mp4"
        assert re.search(rf"\]\({re.escape(rel)}\)", readme), f"README does not link {rel}"
        meta = iio.immeta(root / rel)
        assert meta.get("duration", 0) >= 20  # the 22 s Figure 6 schedule: beats from 8 s to 16 s
        _has_sound_and_lamp(root / rel)


def _has_sound_and_lamp(path):
    """A Figure 6 video as corob render now makes them: an audio track that clicks only while the
    beats run (8-16 s), and the beat lamp lit in some frames of that stretch and in none before."""
    import subprocess
    import wave

    iio = pytest.importorskip("imageio.v3")
    ffmpeg = pytest.importorskip("imageio_ffmpeg").get_ffmpeg_exe()
    wav = path.with_name(f".{path.stem}-check.wav")
    try:
        p = subprocess.run([ffmpeg, "-y", "-loglevel", "error", "-i", str(path), "-vn", "-ac", "1", "-ar", "48000",
                            "-c:a", "pcm_s16le", str(wav)], capture_output=True, text=True)
        assert p.returncode == 0, f"{path.name} has no audio track: {p.stderr.strip()}"
        with wave.open(str(wav)) as w:
            x = np.frombuffer(w.readframes(w.getnframes()), "<i2") / 32767.0
    finally:
        wav.unlink(missing_ok=True)
    from scipy import signal

    hi = np.abs(signal.sosfiltfilt(signal.butter(4, (1800.0, 4000.0), btype="bandpass", fs=48000, output="sos"), x))
    sec = lambda a, b: hi[int(a * 48000):int(b * 48000)].max()  # noqa: E731
    assert sec(9, 15) > 0.05 and sec(0, 7.5) < 0.01 and sec(16.5, 21) < 0.01, f"{path.name}: clicks not at the beats"
    frames = iio.imread(path)
    fps = len(frames) / 22.0
    h = frames.shape[1] * 3 // 4 // 2  # the 3D view is the top 3/4; the lamp floats in its upper half
    sky = frames[:, :h].astype(int)
    lamp = ((sky[..., 0] > 220) & (sky[..., 1] > 200) & (sky[..., 2] < 120)).sum(axis=(1, 2)) > 30
    t = np.arange(len(frames)) / fps
    assert not lamp[t < 7.5].any() and lamp[(t > 8.5) & (t < 15.5)].mean() > 0.1, f"{path.name}: no beat lamp"


def test_corobs_own_champions_walk_upright_and_keep_their_gait_on_both_bodies():
    """At least 3 champions evolved in corob's bodies per morphology, upright and keeping their gait at all
    five ratios, and at least one per morphology with all of F1..F4 positive (backward at -theta_C, forward
    at +theta_C)."""
    own = [presets.load(n) for n in NAMES if presets.load(n).paper is None]
    for body in ("normal", "short"):
        mine = [p for p in own if p.body == body and p.filter_scores]
        ok = [p for p in mine if min(p.filter_scores["H"]) > 0.75 and min(p.filter_scores["swing_ratio"]) >= 0.5
              and len(p.filter_scores["ratios"]) == 5]
        assert len(ok) >= 3, (body, [p.name for p in mine])
        assert any(min(p.fitness) > 0 for p in ok), body
        assert all("corob evolution" in p.provenance["source"] for p in mine)


def _tempo_checked():
    """The default, S3-4 and the first adaptive preset: those whose recorded tempo map the next test re-measures."""
    rows = {n: presets.load(n) for n in NAMES}
    names = [presets.default_name(), "S3-4"] + [n for n, p in rows.items() if p.adaptive is not None][:1]
    return [n for n in dict.fromkeys(names) if n in rows and rows[n].tempo]


@pytest.mark.parametrize("name", _tempo_checked())
def test_a_presets_recorded_tempo_map_never_drifts(name, bodies):
    """A handful of the recorded tempos re-run with the first seed give the recorded first run's Q and H exactly."""
    from corob.sim import tempo

    p = presets.load(name)
    rec = p.tempo
    pts = rec["tempos"]
    for rng in ("ratio", "bpm"):
        mine = [t for t in pts if t["range"] == rng]
        assert rec["coverage"][rng] == pytest.approx(np.mean([t["locked"] for t in mine]))
    if not _exact_here(p):
        _tempo_map_holds_across_machines(p, bodies[p.body])
        return
    # One locked and one not from each range, where there are.
    picks = []
    for rng in ("ratio", "bpm"):
        for locked in (True, False):
            picks += [t for t in pts if t["range"] == rng and t["locked"] == locked][:1]
    for t in picks:
        tm = tempo.preset_tempo_map(p, tempos=[tempo.Tempo(t["range"], t["value"], t["period_steps"])], repeats=1,
                                    body=bodies[p.body])
        # Q exactly; H to the last bits (a mean over the run, whose summation order is not part of the model).
        assert tm.points[0].q == t["Q_runs"][0], (name, t["value"])
        assert tm.points[0].height == pytest.approx(t["H_runs"][0], abs=1e-9), (name, t["value"])
    # The person column, where recorded: one tempo's verdict, beats and control, as recorded.
    person = [t for t in pts if "person_locked" in t]
    if person:
        t = next((t for t in person if t["person_locked"]), person[0])
        tm = tempo.preset_tempo_map(p, tempos=[tempo.Tempo(t["range"], t["value"], t["period_steps"])],
                                    repeats=int(rec["repeats"]), body=bodies[p.body], person=True)
        pt = tm.points[0]
        assert (pt.person_locked, pt.person_deaf_locked) == (t["person_locked"], t["person_deaf_locked"]), name
        assert pt.person_lock_beats == t["person_lock_beats"], (name, t["value"])


#: Beats to lock (the median over a range's locked tempos) across machines: docs/model.md §13 measured
#: how far a machine moves it; the README states it to this precision.
LOCK_BEATS_ATOL = 0.5


def _tempo_map_holds_across_machines(p, body):
    """The headline figures of a tempo map on another machine: coverage of each range within one tempo,
    the median beats to lock within :data:`LOCK_BEATS_ATOL` (the whole map again, as recorded)."""
    from corob.sim import tempo

    rec = p.tempo
    tm = tempo.preset_tempo_map(p, repeats=int(rec["repeats"]), body=body, person="person" in rec["coverage"])
    where = "; ".join(fingerprint.differences(rec.get("measured_on") or p.provenance.get("measured_on"), HERE))
    for rng in ("ratio", "bpm"):
        n = sum(1 for t in rec["tempos"] if t["range"] == rng)
        assert abs(tm.coverage(rng) - rec["coverage"][rng]) <= 1 / n + 1e-9, (p.name, rng, where)
        lb_rec, lb_here = rec["median_lock_beats"][rng], tm.median_lock_beats(rng)
        if lb_rec is not None and lb_here is not None:
            assert abs(lb_here - lb_rec) <= LOCK_BEATS_ATOL, (p.name, rng, lb_here, lb_rec, where)
    if "person" in rec["coverage"]:
        n = sum(1 for t in rec["tempos"] if t["range"] == "bpm")
        assert abs(tm.person_coverage() - rec["coverage"]["person"]) <= 1 / n + 1e-9, (p.name, "person", where)
