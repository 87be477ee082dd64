"""Tests for the ``corob`` command line (corob.cli): cpg-props and champions.

Run in-process through ``corob.cli.main`` with capsys, and once as a real process to prove
the console entry point works.  Bad input must give exit status 2 and one line on stderr.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from corob import units
from corob.cli import main
from corob.measures import analysis
from corob.measures.disembodied import cpg_properties

N11 = [3, 9, 4, 1, 7, 7, 4, 4, 10, 10, 3, 10, 1, 1, 8, 2, 1, 10, 2, 10, 10, 9, 5, 7, 9, 8, 9, 9, 6, 8, 9, 1]
N54 = [2, 7, 5, 2, 3, 3, 4, 4, 10, 10, 3, 3, 10, 8, 10, 10, 10, 10, 1, 4, 10, 8, 3, 7, 7, 10, 4, 7, 4, 8, 9, 2]
S34 = [1, 10, 1, 2, 8, 5, 5, 3, 10, 10, 5, 9, 8, 8, 9, 6, 4, 9, 1, 2, 8, 8, 5, 9, 10, 7, 2, 10, 2, 1, 1, 2]
N11_FILTER = [7, 2, 6, 4, 7, 9, 8, 3, 8, 5, 5, 4, 10, 2, 5, 6, 1, 3, 8, 5, 10, 3, 10, 6, 5, 5, 10, 7, 1, 9, 6,
              6, 10, 5, 4, 10, 9, 9, 5, 6, 7, 4, 10, 6, 9, 4, 8, 6, 9, 6, 9, 8, 3, 4, 1, 5, 6, 5, 10, 4, 8, 1]
# In file order, with a duplicate: the true periods are the recorded T0 plus one (docs/model.md §8.7).
GENOMES = [N11, N54, N11, S34]
PERIODS = [33, 27, 33, 52]
KEYS = {"genome", "period_s", "period_steps", "corrmax", "corrind", "gait"}


def genome_str(g):
    return ",".join(map(str, g))


@pytest.fixture
def paper_format_file(tmp_path):
    """Genome lines with fitness tuples, as the paper's files (docs/model.md §8)."""
    p = tmp_path / "cpgs.txt"
    p.write_text("".join(f"{g}\n(1.0, 2.0, 3.0, 4.0)\n" for g in GENOMES))
    return p


def run_cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc, out, err, *fragments):
    assert rc == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith("corob ")
    assert "error" in lines[0]
    for f in fragments:
        assert f in lines[0], (f, lines[0])


# --- cpg-props -------------------------------------------------------------------------


def test_cpg_props_json_one_object_per_genome_line_in_order(capsys, paper_format_file):
    rc, out, err = run_cli(capsys, "cpg-props", paper_format_file, "--json")
    assert rc == 0 and err == ""
    rows = [json.loads(line) for line in out.splitlines()]
    assert len(rows) == len(GENOMES)
    assert all(set(r) == KEYS for r in rows)
    assert [r["genome"] for r in rows] == [genome_str(g) for g in GENOMES]
    assert [r["period_steps"] for r in rows] == PERIODS
    for r in rows:
        assert r["period_s"] == pytest.approx(units.steps_to_s(r["period_steps"]))
        assert r["gait"] in analysis.GAITS
        assert isinstance(r["corrind"], int) and 0 <= r["corrmax"] <= 1
        assert r["gait"] == analysis.gait_label(r["corrmax"], r["corrind"])
    assert rows[0] == rows[2]  # the duplicate is measured again, identically


def test_cpg_props_equals_the_library(capsys, paper_format_file):
    rc, out, _ = run_cli(capsys, "cpg-props", paper_format_file, "--json", "--i-dc", "1.0", "--seed", "5",
                         "--burn-in", "200", "--steps", "1200")
    assert rc == 0
    want = [p.as_dict() for p in cpg_properties(GENOMES, i_dc=1.0, seed=5, burn_in=200, steps=1200)]
    assert [json.loads(line) for line in out.splitlines()] == want
    rc, default_out, _ = run_cli(capsys, "cpg-props", paper_format_file, "--json")
    assert default_out != out  # the options really were passed on


