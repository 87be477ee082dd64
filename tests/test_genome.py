"""Tests for corob.model.genome: the two genome codecs (docs/model.md §2, 3) and the genome-file reader (docs/model.md §8).

The decoding tables are written out again here, independently of the library, and every
decoded field is checked against them; the reader is run over all 410 of the paper's files.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

import corob
from corob.model import genome as G
from corob.model.genome import CPGGenome, FilterGenome, GenomeError

PAPER = Path(corob.__file__).parent / "data" / "paper"

# docs/model.md §2.1 and 8.7: N1-1, its decoded header, and its best filter (docs/model.md §3).
N11 = [3, 9, 4, 1, 7, 7, 4, 4, 10, 10, 3, 10, 1, 1, 8, 2, 1, 10, 2, 10, 10, 9, 5, 7, 9, 8, 9, 9, 6, 8, 9, 1]
N11_FILTER = [7, 2, 6, 4, 7, 9, 8, 3, 8, 5, 5, 4, 10, 2, 5, 6, 1, 3, 8, 5, 10, 3, 10, 6, 5, 5, 10, 7, 1, 9, 6,
              6, 10, 5, 4, 10, 9, 9, 5, 6, 7, 4, 10, 6, 9, 4, 8, 6, 9, 6, 9, 8, 3, 4, 1, 5, 6, 5, 10, 4, 8, 1]

# The CPG table of docs/model.md §2, one row per decoded scalar: (accessor, allele, formula of p, range).
W2 = (lambda p: -2.2 + 2 * p, (-2.0, -0.2))
W4 = (lambda p: -2.2 + 4 * p, (-1.8, 1.8))
CPG_TABLE = [
    (lambda g: g.cpg.b, 0, lambda p: 0.2 * p, (0.02, 0.2)),
    (lambda g: g.cpg.gamma, 1, lambda p: 0.1 * p, (0.01, 0.1)),
    (lambda g: g.cpg.u0, 2, lambda p: p, (0.1, 1.0)),
    (lambda g: g.cpg.kappa, 3, lambda p: 5 * p, (0.5, 5.0)),
    (lambda g: g.cpg.a, 4, lambda p: 2 * p, (0.2, 2.0)),
    # inter-limb: allele 5 a_b -> adj[0,1], adj[2,3]; 6 a_f -> adj[1,0], adj[3,2]; 7 c00 -> adj[0,2], adj[2,0];
    # 8 c01 -> adj[0,3], adj[2,1]; 9 c10 -> adj[1,2], adj[3,0]; 10 c11 -> adj[1,3], adj[3,1]
    *[(lambda g, ij=ij: g.cpg.inter[ij], allele, *W2)
      for allele, pair in [(5, [(0, 1), (2, 3)]), (6, [(1, 0), (3, 2)]), (7, [(0, 2), (2, 0)]),
                           (8, [(0, 3), (2, 1)]), (9, [(1, 2), (3, 0)]), (10, [(1, 3), (3, 1)])]
      for ij in pair],
    *[(lambda g, k=k: g.cpg.bias[k], 11 + k, lambda p: 1 + p, (1.1, 2.0)) for k in range(3)],
    *[(lambda g, k=k: g.cpg.drive[k], 14 + k, lambda p: 2 * (p - 0.55), (-0.9, 0.9)) for k in range(3)],
    (lambda g: g.cpg.intra[0, 1], 17, *W2),  # W[A<-B]
    (lambda g: g.cpg.intra[0, 2], 18, *W4),  # W[A<-IN]
    (lambda g: g.cpg.intra[1, 0], 19, *W2),  # W[B<-A]
    (lambda g: g.cpg.intra[1, 2], 20, *W4),  # W[B<-IN]
    (lambda g: g.cpg.intra[2, 0], 21, *W4),  # W[IN<-A]
    (lambda g: g.cpg.intra[2, 1], 22, *W4),  # W[IN<-B]
    (lambda g: g.body.q_a_side, 23, lambda p: p - 0.55, (-0.45, 0.45)),
    (lambda g: g.body.q_a_front, 24, lambda p: p - 0.55, (-0.45, 0.45)),
    (lambda g: g.body.q_b_side, 25, lambda p: p - 0.55, (-0.45, 0.45)),
    (lambda g: g.body.q_b_front, 26, lambda p: p - 0.55, (-0.45, 0.45)),
    (lambda g: g.body.knee_amp, 27, lambda p: 0.5 * p, (0.05, 0.5)),
    (lambda g: g.body.leg_amp, 28, lambda p: 0.5 * p, (0.05, 0.5)),
    (lambda g: g.body.knee_zero, 29, lambda p: -0.8 * p, (-0.8, -0.08)),
    (lambda g: g.body.leg_zero, 30, lambda p: 0.5 * p, (0.05, 0.5)),
    (lambda g: g.body.hip_angle, 31, lambda p: -0.3 * p, (-0.3, -0.03)),
]

# The filter table of docs/model.md §3 (scalars and gains; W and M are checked position by position below).
FILTER_TABLE = [
    (lambda f: f.params.rate, 61, lambda p: 0.05 + 0.5 * p, (0.10, 0.55)),
    (lambda f: f.params.bias, 60, lambda p: 2.5 - 0.5 * p, (2.00, 2.45)),
    *[(lambda f, j=j: f.params.gains[j], 59 - j, lambda p: -1 + 2 * p, (-0.8, 1.0)) for j in range(6)],
]


def off_diagonal_positions(n=6):
    """Row-major (i, j), i != j: the order of the filter's W alleles (docs/model.md §3)."""
    return [(i, j) for i in range(n) for j in range(n) if i != j]


