"""Champion presets: a CPG, its filter and their measured properties, one small JSON file each.

A preset file (``presets/NAME.json``, ``presets/paper/NAME.json``) holds::

    {"name": "S3-4", "body": "short", "cpg": [32 alleles], "filter": [62 alleles] or null,
     "t0_s": natural period at I_DC 0.5, theta_C 0 on corob's body (s),
     "gait": "trot", "fitness": [F1, F2, F3, F4] (corob's measurement),
     "filter_scores": {"ratios": [...], "H": [...], "T_out_s": [...], "Q": [...]} or null,
     "paper": {...the paper's recorded figures...} (paper presets),
     "provenance": {"source": ..., "command": ..., "seed": ..., "corob_version": ...},
     "notes": "..."}

Presets are looked up in ``$COROB_PRESETS`` (if set), then in the data package
``corob.data.presets``: in a clone a link to the repository's ``presets/`` folder, in a wheel
the same files shipped with it.
"""

from __future__ import annotations

import importlib.resources
import json
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from corob import analysis
from corob.analysis import MIN_SWING_RATIO, UPRIGHT_H
from corob.errors import UserError
from corob.genome import CPGGenome, FilterGenome, GenomeError, read_genome_file

__all__ = ["Preset", "PresetError", "search_path", "available", "load", "default_name", "best_filter_record",
           "paper_best_filter", "measure", "build_paper_presets", "build_run_presets", "FALLBACK_DEFAULT",
           "entrains_upright", "qualifies_as_default", "choose_default", "write_default", "tempo_coverage",
           "default_rank", "record_tempo", "build_adaptive_preset", "load_all",
           "PresetWarning"]

#: Marker file content key: the default preset's name is stored in presets/DEFAULT.
DEFAULT_FILE = "DEFAULT"
#: The default when no ``DEFAULT`` file is found (a folder in $COROB_PRESETS without one): the
#: paper's Figure 6 champion, which every corob install ships. ``presets/DEFAULT`` names the real one.
FALLBACK_DEFAULT = "S3-4"


class PresetError(UserError):
    """An unknown preset name or a broken preset file."""


class PresetWarning(UserWarning):
    """A preset folder or file that is skipped (the others still work); the CLI shows it as one line."""