def test_max_lag_bounds_the_lag(capsys, paper_format_file):
    rc, out, _ = run_cli(capsys, "cpg-props", paper_format_file, "--json", "--max-lag", "20")
    assert rc == 0
    rows = [json.loads(line) for line in out.splitlines()]
    assert all(r["period_steps"] <= 20 for r in rows)
    assert rows[0]["period_steps"] != 33
    rc, out, _ = run_cli(capsys, "cpg-props", paper_format_file, "--json", "--max-lag", "33")
    assert json.loads(out.splitlines()[0])["period_steps"] == 33  # inclusive


def test_cpg_props_plain_output(capsys, paper_format_file):
    rc, out, err = run_cli(capsys, "cpg-props", paper_format_file)
    assert rc == 0 and err == ""
    lines = out.splitlines()
    assert len(lines) == len(GENOMES)
    for line, g, steps in zip(lines, GENOMES, PERIODS):
        assert line.split()[0] == genome_str(g)
        assert f"period_steps={steps}" in line
        assert f"period_s={units.steps_to_s(steps):.4f}" in line
        assert re.search(r"gait=(walk|trot|pace|bound)$", line)


def test_cpg_props_reads_corob_json_and_plain_text(capsys, tmp_path):
    j = tmp_path / "mine.json"
    j.write_text(json.dumps({"genomes": [N54, {"alleles": S34}]}))
    t = tmp_path / "plain.txt"
    t.write_text(f"# two\n{genome_str(N54)}\n{' '.join(map(str, S34))}\n")
    for p in (j, t):
        rc, out, _ = run_cli(capsys, "cpg-props", p, "--json")
        assert rc == 0
        assert [json.loads(line)["period_steps"] for line in out.splitlines()] == [27, 52]


def test_cpg_props_skips_filter_genomes(capsys, tmp_path):
    p = tmp_path / "mixed.txt"
    p.write_text(f"{N11}\n{N11_FILTER}\n{N54}\n")
    rc, out, _ = run_cli(capsys, "cpg-props", p, "--json")
    assert rc == 0
    assert [json.loads(line)["genome"] for line in out.splitlines()] == [genome_str(N11), genome_str(N54)]


def test_cpg_props_of_a_filter_file_is_an_error(capsys, tmp_path):
    p = tmp_path / "filters.txt"
    p.write_text(f"{N11_FILTER}\n")
    assert_one_line_error(*run_cli(capsys, "cpg-props", p), str(p), "filter")


def test_cpg_props_on_a_filter_evolution_file_measures_its_header_cpg(capsys):
    from corob.paper import data as paperdata
    p = paperdata.path("unity_run1_brain1.txt")  # filter evolution: 92 filters, the CPG only in the header
    rc, out, err = run_cli(capsys, "cpg-props", p, "--json")
    assert rc == 0 and "header" in err
    rows = [json.loads(line) for line in out.strip().splitlines()]
    assert len(rows) == 1 and rows[0]["genome"] == ",".join(map(str, N11))


@pytest.mark.parametrize("content, where", [
    (f"{N11}\n{str(N11[:31])}\n", ":2:"),                        # 31 alleles
    (f"{N11}\n{str(N11[:4] + [11] + N11[5:])}\n", ":2:"),        # allele 11
    (f"{N11}\n(1.0, 2.0)\n(3.0,)\n", ":3:"),                     # fitness with no genome
    (f"{str(N11)[:30]}\n", ":1:"),                               # a truncated list
    ("", ""),                                                    # empty
])
def test_broken_file_is_exit_2_and_one_line(capsys, tmp_path, content, where):
    p = tmp_path / "broken.txt"
    p.write_text(content)
    assert_one_line_error(*run_cli(capsys, "cpg-props", p), f"{p}{where}")


def test_binary_file_is_exit_2(capsys, tmp_path):
    p = tmp_path / "binary.txt"
    p.write_bytes(bytes(range(256)))
    assert_one_line_error(*run_cli(capsys, "cpg-props", p), str(p))


