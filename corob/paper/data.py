"""The paper's published data, shipped inside corob (``corob/data/paper``, MIT, see its LICENSE).

Szorkovszky, Veenstra, Glette, "Central pattern generators evolved for real-time adaptation
to rhythmic stimuli": final CPG populations, their re-evaluations and measurements, and
the 38 CPGs ("champions") whose filters were evolved (docs/model.md §8).
"""

from __future__ import annotations

import importlib.resources
import re
from dataclasses import dataclass
from pathlib import Path

from corob.errors import UserError
from corob.model.genome import CPGGenome, GenomeFile, read_genome_file

__all__ = ["DATA_DIR", "path", "Champion", "champions", "cpg_alldata", "evolution_final"]

# corob is a regular package, so files() is a real path here (corob.data.paper is a namespace).
DATA_DIR = Path(importlib.resources.files("corob") / "data" / "paper")
BODIES = ("normal", "short")
_PREFIX = {"normal": "unity", "short": "unityshort"}


def path(name: str) -> Path:
    """The path of one of the paper's data files by name; a clear error for an unknown one."""
    p = DATA_DIR / name
    if not p.exists():
        raise FileNotFoundError(f"no paper data file {name!r} in {DATA_DIR}")
    return p


@dataclass(frozen=True)
class Champion:
    """One of the 38 CPGs the paper evolved filters for (docs/model.md §8.4, 8.6).

    ``name`` is like ``N5-4`` (body initial, run, pick m of F*_m); ``base_period_s`` is the
    brain file's ``Base period:`` header converted from CPG units.
    """

    name: str
    body: str
    run: int
    pick: int
    genome: CPGGenome
    base_period_s: float
    brain_file: Path

    def filter_file(self, suffix: str = "_final3") -> Path:
        return self.brain_file.with_name(self.brain_file.stem + suffix + ".txt")


def champions(body: str | None = None) -> list[Champion]:
    """The paper's 38 champion CPGs in name order (normal first), optionally of one body."""
    out = []
    for b in BODIES if body is None else (body,):
        if b not in BODIES:
            raise UserError(f"unknown body {b!r}; valid: {', '.join(BODIES)}")
        pat = re.compile(rf"^{_PREFIX[b]}_run(\d)_brain(\d)\.txt$")
        for p in sorted(DATA_DIR.iterdir()):
            m = pat.match(p.name)
            if not m:
                continue
            f = read_genome_file(p)
            run, pick = int(m.group(1)), int(m.group(2))
            out.append(Champion(name=f"{b[0].upper()}{run}-{pick}", body=b, run=run, pick=pick,
                                genome=f.cpg_genome, base_period_s=f.header["base_period_s"], brain_file=p))
    return out


def cpg_alldata(body: str, tilt: str = "forward") -> GenomeFile:
    """``cpg_{,short_}alldata_5runs_{forward,notilt}.txt`` (docs/model.md §8.3)."""
    if body not in BODIES or tilt not in ("forward", "notilt"):
        raise UserError(f"body must be one of {BODIES} and tilt 'forward' or 'notilt', got {body!r}, {tilt!r}")
    stem = "cpg_alldata" if body == "normal" else "cpg_short_alldata"
    return read_genome_file(path(f"{stem}_5runs_{tilt}.txt"))


def evolution_final(body: str, run: int) -> GenomeFile:
    """``nsga_unity{,short}_t4_g200_{run}_final.txt`` (docs/model.md §8.2): the re-evaluated final population."""
    if body not in BODIES or run not in range(1, 6):
        raise UserError(f"body must be one of {BODIES} and run 1..5, got {body!r}, {run!r}")
    return read_genome_file(path(f"nsga_{_PREFIX[body]}_t4_g200_{run}_final.txt"))