# --- the CPG genome (docs/model.md §2) --------------------------------------------------------


def test_decoded_example_of_model_2_1():
    g = CPGGenome.from_alleles(N11)
    c = g.cpg
    assert (c.b, c.gamma, c.u0, c.kappa, c.a) == pytest.approx((0.06, 0.09, 0.4, 0.5, 1.4))
    np.testing.assert_allclose(c.inter, [[0, -0.8, -1.4, -0.2],
                                         [-1.4, 0, -0.2, -1.6],
                                         [-1.4, -0.2, 0, -0.8],
                                         [-0.2, -1.6, -1.4, 0]], atol=1e-12)
    np.testing.assert_allclose(c.intra, [[0, -0.2, -1.4], [-0.2, 0, 1.8], [1.4, -0.2, 0]], atol=1e-12)
    np.testing.assert_allclose(c.bias, [2.0, 1.1, 1.1], atol=1e-12)
    np.testing.assert_allclose(c.drive, [0.5, -0.7, -0.9], atol=1e-12)
    assert c.inter.shape == (4, 4) and c.intra.shape == (3, 3)
    assert c.bias.shape == c.drive.shape == (3,)


def test_decoded_body_of_the_example():
    # Alleles 23..31 of N1-1 are 7, 9, 8, 9, 9, 6, 8, 9, 1 (docs/model.md §2 table, 2.3's fake-env check).
    b = CPGGenome.from_alleles(N11).body
    got = (b.q_a_side, b.q_a_front, b.q_b_side, b.q_b_front, b.knee_amp, b.leg_amp, b.knee_zero, b.leg_zero,
           b.hip_angle)
    assert got == pytest.approx((0.15, 0.35, 0.25, 0.35, 0.45, 0.3, -0.64, 0.45, -0.03))


@pytest.mark.parametrize("seed", range(5))
def test_every_cpg_field_follows_the_table(seed):
    alleles = np.random.default_rng(seed).integers(1, 11, 32)
    g = CPGGenome.from_alleles(alleles)
    for get, idx, formula, _ in CPG_TABLE:
        assert get(g) == pytest.approx(formula(alleles[idx] / 10), abs=1e-12), f"allele {idx}"
    np.testing.assert_array_equal(np.diag(g.cpg.inter), 0)
    np.testing.assert_array_equal(np.diag(g.cpg.intra), 0)


