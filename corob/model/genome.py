"""Genome codecs: the 32-allele CPG+body genome and the 62-allele filter genome.

Alleles are integers 1..10 and decode through p = allele / 10 exactly as tabled in docs/model.md
sections 2 and 3 (the filter genome is read from its end).  Decoded parameters are small
frozen dataclasses holding numpy arrays in the shapes the kernels use.

This module also reads the paper's data files (docs/model.md §8) and corob's own genome
files, returning genomes with their fitness tuples and header fields.
"""

from __future__ import annotations

import ast
import json

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np

from corob import units
from corob.errors import UserError

__all__ = [
    "ALLELE_MIN",
    "ALLELE_MAX",
    "CPG_LENGTH",
    "FILTER_LENGTH",
    "GenomeError",
    "CPGParams",
    "BodyParams",
    "CPGGenome",
    "FilterParams",
    "FilterGenome",
    "GenomeRecord",
    "GenomeFile",
    "read_genome_file",
    "read_grid",
    "parse_alleles",
]

ALLELE_MIN = 1
ALLELE_MAX = 10
CPG_LENGTH = 32
FILTER_LENGTH = 62  # n(n + m) + 2 with n = 6 filter neurons, m = 4 limbs
N_FILTER = 6
N_LIMBS = 4


class GenomeError(UserError):
    """A genome that cannot be decoded: wrong length, non-integer or out-of-range allele."""


def _check_alleles(seq, length: int, kind: str) -> tuple[int, ...]:
    try:
        items = list(seq)
    except TypeError:
        raise GenomeError(f"{kind} genome must be a sequence of {length} integers, got {seq!r}") from None
    if len(items) != length:
        raise GenomeError(f"{kind} genome must have {length} alleles, got {len(items)}")
    out = []
    for i, a in enumerate(items):
        if isinstance(a, (bool, np.bool_)) or not isinstance(a, (int, np.integer, float, np.floating)):
            raise GenomeError(
                f"{kind} genome allele {i} is {a!r}: alleles must be integers in {ALLELE_MIN}..{ALLELE_MAX}"
            )
        if isinstance(a, (float, np.floating)) and not float(a).is_integer():
            raise GenomeError(
                f"{kind} genome allele {i} is {a!r}: alleles must be integers in {ALLELE_MIN}..{ALLELE_MAX}"
            )
        ai = int(a)
        if not ALLELE_MIN <= ai <= ALLELE_MAX:
            raise GenomeError(
                f"{kind} genome allele {i} is {ai}: valid range is {ALLELE_MIN}..{ALLELE_MAX}"
            )
        out.append(ai)
    return tuple(out)


def _readonly(a) -> np.ndarray:
    arr = np.array(a, dtype=np.float64)
    arr.setflags(write=False)
    return arr


# --------------------------------------------------------------------------------------
# CPG genome (docs/model.md §2)


@dataclass(frozen=True)
class CPGParams:
    """Decoded neural parameters of the 12-neuron CPG (docs/model.md §2, alleles 0..22).

    Limb order 0=LH, 1=RH, 2=LF, 3=RF; neuron order 0=A (leg), 1=B (knee), 2=IN.
    """

    b: float  #: v gain
    gamma: float  #: v decay
    u0: float  #: sigmoid centre of the adaptation gate
    kappa: float  #: sigmoid slope
    a: float  #: adaptation strength
    bias: np.ndarray  #: shape (3,), c_A, c_B, c_IN
    drive: np.ndarray  #: shape (3,), d_A, d_B, d_IN (multiplies I_DC)
    intra: np.ndarray  #: shape (3, 3), W[k, l] from neuron l into neuron k, zero diagonal
    inter: np.ndarray  #: shape (4, 4), adj[i, j] from interneuron of limb j into limb i


@dataclass(frozen=True)
class BodyParams:
    """Decoded body-interface parameters (docs/model.md §2, alleles 23..31), in action units."""

    q_a_side: float  #: tilt feedback gain, side tilt into neuron A
    q_a_front: float  #: tilt feedback gain, front tilt into neuron A
    q_b_side: float  #: tilt feedback gain, side tilt into neuron B
    q_b_front: float  #: tilt feedback gain, front tilt into neuron B
    knee_amp: float  #: knee amplitude (per 0.1 s decision)
    leg_amp: float  #: leg (hip flexion) amplitude (per 0.1 s decision)
    knee_zero: float  #: knee zero angle theta_0,knee (action units, negative)
    leg_zero: float  #: leg zero angle theta_0,leg (action units)
    hip_angle: float  #: hip abduction angle theta_0,hip (action units, negative)


