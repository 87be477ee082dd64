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

from corob.errors import PresetWarning, UserError
from corob.measures import analysis
from corob.measures.analysis import MIN_SWING_RATIO, UPRIGHT_H
from corob.model.genome import CPGGenome, FilterGenome, GenomeError, read_genome_file

__all__ = ["Preset", "PresetError", "search_path", "available", "load", "default_name", "best_filter_record",
           "paper_best_filter", "FALLBACK_DEFAULT", "entrains_upright", "qualifies_as_default", "choose_default",
           "write_default", "tempo_coverage", "default_rank", "load_all", "PresetWarning"]

#: Marker file content key: the default preset's name is stored in presets/DEFAULT.
DEFAULT_FILE = "DEFAULT"
#: The default when no ``DEFAULT`` file is found (a folder in $COROB_PRESETS without one): the
#: paper's Figure 6 champion, which every corob install ships. ``presets/DEFAULT`` names the real one.
FALLBACK_DEFAULT = "S3-4"


class PresetError(UserError):
    """An unknown preset name or a broken preset file."""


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
    #: time scale (:mod:`corob.model.adaptive`); None: the fixed CPG, as the paper plays it.
    play: dict | None = None
    #: The recorded tempo map (:func:`corob.sim.tempo.coverage_record`): coverage of both ranges and
    #: each tempo's verdict, as played; None where not measured.
    tempo: dict | None = None

    @property
    def adaptive(self):
        """The play mode's :class:`corob.model.adaptive.AdaptiveTimeScale`, or None (the fixed CPG)."""
        from corob.model.adaptive import AdaptiveTimeScale

        if not self.play or self.play.get("adaptive") is None:
            return None
        return AdaptiveTimeScale.from_json(self.play["adaptive"])

    def robot(self, body=None):
        """A :class:`corob.sim.robot.Robot` playing this preset exactly as recorded (filter, adaptive mode)."""
        from corob.sim.body import Body
        from corob.sim.robot import Robot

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
    """A preset's filter scores are upright at every ratio (:func:`corob.measures.analysis.is_upright`) and, where measured,
    keep at least ``min_swing`` of the free swing under the beats at every ratio.

    The swing guard keeps out filters that win Q by silencing the CPG (:func:`corob.measures.analysis.gait_kept`).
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