def test_table_covers_every_cpg_allele_and_every_matrix_entry():
    assert sorted({row[1] for row in CPG_TABLE}) == list(range(32))
    # 12 inter-limb off-diagonal entries, 6 intra-limb ones: all reached by the table.
    assert len([r for r in CPG_TABLE if 5 <= r[1] <= 10]) == 12


def test_inter_limb_matrix_is_fore_aft_symmetric():
    # docs/model.md §2.1: swapping the hind and front pairs (0<->2, 1<->3) leaves adj unchanged.
    adj = CPGGenome.from_alleles(np.random.default_rng(9).integers(1, 11, 32)).cpg.inter
    perm = [2, 3, 0, 1]
    np.testing.assert_array_equal(adj[np.ix_(perm, perm)], adj)


@pytest.mark.parametrize("allele", [1, 10])
def test_cpg_range_ends_are_reached_by_alleles_1_and_10(allele):
    g = CPGGenome.from_alleles([allele] * 32)
    for get, idx, formula, (lo, hi) in CPG_TABLE:
        value = get(g)
        end = formula(allele / 10)
        assert min(lo, hi) - 1e-12 <= value <= max(lo, hi) + 1e-12, f"allele {idx}"
        assert value == pytest.approx(end, abs=1e-12)
        assert value == pytest.approx(lo if abs(end - lo) < abs(end - hi) else hi, abs=1e-12), f"allele {idx}"


def test_all_decoded_cpg_values_lie_in_the_code_ranges():
    rng = np.random.default_rng(11)
    for _ in range(50):
        g = CPGGenome.from_alleles(rng.integers(1, 11, 32))
        for get, idx, _, (lo, hi) in CPG_TABLE:
            assert lo - 1e-12 <= get(g) <= hi + 1e-12, f"allele {idx}"


def test_decoded_arrays_are_read_only():
    c = CPGGenome.from_alleles(N11).cpg
    for a in (c.bias, c.drive, c.intra, c.inter):
        with pytest.raises(ValueError):
            a[0] = 0.0


# --- the filter genome (docs/model.md §3) -----------------------------------------------------


def test_decoded_filter_example_of_model_3():
    p = FilterGenome.from_alleles(N11_FILTER).params
    assert p.rate == pytest.approx(0.1)
    assert p.bias == pytest.approx(2.1)
    np.testing.assert_allclose(p.gains, [-0.2, 1.0, 0.0, 0.2, 0.0, -0.8], atol=1e-12)
    assert p.weights.shape == (6, 6) and p.output.shape == (4, 6)
    # The fixed parameters of docs/model.md §3.
    assert (p.a, p.b, p.gamma, p.kappa, p.u0, p.threshold) == (2.0, 0.3, 0.03, 4.0, 1.0, 0.15)


@pytest.mark.parametrize("seed", range(3))
def test_filter_fields_follow_the_table(seed):
    alleles = np.random.default_rng(seed).integers(1, 11, 62)
    f = FilterGenome.from_alleles(alleles)
    for get, idx, formula, _ in FILTER_TABLE:
        assert get(f) == pytest.approx(formula(alleles[idx] / 10), abs=1e-12), f"allele {idx}"
    for k, (i, j) in enumerate(off_diagonal_positions()):
        assert f.params.weights[i, j] == pytest.approx(-1.2 + 1.2 * alleles[53 - k] / 10, abs=1e-12)
    np.testing.assert_array_equal(np.diag(f.params.weights), 0)
    for i in range(4):
        for j in range(6):
            assert f.params.output[i, j] == pytest.approx(-10 + 20 * alleles[6 * i + j] / 10, abs=1e-12)