def _decode_cpg(g: tuple[int, ...]) -> tuple[CPGParams, BodyParams]:
    p = [a / 10 for a in g]

    def w2(x):  # inhibitory weights, -2.0 .. -0.2
        return -2.2 + 2 * x

    def w4(x):  # interneuron weights, -1.8 .. 1.8
        return -2.2 + 4 * x

    a_b, a_f, c00, c01, c10, c11 = (w2(p[i]) for i in range(5, 11))
    inter = [
        [0.0, a_b, c00, c01],
        [a_f, 0.0, c10, c11],
        [c00, c01, 0.0, a_b],
        [c10, c11, a_f, 0.0],
    ]
    intra = [
        [0.0, w2(p[17]), w4(p[18])],
        [w2(p[19]), 0.0, w4(p[20])],
        [w4(p[21]), w4(p[22]), 0.0],
    ]
    cpg = CPGParams(
        b=0.2 * p[0],
        gamma=0.1 * p[1],
        u0=p[2],
        kappa=5 * p[3],
        a=2 * p[4],
        bias=_readonly([1 + p[11], 1 + p[12], 1 + p[13]]),
        drive=_readonly([2 * (p[14] - 0.55), 2 * (p[15] - 0.55), 2 * (p[16] - 0.55)]),
        intra=_readonly(intra),
        inter=_readonly(inter),
    )
    body = BodyParams(
        q_a_side=p[23] - 0.55,
        q_a_front=p[24] - 0.55,
        q_b_side=p[25] - 0.55,
        q_b_front=p[26] - 0.55,
        knee_amp=0.5 * p[27],
        leg_amp=0.5 * p[28],
        knee_zero=-0.8 * p[29],
        leg_zero=0.5 * p[30],
        hip_angle=-0.3 * p[31],
    )
    return cpg, body


@dataclass(frozen=True)
class CPGGenome:
    """A 32-allele CPG + body genome.  Build with :meth:`from_alleles`."""

    alleles: tuple[int, ...]
    cpg: CPGParams = field(repr=False, compare=False)
    body: BodyParams = field(repr=False, compare=False)

    @classmethod
    def from_alleles(cls, seq: Iterable[int]) -> "CPGGenome":
        g = _check_alleles(seq, CPG_LENGTH, "CPG")
        cpg, body = _decode_cpg(g)
        return cls(alleles=g, cpg=cpg, body=body)

    def __str__(self) -> str:
        return ",".join(map(str, self.alleles))


# --------------------------------------------------------------------------------------
# Filter genome (docs/model.md §3)

#: Fixed filter neuron parameters (docs/model.md §3): a, b, gamma, kappa, u0, output threshold.
FILTER_A = 2.0
FILTER_B = 0.3
FILTER_GAMMA = 0.03
FILTER_KAPPA = 4.0
FILTER_U0 = 1.0
FILTER_THRESHOLD = 0.15
#: Impulse height of the stimulus before the low-pass (docs/model.md §3.3).
IMPULSE_HEIGHT = 100.0


@dataclass(frozen=True)
class FilterParams:
    """Decoded parameters of the 6-neuron input filter (docs/model.md §3)."""

    rate: float  #: Gamma, the low-pass rate in 1/cu (f = 0.16 * rate per step)
    bias: float  #: shared bias c of all six neurons
    gains: np.ndarray  #: shape (6,), input gains G_j on the low-passed stimulus
    weights: np.ndarray  #: shape (6, 6), W[i, j] from neuron j into i, zero diagonal
    output: np.ndarray  #: shape (4, 6), M[limb, neuron] into the CPG interneurons
    a: float = FILTER_A
    b: float = FILTER_B
    gamma: float = FILTER_GAMMA
    kappa: float = FILTER_KAPPA
    u0: float = FILTER_U0
    threshold: float = FILTER_THRESHOLD