@dataclass(frozen=True)
class Preset:
    name: str
    body: str
    cpg: CPGGenome
    filter: FilterGenome | None
    t0_s: float | None
    gait: str | None = None
    fitness: tuple | None = None
    filter_scores: dict | None = None
    paper: dict | None = None
    provenance: dict = field(default_factory=dict)
    notes: str = ""
    path: Path | None = None
    #: How the preset is played beyond its filter: ``{"adaptive": {...}}`` for corob's adaptive
    #: time scale (:mod:`corob.adaptive`); None: the fixed CPG, as the paper plays it.
    play: dict | None = None
    #: The recorded tempo map (:func:`corob.tempo.coverage_record`): coverage of both ranges and
    #: each tempo's verdict, as played; None where not measured.
    tempo: dict | None = None

    @property
    def adaptive(self):
        """The play mode's :class:`corob.adaptive.AdaptiveTimeScale`, or None (the fixed CPG)."""
        from corob.adaptive import AdaptiveTimeScale

        if not self.play or self.play.get("adaptive") is None:
            return None
        return AdaptiveTimeScale.from_json(self.play["adaptive"])

    def robot(self, body=None):
        """A :class:`corob.robot.Robot` playing this preset exactly as recorded (filter, adaptive mode)."""
        from corob.body import Body
        from corob.robot import Robot

        return Robot(self.cpg, body if body is not None else Body(self.body), self.filter, adaptive=self.adaptive)

    def to_json(self) -> dict:
        return {"name": self.name, "body": self.body, "cpg": list(self.cpg.alleles),
                "filter": None if self.filter is None else list(self.filter.alleles), "t0_s": self.t0_s,
                "gait": self.gait, "fitness": None if self.fitness is None else list(self.fitness),
                "filter_scores": self.filter_scores, "paper": self.paper, "provenance": self.provenance,
                "notes": self.notes, **({"play": self.play} if self.play else {}),
                **({"tempo": self.tempo} if self.tempo else {})}

    @classmethod
    def from_json(cls, d: dict, path: Path | None = None) -> "Preset":
        where = f"{path}: " if path else ""
        try:
            cpg = CPGGenome.from_alleles(d["cpg"])
            filt = None if d.get("filter") is None else FilterGenome.from_alleles(d["filter"])
            return cls(name=str(d["name"]), body=str(d["body"]), cpg=cpg, filter=filt,
                       t0_s=None if d.get("t0_s") is None else float(d["t0_s"]), gait=d.get("gait"),
                       fitness=None if d.get("fitness") is None else tuple(map(float, d["fitness"])),
                       filter_scores=d.get("filter_scores"), paper=d.get("paper"),
                       provenance=dict(d.get("provenance") or {}), notes=str(d.get("notes") or ""), path=path,
                       play=d.get("play"), tempo=d.get("tempo"))
        except KeyError as e:
            raise PresetError(f"{where}preset lacks the field {e.args[0]!r}") from None
        except (GenomeError, TypeError, ValueError) as e:
            raise PresetError(f"{where}broken preset: {e}") from None

    def save(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        return path


def search_path() -> list[Path]:
    """Where presets are looked for, first match wins: ``$COROB_PRESETS``, then the package's
    ``corob.data.presets`` (in a clone a link to the repository's ``presets/``, resolved; in a
    wheel the copy shipped with it)."""
    dirs = []
    env = os.environ.get("COROB_PRESETS")
    if env:
        if Path(env).is_dir():
            dirs.append(Path(env))
        else:
            warnings.warn(f"COROB_PRESETS={env} is not a folder; using the presets found without it",
                          PresetWarning, stacklevel=2)
    dirs.append(Path(importlib.resources.files("corob") / "data" / "presets").resolve())
    out: list[Path] = []
    for d in dirs:
        if d.is_dir() and d.resolve() not in [o.resolve() for o in out]:
            out.append(d)
    return out


def _files() -> dict[str, Path]:
    """Preset files by name: ``NAME.json`` in a search-path folder or one folder below (``paper/``,
    ``corob/``); never deeper, so ``COROB_PRESETS=/`` or a home folder is not a crawl of the disk."""
    out: dict[str, Path] = {}
    for d in search_path():
        try:
            found = sorted(d.glob("*.json")) + sorted(d.glob("*/*.json"))
        except OSError as e:
            warnings.warn(f"cannot read the presets folder {d} ({e.strerror or e}); skipping it", PresetWarning,
                          stacklevel=2)
            continue
        for p in found:
            out.setdefault(p.stem, p)
    return out


def available() -> list[str]:
    """Names of every preset found, in search-path order."""
    return list(_files())


def default_name() -> str:
    """The default preset (``presets/DEFAULT`` names it), for ``corob play``."""
    for d in search_path():
        f = d / DEFAULT_FILE
        if f.exists():
            return f.read_text().strip()
    return FALLBACK_DEFAULT


def entrains_upright(filter_scores: dict | None, min_height: float = UPRIGHT_H,
                     min_swing: float = MIN_SWING_RATIO) -> bool:
    """A preset's filter scores are upright at every ratio (:func:`corob.analysis.is_upright`) and, where measured,
    keep at least ``min_swing`` of the free swing under the beats at every ratio.

    The swing guard keeps out filters that win Q by silencing the CPG (:func:`corob.analysis.gait_kept`).
    """
    fs = filter_scores
    if not fs:
        return False
    if not analysis.is_upright(fs["H"], min_height):
        return False
    return "swing_ratio" not in fs or min(fs["swing_ratio"]) >= min_swing


def qualifies_as_default(p: Preset) -> bool:
    """The default's condition: :func:`entrains_upright` with the standard thresholds."""
    return entrains_upright(p.filter_scores)


def tempo_coverage(p: Preset) -> tuple[float, float]:
    """A preset's recorded tempo coverage (0.5-2.0 x T0, 60-200 BPM), (0, 0) where not measured."""
    cov = (p.tempo or {}).get("coverage") or {}
    return float(cov.get("ratio") or 0.0), float(cov.get("bpm") or 0.0)


def default_rank(p: Preset) -> tuple:
    """The default rule's order: tempo coverage first (the worse of both ranges, then their mean), then
    the mean Q over the tempo map, then the mean Q at the five ratios."""
    r, b = tempo_coverage(p)
    return (min(r, b), (r + b) / 2, float((p.tempo or {}).get("mean_Q") or 0.0), p.filter_scores["mean_Q"])


def choose_default(candidates) -> Preset | None:
    """The default preset's rule: among the qualifying presets (:func:`qualifies_as_default`), the one that
    falls into step at the most tempos (:func:`default_rank`: coverage of both ranges, then mean Q)."""
    ok = [p for p in candidates if qualifies_as_default(p)]
    return max(ok, key=default_rank) if ok else None


def write_default(folder=None) -> str:
    """Apply :func:`choose_default` to every preset found and name the winner in ``folder/DEFAULT``."""
    folder = Path(folder) if folder is not None else search_path()[0]
    best = choose_default(load_all())
    if best is None:
        raise PresetError("no preset qualifies as the default (upright at every ratio, keeping its gait)")
    (folder / DEFAULT_FILE).write_text(best.name + "\n")
    return best.name


def load(name: str) -> Preset:
    """The preset called ``name``; a :class:`PresetError` listing the available ones otherwise."""
    files = _files()
    p = files.get(name)
    if p is None:
        names = ", ".join(files) or "none (no presets/ folder found)"
        raise PresetError(f"unknown preset {name!r}; available: {names}")
    try:
        doc = json.loads(p.read_text(encoding="utf-8-sig"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PresetError(f"{p}: unreadable preset ({e})") from None
    if not isinstance(doc, dict):
        raise PresetError(f"{p}: broken preset: a preset is a JSON object, got {type(doc).__name__}")
    preset = Preset.from_json(doc, p)
    if preset.name != p.stem:
        # One identity: the listing, DEFAULT and --preset all use the name, lookup the file name.
        raise PresetError(f"{p}: the preset inside is named {preset.name!r}; a preset's file must be "
                          f"NAME.json, so rename the file to {preset.name}.json or the name to {p.stem!r}")
    return preset


def load_all() -> list[Preset]:
    """Every preset that loads, in search-path order; each broken file is skipped with a
    :class:`PresetWarning` naming it, so one bad file never blocks the others."""
    out = []
    for n in available():
        try:
            out.append(load(n))
        except PresetError as e:
            warnings.warn(f"skipping a preset: {e}", PresetWarning, stacklevel=2)
    return out


def best_filter_record(records, min_height: float = UPRIGHT_H):
    """The paper's best-filter rule (docs/model.md §5) on a ``_final3`` file's records; None if none qualifies.

    Rows in ascending order of the mean of their odd columns; walking from the end, the first
    whose even columns (the "heights", mixed by the reference's median-chunk bug, docs/model.md §10
    item 5) are all >= 0.75.  Its score is the mean of the odd columns.  Returns
    ``(rank_from_end, record)``.
    """
    rows = sorted(records, key=lambda r: sum(r.fitness[1::2]) / len(r.fitness[1::2]))  # stable: file order on ties
    for k, r in enumerate(reversed(rows), start=1):
        if analysis.is_upright(r.fitness[0::2], min_height):
            return k, r
    return None


def paper_best_filter(final3_path) -> tuple[tuple, tuple] | None:
    """The paper's best filter of one CPG from its ``_final3.txt``: (alleles, fitness row), or None (S3-1)."""
    best = best_filter_record(read_genome_file(final3_path).records)
    return None if best is None else (best[1].alleles, best[1].fitness)

def measure(cpg, filter, body: str, *, seed: int = 111, repeats: int = 5, cpg_repeats: int = 3,
            ratios=None, adaptive=None) -> dict:
    """corob's own figures of a CPG (and filter) on a body: T0, gait, F1..F4, and H, T_out, Q per ratio."""
    import numpy as np

    from corob import __version__
    from corob.body import Body
    from corob.evaluate import FILTER_RATIOS_FINAL, evaluate_cpg, evaluate_filter, natural_gait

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


def record_tempo(name: str, *, repeats: int = 3) -> Path:
    """Measure preset ``name``'s tempo map as it is played (:func:`corob.tempo.preset_tempo_map`, both
    ranges, seed 111) and record it in its file under ``"tempo"`` (the other fields are kept)."""
    from corob import tempo

    p = load(name)
    tm = tempo.preset_tempo_map(p, repeats=repeats)
    doc = json.loads(p.path.read_text())
    doc["tempo"] = tempo.coverage_record(tm)
    p.path.write_text(json.dumps(doc, indent=1) + "\n")
    return p.path


def build_adaptive_preset(name: str, out_dir=None, *, settings=None, repeats: int = 5, tempo_repeats: int = 3) -> Path:
    """``out_dir/<name>-adaptive.json`` (default: beside preset ``name``): it, played with corob's adaptive time scale.

    The same CPG and filter; ``play.adaptive`` holds ``settings`` (default
    :class:`corob.adaptive.AdaptiveTimeScale` with the preset's T0 as its base period); the
    filter scores and the tempo map are measured as it is played.
    """
    from dataclasses import replace

    from corob import __version__, tempo
    from corob.adaptive import AdaptiveTimeScale

    src = load(name)
    if src.filter is None or not src.t0_s:
        raise PresetError(f"preset {name} has no filter or no natural period: nothing to adapt to")
    settings = settings or AdaptiveTimeScale(base_period_s=src.t0_s)
    m = measure(src.cpg, src.filter, src.body, repeats=repeats, adaptive=settings)
    # Beside its source (a paper champion stays with the paper's, keeping their recorded figures).
    p = replace(src, name=f"{name}-adaptive", filter_scores=m["filter_scores"],
                play={"adaptive": settings.to_json()}, path=None,
                provenance={"source": f"{src.provenance.get('source', name)}; preset {name} played with corob's "
                                      f"adaptive time scale (corob.adaptive)",
                            "command": f"corob presets --adaptive {name}", "seed": 111,
                            "corob_version": __version__, "from": src.provenance},
                notes=f"{name}'s CPG and filter; the CPG's time scale adapts to the beat (play.adaptive).")
    p = replace(p, tempo=tempo.coverage_record(tempo.preset_tempo_map(p, repeats=tempo_repeats)))
    return p.save(Path(out_dir if out_dir is not None else src.path.parent) / f"{p.name}.json")


def build_paper_presets(out_dir, *, seed: int = 111, repeats: int = 5, names=None) -> list[Path]:
    """Write ``presets/paper/NAME.json`` for the paper's 38 champions with their best filters.

    Each holds the paper's recorded figures (header T0, the best filter's final3 row and mean
    Q, the _final F1..F4) beside corob's own measurement on its MuJoCo body.
    """
    import numpy as np

    from corob import __version__, paperdata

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
                                    "seed": seed, "corob_version": __version__},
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
                      progress: bool = False) -> list[Path]:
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
    """
    from corob import __version__
    from corob.body import Body
    from corob.evaluate import natural_period_s
    from corob.evolve import EvolutionConfig, evolve, load_run, resume
    from corob.evolve.engine import measured_free_swing
    from corob.evolve.final import PICKS, finalize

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
        fdir = run_dir / f"filter-{tag}"
        cfg = EvolutionConfig.paper_filter(cpg=tuple(cpg.alleles), t0_s=t0, body=body, seed=seed,
                                           pop=filter_pop, generations=filter_gens, surrogate="disembodied",
                                           free_swing=measured_free_swing(cpg, body, "disembodied"))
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
                        "corob_version": __version__},
            notes=f"Evolved in corob's {body} body ({state.config.pop} x {state.generation + 1} generations).")
        written.append(preset.save(out_dir / f"{preset.name}.json"))
    return written