@pytest.mark.parametrize("k", range(30))
def test_kth_off_diagonal_weight_comes_from_allele_53_minus_k(k):
    alleles = [5] * 62
    alleles[53 - k] = 10  # weight 0; every other weight -0.6
    w = FilterGenome.from_alleles(alleles).params.weights
    expect = np.where(np.eye(6, dtype=bool), 0.0, -0.6)
    expect[off_diagonal_positions()[k]] = 0.0
    np.testing.assert_allclose(w, expect, atol=1e-12)


def test_output_matrix_entry_i_j_is_allele_6i_plus_j():
    for i in range(4):
        for j in range(6):
            alleles = [5] * 62  # M = 0 everywhere ...
            alleles[6 * i + j] = 10  # ... but M[i, j] = 10
            m = FilterGenome.from_alleles(alleles).params.output
            expect = np.zeros((4, 6))
            expect[i, j] = 10.0
            np.testing.assert_allclose(m, expect, atol=1e-12)


@pytest.mark.parametrize("allele", [1, 10])
def test_filter_ranges_at_alleles_1_and_10(allele):
    f = FilterGenome.from_alleles([allele] * 62)
    p = f.params
    for get, idx, formula, (lo, hi) in FILTER_TABLE:
        assert get(f) == pytest.approx(formula(allele / 10), abs=1e-12), f"allele {idx}"
        assert lo - 1e-12 <= get(f) <= hi + 1e-12, f"allele {idx}"
    off = ~np.eye(6, dtype=bool)
    w_end, m_end = (-1.08, -8.0) if allele == 1 else (0.0, 10.0)
    np.testing.assert_allclose(p.weights[off], w_end, atol=1e-12)
    np.testing.assert_allclose(p.output, m_end, atol=1e-12)
    assert p.rate == pytest.approx(0.10 if allele == 1 else 0.55)
    assert p.bias == pytest.approx(2.45 if allele == 1 else 2.0)


def test_all_decoded_filter_values_lie_in_the_code_ranges():
    rng = np.random.default_rng(12)
    off = ~np.eye(6, dtype=bool)
    for _ in range(50):
        p = FilterGenome.from_alleles(rng.integers(1, 11, 62)).params
        assert 0.1 - 1e-12 <= p.rate <= 0.55 + 1e-12
        assert 2.0 - 1e-12 <= p.bias <= 2.45 + 1e-12
        assert np.all((p.gains >= -0.8 - 1e-12) & (p.gains <= 1.0 + 1e-12))
        assert np.all((p.weights[off] >= -1.08 - 1e-12) & (p.weights[off] <= 1e-12))
        assert np.all((p.output >= -8 - 1e-12) & (p.output <= 10 + 1e-12))


# --- alleles: round trip and refusals (docs/model.md §11.1 item 1) ------------------------------------


@pytest.mark.parametrize("cls, alleles", [(CPGGenome, N11), (FilterGenome, N11_FILTER)])
def test_alleles_round_trip(cls, alleles):
    g = cls.from_alleles(alleles)
    assert g.alleles == tuple(alleles)
    assert all(type(a) is int for a in g.alleles)
    assert cls.from_alleles(g.alleles) == g
    assert cls.from_alleles(np.array(alleles, dtype=np.int64)) == g
    assert G.parse_alleles(str(g)) == g.alleles
    assert G.parse_alleles(str(list(alleles))) == g.alleles
    assert G.parse_alleles(" ".join(map(str, alleles))) == g.alleles


def test_genomes_with_different_alleles_differ():
    other = list(N11)
    other[31] = 2
    assert CPGGenome.from_alleles(other) != CPGGenome.from_alleles(N11)


@pytest.mark.parametrize("cls, n", [(CPGGenome, 32), (FilterGenome, 62)])
@pytest.mark.parametrize("delta", [-1, 1, None])
def test_wrong_length_is_refused(cls, n, delta):
    length = 0 if delta is None else n + delta
    with pytest.raises(GenomeError, match=str(n)):
        cls.from_alleles([5] * length)