def _decode_filter(g: tuple[int, ...]) -> FilterParams:
    p = [a / 10 for a in g]
    rate = 0.05 + 0.5 * p[61]
    bias = 2.5 - 0.5 * p[60]
    gains = [-1 + 2 * p[59 - j] for j in range(N_FILTER)]
    weights = np.zeros((N_FILTER, N_FILTER))
    k = 0
    for i in range(N_FILTER):
        for j in range(N_FILTER):
            if i != j:
                weights[i, j] = -1.2 + 1.2 * p[53 - k]
                k += 1
    output = [[-10 + 20 * p[6 * i + j] for j in range(N_FILTER)] for i in range(N_LIMBS)]
    return FilterParams(
        rate=rate,
        bias=bias,
        gains=_readonly(gains),
        weights=_readonly(weights),
        output=_readonly(output),
    )


@dataclass(frozen=True)
class FilterGenome:
    """A 62-allele input-filter genome.  Build with :meth:`from_alleles`."""

    alleles: tuple[int, ...]
    params: FilterParams = field(repr=False, compare=False)

    @classmethod
    def from_alleles(cls, seq: Iterable[int]) -> "FilterGenome":
        g = _check_alleles(seq, FILTER_LENGTH, "filter")
        return cls(alleles=g, params=_decode_filter(g))

    def __str__(self) -> str:
        return ",".join(map(str, self.alleles))


def parse_alleles(text: str) -> tuple[int, ...]:
    """Parse '3,9,4,...', '[3, 9, 4, ...]' or '3 9 4 ...' into integers (lengths not checked)."""
    cleaned = text.strip().strip("[]()")
    parts = [t for t in re.split(r"[,\s]+", cleaned) if t]
    out = []
    for i, t in enumerate(parts):
        try:
            v = float(t)
        except ValueError:
            raise GenomeError(f"allele {i} is {t!r}: alleles must be integers in {ALLELE_MIN}..{ALLELE_MAX}") from None
        if not v.is_integer():
            raise GenomeError(f"allele {i} is {t!r}: alleles must be integers in {ALLELE_MIN}..{ALLELE_MAX}")
        out.append(int(v))
    return tuple(out)


# --------------------------------------------------------------------------------------
# Genome files (docs/model.md §8, and corob's own JSON)


@dataclass(frozen=True)
class GenomeRecord:
    """One genome line of a file with the fitness tuple that follows it (empty if none)."""

    alleles: tuple[int, ...]
    fitness: tuple[float, ...]
    line: int  #: 1-based line number of the genome in its file

    @property
    def kind(self) -> str:
        """``'cpg'`` for 32 alleles, ``'filter'`` for 62."""
        return "cpg" if len(self.alleles) == CPG_LENGTH else "filter"

    def genome(self):
        """The decoded :class:`CPGGenome` or :class:`FilterGenome`."""
        if len(self.alleles) == CPG_LENGTH:
            return CPGGenome.from_alleles(self.alleles)
        return FilterGenome.from_alleles(self.alleles)


@dataclass(frozen=True)
class GenomeFile:
    """A parsed genome file.

    ``header`` holds the header fields found: ``body_parameters`` (the CPG genome of a
    filter-evolution file), ``base_period_cu`` and ``base_period_s`` (``Base period:``),
    ``params`` (the decoded dict the reference printed), ``inter_module``, ``intra_module``,
    ``bias``, ``drive_coeff``.  ``logbook`` has one dict a generation with keys ``gen``,
    ``evals``, ``std``, ``min``, ``avg``, ``max`` (the last four are tuples).
    """

    path: Path
    family: str
    header: dict
    logbook: list
    records: list

    def genomes(self) -> list:
        return [r.genome() for r in self.records]

    @property
    def cpg_genome(self) -> CPGGenome | None:
        """The CPG of a filter-evolution file's header, if present."""
        g = self.header.get("body_parameters")
        return None if g is None else CPGGenome.from_alleles(g)