def test_missing_file_is_exit_2(capsys, tmp_path):
    p = tmp_path / "nothing.txt"
    assert_one_line_error(*run_cli(capsys, "cpg-props", p), str(p))


def test_malformed_fitness_line_is_exit_2(capsys, tmp_path):
    # A fitness tuple that is not numbers must still be a one-line error, not a traceback.
    p = tmp_path / "fit.txt"
    p.write_text(f"{N11}\n(1.0, [2.0])\n")
    assert_one_line_error(*run_cli(capsys, "cpg-props", p), str(p))


@pytest.mark.parametrize("args", [["--steps", "0"], ["--burn-in", "-5"]])
def test_bad_options_are_exit_2(capsys, paper_format_file, args):
    # Refused where they are parsed (corob.checks), so argparse's SystemExit(2) carries the one line.
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in ("cpg-props", paper_format_file, *args)])
    out, err = capsys.readouterr()
    assert_one_line_error(info.value.code, out, err, args[0], repr(args[1]))


def test_usage_errors_exit_2(capsys):
    for argv in (["no-such-command"], ["cpg-props"], ["champions", "--body", "tall"]):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 2
    capsys.readouterr()


# --- champions -------------------------------------------------------------------------

ROW = re.compile(r"^[NS][1-5]-[1-4] ")


@pytest.fixture(scope="module")
def champions_json():
    """champions --json, run once (capsys is function-scoped, so capture by hand)."""
    import contextlib
    import io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["champions", "--json"])
    assert rc == 0
    return [json.loads(line) for line in buf.getvalue().splitlines()]


def test_champions_json_has_38_objects(champions_json):
    rows = champions_json
    assert len(rows) == 38
    assert [r["name"] for r in rows[:2]] == ["N1-1", "N1-2"]
    assert sum(r["body"] == "normal" for r in rows) == 19
    by_name = {r["name"]: r for r in rows}
    assert by_name["N1-1"]["period_steps"] == 33 and by_name["S3-4"]["period_steps"] == 52
    assert by_name["N5-4"]["genome"] == genome_str(N54)
    for r in rows:
        assert r["reference_convention_s"] == pytest.approx(
            units.steps_to_s(analysis.reference_period_steps(r["period_steps"])), abs=1e-5)
        assert r["gait"] in analysis.GAITS


def test_champions_plain_prints_38_rows(capsys, champions_json):
    rc, out, err = run_cli(capsys, "champions")
    assert rc == 0 and err == ""
    rows = [line for line in out.splitlines() if ROW.match(line)]
    assert len(rows) == 38
    assert [r.split()[0] for r in rows] == [r["name"] for r in champions_json]
    matches = sum(r.split()[4] == "yes" for r in rows)
    assert f"{matches} of 38 periods" in out


def test_champions_of_one_body(capsys):
    rc, out, _ = run_cli(capsys, "champions", "--body", "short", "--json")
    assert rc == 0
    rows = [json.loads(line) for line in out.splitlines()]
    assert len(rows) == 19 and all(r["body"] == "short" for r in rows)


# --- the installed console entry ---------------------------------------------------------


def _entry():
    script = Path(sys.executable).with_name("corob")
    if script.exists() and os.access(script, os.X_OK):
        return [str(script)]
    found = shutil.which("corob")
    return [found] if found else [sys.executable, "-m", "corob.cli"]


def test_console_entry_point(tmp_path):
    good = tmp_path / "one.txt"
    good.write_text(f"{N11}\n")
    r = subprocess.run(_entry() + ["cpg-props", str(good), "--json"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    row = json.loads(r.stdout)
    assert row["period_steps"] == 33 and set(row) == KEYS
    bad = tmp_path / "bad.txt"
    bad.write_text(f"{N11[:31]}\n")
    r = subprocess.run(_entry() + ["cpg-props", str(bad)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_module_entry_point():
    r = subprocess.run([sys.executable, "-m", "corob.cli", "champions", "--json", "--body", "normal"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert len(r.stdout.splitlines()) == 19
    np.testing.assert_array_equal([json.loads(x)["body"] for x in r.stdout.splitlines()], ["normal"] * 19)