def test_genome_error_is_a_value_error():
    assert issubclass(GenomeError, ValueError)


def test_a_non_sequence_is_refused():
    with pytest.raises(GenomeError):
        CPGGenome.from_alleles(5)


@pytest.mark.parametrize("cls, n", [(CPGGenome, 32), (FilterGenome, 62)])
@pytest.mark.parametrize("bad", [2.5, "x", None, True, 0, 11, -3, float("nan")])
@pytest.mark.parametrize("index", [0, 7, -1])
def test_bad_allele_is_refused_naming_index_and_range(cls, n, bad, index):
    alleles = [5] * n
    alleles[index] = bad
    where = index % n
    with pytest.raises(GenomeError) as info:
        cls.from_alleles(alleles)
    msg = str(info.value)
    assert f"allele {where} " in msg
    assert "1..10" in msg


# --- the paper's files (docs/model.md §8) -----------------------------------------------------


@pytest.fixture(scope="module")
def paper_files():
    """Every .txt file of the paper data: name -> GenomeFile, or the (21, 9) array of a grid."""
    out = {}
    for p in sorted(PAPER.glob("*.txt")):
        if G._family(p.name) == "grid":
            out[p.name] = G.read_grid(p)
        else:
            out[p.name] = G.read_genome_file(p)
    return out


def _of(files, family):
    return {k: v for k, v in files.items() if not isinstance(v, np.ndarray) and v.family == family}


def test_every_paper_file_loads(paper_files):
    assert len(paper_files) == 410
    grids = [k for k, v in paper_files.items() if isinstance(v, np.ndarray)]
    assert len(grids) == 39 * 6
    assert all(paper_files[k].shape == (21, 9) for k in grids)
    families = {}
    for v in paper_files.values():
        if not isinstance(v, np.ndarray):
            families[v.family] = families.get(v.family, 0) + 1
    assert families == {"cpg_evolution": 10, "cpg_evolution_final": 10, "cpg_alldata": 4,
                        "filter_evolution": 38, "filter_final": 38, "filter_final2": 38, "filter_final3": 38}


def test_a_grid_is_not_a_genome_file():
    with pytest.raises(GenomeError, match="read_grid"):
        G.read_genome_file(PAPER / "unity_run1_cpg1_period.txt")


def test_grid_values(paper_files):
    # docs/model.md §8.6: N1-1's header T0 (0.26667 s) is the notilt I_DC=0.5 cell [10, 4] of its period grid.
    assert paper_files["unity_run1_cpg1_period.txt"][10, 4] == pytest.approx(5.12 / 19.2)
    corrind = paper_files["unity_run1_cpg1_corrind.txt"]
    assert np.all(np.isin(corrind, [0, 1, 2, 3, 6, 7, 11]))


def test_read_grid_refuses_a_genome_file():
    with pytest.raises(GenomeError, match="grid"):
        G.read_grid(PAPER / "nsga_unity_t4_g200_1.txt")


def test_cpg_evolution_files(paper_files):
    files = _of(paper_files, "cpg_evolution")
    assert len(files) == 10
    for name, f in files.items():
        assert len(f.records) == 168, name
        assert all(r.kind == "cpg" and len(r.fitness) == 4 for r in f.records)
        assert [row["gen"] for row in f.logbook] == list(range(200))
        assert all(row["evals"] == 168 for row in f.logbook[1:])
        assert all(len(row[k]) == 4 for row in f.logbook for k in ("std", "min", "avg", "max"))
        # docs/model.md §7: the final population is sorted ascending by F4.
        f4 = [r.fitness[3] for r in f.records]
        assert f4 == sorted(f4)
        # Genome lines after 1 header + 200 logbook lines, every other line.
        assert [r.line for r in f.records] == list(range(202, 202 + 2 * 168, 2))