def _family(name: str) -> str:
    if name.startswith("nsga_"):
        return "cpg_evolution_final" if name.endswith("_final.txt") else "cpg_evolution"
    if name.startswith("cpg_") and "alldata" in name:
        return "cpg_alldata"
    m = re.search(r"_brain\d+(_final\d?)?\.txt$", name)
    if m:
        return "filter_evolution" if m.group(1) is None else "filter_" + m.group(1).lstrip("_")
    if re.search(r"_cpg\d+_(dist|period|height|tilt|corrmax|corrind)\.txt$", name):
        return "grid"
    return "genomes"


def _literal(text: str, path: Path, lineno: int):
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        raise GenomeError(f"{path}:{lineno}: cannot parse {text[:60]!r} as a list or tuple") from None


_VEC = re.compile(r"\[([^\]]*)\]")


def _parse_logbook_line(line: str) -> dict:
    head = line.split("[", 1)[0].split()
    vecs = [tuple(float(x) for x in v.split()) for v in _VEC.findall(line)]
    return {"gen": int(head[0]), "evals": int(head[1]), "std": vecs[0], "min": vecs[1], "avg": vecs[2], "max": vecs[3]}


def _parse_header(lines: list[str], path: Path) -> dict:
    header: dict = {}
    i = 0
    while i < len(lines):
        line = lines[i].strip()
        if line.startswith("Matsuoka quadruped, body parameters:"):
            header["body_parameters"] = tuple(_literal(line.split(":", 1)[1], path, i + 1))
        elif line.startswith("{"):
            header["params"] = _literal(line, path, i + 1)
        elif line.startswith(("Inter-module:", "Intra-module:")):
            key = "inter_module" if line.startswith("Inter") else "intra_module"
            n = 4 if key == "inter_module" else 3
            rows = " ".join(x.strip() for x in lines[i + 1 : i + 1 + n])
            header[key] = np.array([float(x) for x in rows.replace("[", " ").replace("]", " ").split()]).reshape(n, n)
            i += n
        elif line.startswith(("Bias:", "Drive coeff:")):
            key = "bias" if line.startswith("Bias") else "drive_coeff"
            header[key] = np.array([float(x) for x in line.split(":", 1)[1].strip(" []").split()])
        elif line.startswith("Base period:"):
            cu = float(line.split(":", 1)[1])
            header["base_period_cu"] = cu
            header["base_period_s"] = units.cu_to_s(cu)
        i += 1
    return header


def read_genome_file(path) -> GenomeFile:
    """Read any genome file of the paper's formats (docs/model.md §8) or corob's own.

    Paper formats: genome lines are Python list literals, each optionally followed by a
    fitness tuple line; a header (filter-evolution files) and a logbook (a ``gen`` line then
    one line a generation) may come first.  corob's own: a JSON file with ``"genomes"``
    (a list of allele lists, or of objects with ``"alleles"`` and optional ``"fitness"``),
    or a preset JSON with ``"cpg"``; or plain text with one comma- or space-separated genome a line.

    Raises :class:`GenomeError` naming the file and line for anything malformed.
    """
    path = Path(path)
    if not path.exists():
        raise GenomeError(f"{path}: no such genome file")
    if path.is_dir():
        raise GenomeError(f"{path}: is a folder, not a genome file")
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark (Windows editors) is not content
    except UnicodeDecodeError:
        raise GenomeError(f"{path}: not a text file") from None
    except OSError as e:
        raise GenomeError(f"{path}: cannot read it ({e.strerror or e})") from None
    if path.suffix == ".json" or text.lstrip().startswith("{"):
        return _read_json(path, text)
    family = _family(path.name)
    if family == "grid":
        raise GenomeError(f"{path}: is a parameter grid (use corob.model.genome.read_grid), not a genome file")
    lines = text.splitlines()
    gen_at = next((i for i, l in enumerate(lines) if l.startswith("gen")), None)
    header, logbook = {}, []
    start = 0
    if gen_at is not None:
        header = _parse_header(lines[:gen_at], path)
        i = gen_at + 1
        while i < len(lines) and re.match(r"^\d+\s", lines[i]):
            try:
                logbook.append(_parse_logbook_line(lines[i]))
            except (ValueError, IndexError):
                raise GenomeError(f"{path}:{i + 1}: malformed logbook line") from None
            i += 1
        start = i
    elif lines and lines[0].startswith("Matsuoka"):
        raise GenomeError(f"{path}: header without a 'gen' logbook line")
    records = []
    pending = None
    for i in range(start, len(lines)):
        line = lines[i].strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("["):
            if pending is not None:
                records.append(GenomeRecord(pending[0], (), pending[1]))
            vals = _literal(line, path, i + 1)
            pending = (_check_record(vals, path, i + 1), i + 1)
        elif line.startswith("("):
            if pending is None:
                raise GenomeError(f"{path}:{i + 1}: fitness line without a genome line before it")
            fit = _literal(line, path, i + 1)
            if not isinstance(fit, tuple):
                fit = (fit,)
            records.append(GenomeRecord(pending[0], _fitness(fit, path, i + 1), pending[1]))
            pending = None
        elif re.match(r"^[\d\s,]+$", line):
            if pending is not None:
                records.append(GenomeRecord(pending[0], (), pending[1]))
                pending = None
            records.append(GenomeRecord(_check_record(parse_alleles(line), path, i + 1), (), i + 1))
        else:
            raise GenomeError(f"{path}:{i + 1}: expected a genome line ([..] or plain comma- or space-separated "
                              f"alleles) or a fitness (..) line, got {line[:60]!r}")
    if pending is not None:
        records.append(GenomeRecord(pending[0], (), pending[1]))
    if not records:
        raise GenomeError(f"{path}: no genome lines found")
    return GenomeFile(path=path, family=family, header=header, logbook=logbook, records=records)