def test_final_files_repeat_the_final_population(paper_files):
    files = _of(paper_files, "cpg_evolution_final")
    assert len(files) == 10
    for name, f in files.items():
        assert len(f.records) == 168 and f.logbook == []
        assert all(len(r.fitness) == 4 for r in f.records)
        evo = paper_files[name.replace("_final", "")]
        assert [r.alleles for r in f.records] == [r.alleles for r in evo.records], name


def test_710_unique_final_cpgs_match_the_alldata_files(paper_files):
    total = 0
    for body, prefix, stem, expect in (("normal", "nsga_unity_", "cpg_alldata", 348),
                                       ("short", "nsga_unityshort_", "cpg_short_alldata", 362)):
        per_run = [{r.alleles for r in paper_files[f"{prefix}t4_g200_{run}.txt"].records} for run in range(1, 6)]
        assert sum(len(s) for s in per_run) == expect, body
        assert all(59 <= len(s) <= 80 for s in per_run)
        for tilt in ("forward", "notilt"):
            f = paper_files[f"{stem}_5runs_{tilt}.txt"]
            assert len(f.records) == expect
            assert all(len(r.fitness) == 17 for r in f.records)
            # Runs concatenated, unique genomes of each in lexicographic order; the last column is the run.
            for run, genomes in enumerate(per_run, start=1):
                rows = [r.alleles for r in f.records if r.fitness[16] == run]
                assert rows == sorted(genomes), (body, tilt, run)
        total += expect
    assert total == 710


def test_filter_evolution_files(paper_files):
    files = _of(paper_files, "filter_evolution")
    assert len(files) == 38
    assert "unity_run3_brain4.txt" not in files and "unityshort_run4_brain4.txt" not in files
    for name, f in files.items():
        assert len(f.records) == 92, name
        assert all(r.kind == "filter" and len(r.fitness) == 3 for r in f.records)
        assert [row["gen"] for row in f.logbook] == list(range(150))
        assert all(len(row[k]) == 3 for row in f.logbook for k in ("std", "min", "avg", "max"))
        h = f.header
        assert h["base_period_s"] == pytest.approx(h["base_period_cu"] / 19.2, rel=1e-15)
        # The header's CPG decodes to what the authors' code printed beside it.
        c = f.cpg_genome.cpg
        assert len(h["body_parameters"]) == 32
        np.testing.assert_allclose(h["inter_module"], c.inter, atol=1e-9)
        np.testing.assert_allclose(h["intra_module"], c.intra, atol=1e-9)
        np.testing.assert_allclose(h["bias"], c.bias, atol=1e-9)
        np.testing.assert_allclose(h["drive_coeff"], c.drive, atol=1e-9)
        p = h["params"]
        assert (p["b"], p["gam"], p["x0"], p["c"], p["a"]) == pytest.approx((c.b, c.gamma, c.u0, c.kappa, c.a))


def test_n1_1_header(paper_files):
    f = paper_files["unity_run1_brain1.txt"]
    assert f.cpg_genome.alleles == tuple(N11)
    assert f.header["base_period_cu"] == 5.12
    assert f.header["base_period_s"] == pytest.approx(0.26667, abs=1e-5)
    final3 = paper_files["unity_run1_brain1_final3.txt"]
    assert N11_FILTER in [list(r.alleles) for r in final3.records]


@pytest.mark.parametrize("family, width", [("filter_final", 3), ("filter_final2", 6), ("filter_final3", 10)])
def test_filter_final_files(paper_files, family, width):
    files = _of(paper_files, family)
    assert len(files) == 38
    for name, f in files.items():
        assert len(f.records) == 92, name
        assert all(r.kind == "filter" and len(r.fitness) == width for r in f.records)


def test_records_decode(paper_files):
    f = paper_files["unity_run1_brain1.txt"]
    gs = f.genomes()
    assert len(gs) == 92 and all(isinstance(g, FilterGenome) for g in gs)
    cpgs = paper_files["nsga_unity_t4_g200_1_final.txt"].genomes()
    assert len(cpgs) == 168 and all(isinstance(g, CPGGenome) for g in cpgs)


# --- broken files: GenomeError naming the file and line -------------------------------


GOOD = str(N11)


def _write(tmp_path, name, content):
    p = tmp_path / name
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content)
    return p


@pytest.mark.parametrize("content, line", [
    (f"{GOOD}\n(1.0, 2.0)\n{GOOD[:40]}\n", 3),                      # a truncated list
    (f"{GOOD}\n{str(N11[:31])}\n", 2),                               # 31 alleles
    (f"{GOOD}\n(1.0, 2.0)\n(3.0, 4.0)\n", 3),                        # a fitness line with no genome
    ("(1.0, 2.0)\n", 1),                                             # the same, first line
    (f"{GOOD}\n{str(N11[:5] + [11] + N11[6:])}\n", 2),               # an allele 11
    (f"{GOOD}\n{str(N11[:5] + [0] + N11[6:])}\n", 2),                # an allele 0
    (f"{GOOD}\n{str(N11[:5] + [2.5] + N11[6:])}\n", 2),              # a non-integer allele
    (f"{GOOD}\nhello world\n", 2),                                   # a stray line
    (",".join(map(str, N11[:5] + [11] + N11[6:])) + "\n", 1),        # plain text, allele 11
    (f"# comment\n\n{','.join(map(str, N11[:31]))}\n", 3),           # plain text, 31 alleles
])
def test_broken_file_names_file_and_line(tmp_path, content, line):
    p = _write(tmp_path, "broken.txt", content)
    with pytest.raises(GenomeError) as info:
        G.read_genome_file(p)
    msg = str(info.value)
    assert str(p) in msg
    assert f"{p}:{line}:" in msg


def test_bad_allele_message_names_allele_and_range(tmp_path):
    p = _write(tmp_path, "bad.txt", f"{str(N11[:5] + [11] + N11[6:])}\n")
    with pytest.raises(GenomeError, match=r"allele 5 .*1\.\.10"):
        G.read_genome_file(p)


@pytest.mark.parametrize("name, content", [
    ("binary.txt", bytes(range(256)) * 4),
    ("binary_utf8.txt", b"\x00\x01\x02\x03genome\x00\n"),
    ("empty.txt", ""),
    ("blank.txt", "\n\n  \n# only a comment\n"),
    ("invalid.json", '{"genomes": [[1, 2,'),
    ("bad.json", '{"something": 1}'),
    ("list.json", "[1, 2, 3]"),
    ("short.json", '{"genomes": [[1, 2, 3]]}'),
    ("notalist.json", '{"genomes": [5]}'),
    ("nogenomes.json", '{"genomes": []}'),
])
def test_other_broken_files_name_the_file(tmp_path, name, content):
    p = _write(tmp_path, name, content)
    with pytest.raises(GenomeError, match=re.escape(str(p))):
        G.read_genome_file(p)


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(GenomeError, match="no such"):
        G.read_genome_file(tmp_path / "nothing.txt")
    with pytest.raises(GenomeError, match="folder"):
        G.read_genome_file(tmp_path)


@pytest.mark.parametrize("name, content", [
    ("scalar.json", '{"genomes": 5}'),
    ("badfit.json", json.dumps({"genomes": [{"alleles": N11, "fitness": ["x"]}]})),
])
def test_malformed_corob_json_is_a_genome_error(tmp_path, name, content):
    # The reader promises GenomeError for anything malformed, not a bare TypeError/ValueError.
    p = _write(tmp_path, name, content)
    with pytest.raises(GenomeError, match=re.escape(str(p))):
        G.read_genome_file(p)


@pytest.mark.parametrize("fitness", ["(1.0, 'x')", "(1.0, [2.0])"])
def test_malformed_fitness_tuple_is_a_genome_error(tmp_path, fitness):
    p = _write(tmp_path, "fit.txt", f"{GOOD}\n{fitness}\n")
    with pytest.raises(GenomeError, match=re.escape(f"{p}:2")):
        G.read_genome_file(p)