def _fitness(values, path: Path, lineno: int) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in values)
    except (TypeError, ValueError):
        raise GenomeError(f"{path}:{lineno}: a fitness must be a tuple of numbers, got {values!r}"[:200]) from None


def _check_record(vals, path: Path, lineno: int) -> tuple[int, ...]:
    if not isinstance(vals, (list, tuple)):
        raise GenomeError(f"{path}:{lineno}: a genome must be a list of integers")
    n = len(vals)
    if n not in (CPG_LENGTH, FILTER_LENGTH):
        raise GenomeError(
            f"{path}:{lineno}: genome has {n} alleles; a CPG genome has {CPG_LENGTH}, a filter genome {FILTER_LENGTH}"
        )
    kind = "CPG" if n == CPG_LENGTH else "filter"
    try:
        return _check_alleles(vals, n, kind)
    except GenomeError as e:
        raise GenomeError(f"{path}:{lineno}: {e}") from None


def _read_json(path: Path, text: str) -> GenomeFile:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise GenomeError(f"{path}: invalid JSON ({e})") from None
    records = []
    if isinstance(doc, dict) and "genomes" in doc:
        if not isinstance(doc["genomes"], list):
            raise GenomeError(f"{path}: 'genomes' must be a list of genomes, got {type(doc['genomes']).__name__}")
        for k, item in enumerate(doc["genomes"]):
            alleles = item.get("alleles") if isinstance(item, dict) else item
            fitness = (item.get("fitness") or ()) if isinstance(item, dict) else ()
            if not isinstance(fitness, (list, tuple)):
                fitness = (fitness,)
            records.append(GenomeRecord(_check_record(alleles, path, k + 1), _fitness(fitness, path, k + 1), k + 1))
    elif isinstance(doc, dict) and "cpg" in doc:
        records.append(GenomeRecord(_check_record(doc["cpg"], path, 1), (), 1))
    else:
        raise GenomeError(f"{path}: JSON genome file needs a 'genomes' list or a 'cpg' genome")
    if not records:
        raise GenomeError(f"{path}: no genomes in file")
    header = {k: v for k, v in doc.items() if k not in ("genomes",)} if isinstance(doc, dict) else {}
    return GenomeFile(path=path, family="corob", header=header, logbook=[], records=records)


def read_grid(path) -> np.ndarray:
    """Read a 21 x 9 parameter grid (docs/model.md §8.5): rows I_DC = 0, 0.05, ..., 1; columns theta_C = -0.02 .. 0.02."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
        arr = np.array([[float(x) for x in l.split(",")] for l in lines[1:] if l.strip()])
    except (OSError, ValueError) as e:
        raise GenomeError(f"{path}: not a parameter grid ({e})") from None
    if arr.shape != (21, 9):
        raise GenomeError(f"{path}: grid must be 21 x 9, got {arr.shape}")
    return arr