# --- corob's own formats --------------------------------------------------------------


def test_corob_json_format(tmp_path):
    doc = {"genomes": [N11, {"alleles": N11_FILTER, "fitness": [0.5, 0.25]}, {"alleles": N11}],
           "note": "made by a test"}
    f = G.read_genome_file(_write(tmp_path, "mine.json", json.dumps(doc)))
    assert f.family == "corob"
    assert [r.alleles for r in f.records] == [tuple(N11), tuple(N11_FILTER), tuple(N11)]
    assert [r.kind for r in f.records] == ["cpg", "filter", "cpg"]
    assert [r.fitness for r in f.records] == [(), (0.5, 0.25), ()]
    assert [r.line for r in f.records] == [1, 2, 3]
    assert f.header["note"] == "made by a test"
    assert f.logbook == []


def test_json_detected_by_content_without_suffix(tmp_path):
    f = G.read_genome_file(_write(tmp_path, "mine.txt", json.dumps({"genomes": [N11]})))
    assert f.family == "corob" and f.records[0].alleles == tuple(N11)


def test_preset_json_with_a_cpg(tmp_path):
    f = G.read_genome_file(_write(tmp_path, "preset.json", json.dumps({"cpg": N11, "name": "N1-1"})))
    assert [r.alleles for r in f.records] == [tuple(N11)]
    assert f.genomes()[0] == CPGGenome.from_alleles(N11)


def test_json_with_a_bad_allele_names_file_and_position(tmp_path):
    bad = N11[:3] + [11] + N11[4:]
    p = _write(tmp_path, "bad.json", json.dumps({"genomes": [N11, bad]}))
    with pytest.raises(GenomeError, match=re.escape(f"{p}:2: ") + r".*allele 3 .*1\.\.10"):
        G.read_genome_file(p)


def test_plain_text_lines(tmp_path):
    text = ("# two CPGs and a filter\n"
            + ",".join(map(str, N11)) + "\n\n"
            + " ".join(map(str, N11_FILTER)) + "\n"
            + ", ".join(map(str, N11)) + "\n")
    f = G.read_genome_file(_write(tmp_path, "plain.txt", text))
    assert [r.alleles for r in f.records] == [tuple(N11), tuple(N11_FILTER), tuple(N11)]
    assert [r.line for r in f.records] == [2, 4, 5]
    assert all(r.fitness == () for r in f.records)


def test_list_literals_with_and_without_fitness(tmp_path):
    text = f"{GOOD}\n(1.0, 2.0, 3.0, 4.0)\n{GOOD}\n{str(N11_FILTER)}\n(0.5, 0.5, 0.5)\n"
    f = G.read_genome_file(_write(tmp_path, "lists.txt", text))
    assert [r.fitness for r in f.records] == [(1.0, 2.0, 3.0, 4.0), (), (0.5, 0.5, 0.5)]
    assert [r.line for r in f.records] == [1, 3, 4]
    assert f.family == "genomes" and f.header == {} and f.logbook == []


def test_read_grid_refuses_broken_grids(tmp_path):
    good = (PAPER / "unity_run1_cpg1_period.txt").read_text().splitlines()
    cases = {
        "short.txt": "\n".join(good[:-1]) + "\n",            # 20 rows
        "narrow.txt": "\n".join(l.rsplit(",", 1)[0] for l in good) + "\n",  # 8 columns
        "words.txt": "\n".join(good[:5] + ["a,b,c,d,e,f,g,h,i"] + good[6:]) + "\n",
    }
    for name, text in cases.items():
        p = tmp_path / name
        p.write_text(text)
        with pytest.raises(GenomeError, match=re.escape(str(p))):
            G.read_grid(p)
    with pytest.raises(GenomeError):
        G.read_grid(tmp_path / "missing_cpg1_period.txt")
