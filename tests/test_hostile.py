"""Hostile and careless input (issue 15): every case the issue lists, each refused at the door in one line
naming the option, the value and what is valid (exit status 2), and nothing the user had is lost.

Commands run in-process through ``app.cli.main`` (the ``corob`` console command) where they are refused
before any work; the few that must run (interrupts, pipes, a real render) run as subprocesses, small.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from corob import presets
from corob.model.genome import read_genome_file

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "corob" / "data" / "paper"
GENOMES = PAPER / "nsga_unity_t4_g200_1_final.txt"
N54 = "3,9,4,10,5,2,6,7,3,2,9,1,6,4,7,3,9,8,6,1,7,10,9,7,1,5,9,2,9,4,7,10"
FOOTER = b"RRF2FOOT"  # the last bytes of a finished .rrd (Rerun 0.41)


def _preset():
    return presets.default_name()


def run(capsys, *argv):
    """(exit status, stdout, stderr) of ``corob ARGV`` in this process; argparse's SystemExit included."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:
        rc = e.code
    out, err = capsys.readouterr()
    return rc, out, err


def refused(capsys, *argv, says=()):
    """``corob ARGV`` is exit 2 with one stderr line that says each of ``says``, no traceback, no output."""
    rc, out, err = run(capsys, *argv)
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert "Traceback" not in err
    assert out == ""
    assert len(lines) == 1, err
    for s in says:
        assert s in lines[0], (s, lines[0])
    return lines[0]


def _cli(*argv, **kw):
    """The console command in a subprocess (for interrupts and pipes)."""
    return subprocess.Popen([sys.executable, "-m", "app.cli", *map(str, argv)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


# --- numbers are checked where they are parsed ------------------------------------------------------

NUMBERS = [
    # (argv, the option named, words of what is valid)
    (["evaluate", "--preset", "P", "--ratios", "inf"], "--ratios", "[0.1, 10]"),
    (["evaluate", "--preset", "P", "--t0", "inf"], "--t0", "natural period"),
    (["render", "--preset", "P", "--duration", "0", "--out", "x.mp4"], "--duration", "seconds"),
    (["render", "--preset", "P", "--fps", "0", "--out", "x.mp4"], "--fps", "[1, 100]"),
    (["cpg-props", GENOMES, "--steps", "100000000"], "--steps", "1 GB"),
    (["play", "--headless", "--duration", "1e12"], "--duration", "seconds"),
    (["play", "--headless", "--i-dc", "1e6"], "--i-dc", "[0, 1.5]"),
    (["play", "--headless", "--i-dc", "nan"], "--i-dc", "I_DC"),
    (["play", "--headless", "--theta-c", "1e6"], "--theta-c", "[-0.2, 0.2]"),
    (["evaluate", "--preset", "P", "--theta-c", "nan"], "--theta-c", "theta_C"),
    (["evaluate", "--preset", "P", "--filter-repeats", "0"], "--filter-repeats", "[1, 1000]"),
    (["evaluate", "--preset", "P", "--ratios", "1e9"], "--ratios", "stimulus period / natural period"),
    (["evaluate", "--preset", "P", "--jitter", "50"], "--jitter", "[0, 0.25]"),
    (["play", "--headless", "--stim-window", "16:8"], "--stim-window", "ON < OFF"),
    (["cpg-props", GENOMES, "--max-lag", "0"], "--max-lag", "lag"),
    (["select", "RUN", "--workers", "0"], "--workers", ">= 1"),
    (["cpg-props", GENOMES, "--seed", "-1"], "--seed", "a seed"),
    (["play", "--headless", "--seed", "-1"], "--seed", "a seed"),
    (["render", "--preset", "P", "--width", "0", "--out", "w.png"], "--width", "pixels"),
    (["evolve", "cpg", "--out", "D", "--pop", "6"], "--pop", "multiple of 4"),
    (["play", "--preset", ""], "--preset", "preset name"),
]


@pytest.mark.parametrize("argv,option,valid", NUMBERS, ids=[" ".join(map(str, a[0][:1] + a[0][-2:])) for a in NUMBERS])
def test_a_bad_number_is_one_line_naming_option_value_and_what_is_valid(capsys, argv, option, valid):
    argv = [_preset() if a == "P" else a for a in argv]
    line = refused(capsys, *argv, says=(option, valid))
    assert repr(str(argv[argv.index(option) + 1])) in line  # the value as given
    assert "non-negative integer" not in line and "leg_rad" not in line  # no internal words


@pytest.mark.parametrize("argv", [["evolve", "resume", "RUN", "--workers=--"], ["cpg-props", GENOMES, "--burn-in=--"],
                                  ["play", "--body=--"]])
def test_a_value_of_double_dash_is_refused(capsys, argv):
    # Found by the Hypothesis suite: Python 3.11's argparse stores [] for it without calling the type.
    refused(capsys, *argv, says=("expected a value, got '--'",))


def test_workers_beyond_the_cores_are_refused_unless_asked(capsys, tmp_path):
    from corob.checks import available_cores

    n = available_cores() + 1
    refused(capsys, "evolve", "cpg", "--out", tmp_path / "r", "--workers", n, says=("--workers", "--oversubscribe"))
    assert not (tmp_path / "r").exists()
    # Asked for: the check lets it through (the run then fails on the missing folder's parent, not on workers).
    rc, _, err = run(capsys, "select", tmp_path / "none", "--workers", n, "--oversubscribe")
    assert rc == 2 and "--workers" not in err and "checkpoint.json" in err


def test_the_library_says_the_same_words(tmp_path):
    from corob.evolve.parallel import LocalPool
    from corob.measures.disembodied import cpg_properties
    from corob.sim.evaluate import constant_schedule, evaluate_cpg, evaluate_filter

    p = presets.load(_preset())
    cases = [
        (lambda: evaluate_filter(p.cpg, p.filter, t0_s=p.t0_s, ratios=[float("inf")]), "each ratio must be a number in [0.1, 10]"),
        (lambda: evaluate_filter(p.cpg, p.filter, t0_s=float("inf")), "t0_s must be a number in [0.05, 30]"),
        (lambda: evaluate_filter(p.cpg, p.filter, t0_s=p.t0_s, jitter=50), "jitter must be a number in [0, 0.25]"),
        (lambda: evaluate_filter(p.cpg, p.filter, t0_s=p.t0_s, repeats=0), "repeats must be a whole number in [1, 1000]"),
        (lambda: evaluate_cpg(p.cpg, seed=-1), "seed must be a whole number >= 0"),
        (lambda: evaluate_cpg(p.cpg, theta_c_amplitude=float("nan")), "theta_c_amplitude must be a number in [0, 0.2]"),
        (lambda: constant_schedule(1e6, 0.0, 10), "i_dc must be a number in [0, 1.5]"),
        (lambda: constant_schedule(0.5, 0.0, 0), "frames must be a whole number >= 1"),
        (lambda: cpg_properties([p.cpg], steps=10**8), "steps must be a whole number in [1, 1000000]"),
        (lambda: cpg_properties([p.cpg], max_lag=0), "max_lag must be a whole number in [8, 1000000]"),
        (lambda: LocalPool(workers=0), "workers must be a whole number >= 1"),
    ]
    for call, words in cases:
        with pytest.raises(ValueError) as info:
            call()
        assert words in str(info.value), (words, str(info.value))


def test_huge_cpg_props_steps_are_refused_at_once(capsys):
    t = time.perf_counter()
    refused(capsys, "cpg-props", GENOMES, "--steps", "100000000", says=("1000000",))
    assert time.perf_counter() - t < 5


def test_long_cpg_props_runs_batch_within_memory():
    """A long series on many genomes measures in small batches (the trace stays near 256 MB)."""
    from corob.measures.disembodied import cpg_properties

    alleles = [r.alleles for r in read_genome_file(GENOMES).records[:3]]
    short = cpg_properties(alleles, steps=3600)
    again = cpg_properties(alleles, steps=3600, batch=1)
    # Batching never changes a result (beyond the last bits of the FFT's sums).
    assert [(p.period_steps, p.gait) for p in short] == [(p.period_steps, p.gait) for p in again]
    np.testing.assert_allclose([p.corrmax for p in short], [p.corrmax for p in again], rtol=1e-12)


# --- outputs are never opened before the inputs are known good ---------------------------------------

def test_a_refused_play_leaves_the_users_recording_alone(capsys, tmp_path):
    keep = tmp_path / "keep.rrd"
    keep.write_bytes(b"precious recording")
    refused(capsys, "play", "--headless", "--rrd", keep, "--duration", "-1", says=("--duration",))
    refused(capsys, "play", "--headless", "--rrd", keep, "--input", tmp_path / "nothing.wav", says=("--input",))
    refused(capsys, "play", "--headless", "--rrd", keep, "--preset", "no-such-preset", says=("no-such-preset",))
    assert keep.read_bytes() == b"precious recording"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.rrd"]  # no temporary left either


def test_render_checks_its_output_before_simulating(capsys, tmp_path):
    t = time.perf_counter()
    refused(capsys, "render", "--preset", _preset(), "--out", tmp_path / "x.avi", says=(".mp4, .gif or .png", "x.avi"))
    line = refused(capsys, "render", "--preset", _preset(), "--out", tmp_path / "nofolder" / "x.mp4",
                   says=("does not exist",))
    assert "imageio-ffmpeg" not in line
    assert time.perf_counter() - t < 5  # nothing was simulated
    refused(capsys, "render", "--preset", _preset(), "--width", "0", "--out", tmp_path / "w0.png", says=("--width",))
    assert list(tmp_path.iterdir()) == []


def test_render_writes_a_finished_file_and_no_temporary(tmp_path):
    iio = pytest.importorskip("imageio.v3")
    out = tmp_path / "sheet.png"
    out.write_bytes(b"an older sheet")
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    p = subprocess.run([sys.executable, "-m", "corob.cli", "render", "--genome", N54, "--duration", "0.3",
                        "--width", "64", "--height", "48", "--out", str(out)], env=env, capture_output=True,
                       text=True, timeout=300)
    if p.returncode != 0 and "renderer" in p.stderr:
        pytest.skip(f"no offscreen GL here: {p.stderr.strip()}")
    assert p.returncode == 0, p.stderr
    assert iio.imread(out).shape[1] == 4 * 64
    assert [q.name for q in tmp_path.iterdir()] == ["sheet.png"]


def _finished_rrd(path: Path) -> bool:
    data = path.read_bytes()
    return data.startswith(b"RRF2") and FOOTER in data[-64:]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_an_interrupted_play_stops_at_once_and_leaves_a_finished_recording(tmp_path, sig):
    rrd = tmp_path / "run.rrd"
    rrd.write_bytes(b"the user's older recording")
    p = _cli("play", "--headless", "--duration", "3000", "--rrd", rrd)
    deadline = time.time() + 120
    while time.time() < deadline and not any(q.name.endswith(".rrd.part") for q in tmp_path.iterdir()):
        time.sleep(0.2)
    time.sleep(3)  # into the run
    assert rrd.read_bytes() == b"the user's older recording"  # untouched while recording
    t = time.perf_counter()
    p.send_signal(sig)
    out, err = p.communicate(timeout=60)
    stop_s = time.perf_counter() - t
    assert stop_s < 2.0, (stop_s, err)  # within a second or so, the footer and summary included
    assert p.returncode == 0, err  # play's own Ctrl-C: the run ends and says what it did
    assert "s simulated" in err and "Traceback" not in err
    assert _finished_rrd(rrd)
    assert [q.name for q in tmp_path.iterdir()] == ["run.rrd"]


def test_sigterm_is_ctrl_c_for_every_command():
    """A long evolution killed by SIGTERM unwinds as Ctrl-C (exit 130 after its checkpoint message)."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = _cli("evolve", "cpg", "--out", Path(d) / "run", "--pop", "4", "--gens", "100", "--repeats", "1",
                 "--workers", "1")
        deadline = time.time() + 120
        while time.time() < deadline and not (Path(d) / "run" / "checkpoint.json").exists():
            time.sleep(0.2)
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60)
        assert p.returncode == 130, err
        assert "interrupted" in err and "Traceback" not in err


# --- run folders ---------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """A finished 2-generation run and an unfinished one (1 of 3), 4 individuals, 1 evaluation each."""
    from corob.evolve import EvolutionConfig, evolve

    base = tmp_path_factory.mktemp("runs")
    cfg = EvolutionConfig(pop=4, generations=2, repeats=1, seed=3)
    evolve(cfg, base / "done", workers=1, progress=False)
    evolve(EvolutionConfig(pop=4, generations=3, repeats=1, seed=3), base / "unfinished", workers=1,
           progress=False, stop_after=1)
    return base


def test_out_refuses_a_folder_that_is_not_a_corob_run(capsys, tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "config.json").write_text('{"mine": true}')
    refused(capsys, "evolve", "cpg", "--out", d, "--pop", "4", "--gens", "1", "--workers", "1",
            says=("--out", "not a corob run", "config.json"))
    assert (d / "config.json").read_text() == '{"mine": true}'
    (d / "config.json").unlink()
    (d / "notes.txt").write_text("x")
    refused(capsys, "evolve", "cpg", "--out", d, says=("notes.txt",))


def test_an_unknown_body_is_refused_before_the_run_folder_is_made(capsys, tmp_path):
    refused(capsys, "evolve", "cpg", "--out", tmp_path / "r", "--body", "tall", "--workers", "1",
            says=("body", "normal, short", "'tall'"))
    assert not (tmp_path / "r").exists()


def test_a_failed_resume_writes_nothing(capsys, small_run):
    cfg = small_run / "done" / "config.json"
    before = cfg.read_bytes()
    refused(capsys, "evolve", "resume", small_run / "done", "--gens", "1", says=("generations", ">= the 2"))
    refused(capsys, "evolve", "resume", small_run / "done", "--gens", "5", "--workers", "0", says=("--workers",))
    assert cfg.read_bytes() == before


def test_a_checkpoint_with_a_bad_allele_names_its_file(capsys, small_run, tmp_path):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(small_run / "done", bad)
    ck = bad / "checkpoint.json"
    d = json.loads(ck.read_text())
    d["population"][0][0] = 11
    ck.write_text(json.dumps(d))
    refused(capsys, "evolve", "resume", bad, "--gens", "3", "--workers", "1", says=(str(ck), "1..10", "member 0"))


def test_select_says_when_a_run_is_unfinished(capsys, small_run):
    rc, out, err = run(capsys, "select", small_run / "unfinished", "--repeats", "1", "--workers", "1")
    assert rc == 0, err
    assert "unfinished (generation 1 of 3)" in err and "corob evolve resume" in err
    rc, out, err = run(capsys, "select", small_run / "done", "--repeats", "1", "--workers", "1")
    assert rc == 0 and "unfinished" not in err


# --- presets -------------------------------------------------------------------------------------------

@pytest.fixture()
def preset_folder(tmp_path, monkeypatch):
    """A COROB_PRESETS folder holding a copy of the default preset."""
    src = presets.load(_preset())
    d = tmp_path / "presets"
    d.mkdir()
    (d / f"{src.name}.json").write_text(json.dumps(src.to_json()))
    monkeypatch.setenv("COROB_PRESETS", str(d))
    return d, src


def test_a_preset_file_and_its_name_are_one_identity(capsys, preset_folder):
    d, src = preset_folder
    doc = src.to_json()
    (d / "renamed.json").write_text(json.dumps(doc))  # the file says "renamed", the name inside another
    with pytest.raises(presets.PresetError, match="named .* file must be NAME.json"):
        presets.load("renamed")
    refused(capsys, "play", "--headless", "--preset", "renamed", says=("renamed.json", src.name))
    with pytest.warns(presets.PresetWarning, match="renamed.json"):
        names = [p.name for p in presets.load_all()]
    assert "renamed" not in names and src.name in names
    # The default rule only ever names a preset that can be played by that name.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", presets.PresetWarning)
        best = presets.choose_default(presets.load_all())
    assert best is None or presets.load(best.name).name == best.name


def test_a_broken_preset_file_is_skipped_with_a_warning(capsys, preset_folder):
    d, src = preset_folder
    (d / "zzz.json").write_text("{broken")
    rc, out, err = run(capsys, "presets", "--json")
    assert rc == 0
    assert [json.loads(line)["name"] for line in out.splitlines()].count(src.name) == 1
    assert "warning: skipping a preset" in err and "zzz.json" in err
    assert len(err.strip().splitlines()) == 1
    assert presets.load(src.name).name == src.name  # the others are never blocked


def test_a_missing_presets_folder_is_a_warning(capsys, monkeypatch):
    monkeypatch.setenv("COROB_PRESETS", "/nonexistent/presets")
    rc, out, err = run(capsys, "presets", "--json")
    assert rc == 0 and out  # the shipped presets are still listed
    assert "warning: COROB_PRESETS=/nonexistent/presets is not a folder" in err


def test_play_refuses_a_preset_with_a_genome(capsys):
    refused(capsys, "play", "--headless", "--preset", _preset(), "--genome", N54, says=("--preset", "--genome"))


# --- pipes and messages ---------------------------------------------------------------------------------

@pytest.mark.parametrize("argv", [["cpg-props", GENOMES], ["presets"]])
def test_a_closed_pipe_ends_quietly(argv):
    """``corob ... | head -1``: the reader leaves before the first line; exit 0, nothing on stderr."""
    r, w = os.pipe()
    os.close(r)  # the reader is gone before anything is written
    p = subprocess.run([sys.executable, "-m", "app.cli", *map(str, argv)], stdout=w, stderr=subprocess.PIPE,
                       text=True, timeout=120)
    os.close(w)
    assert p.returncode == 0, p.stderr
    assert p.stderr == ""


def test_a_genome_file_message_names_plain_lines(capsys, tmp_path):
    f = tmp_path / "g.txt"
    f.write_text(f"{N54}\nhello\n")
    refused(capsys, "cpg-props", f, says=(f"{f}:2", "plain comma- or space-separated", "'hello'"))


def test_a_byte_order_mark_is_not_content(capsys, tmp_path):
    f = tmp_path / "bom.txt"
    f.write_bytes(b"\xef\xbb\xbf" + N54.encode() + b"\n")
    assert read_genome_file(f).records[0].alleles == tuple(int(x) for x in N54.split(","))
    rc, out, err = run(capsys, "cpg-props", f, "--steps", "600")
    assert rc == 0 and out.startswith(N54), err


# --- long runs stream -------------------------------------------------------------------------------------

def test_the_metronome_schedule_streams_the_beats_it_would_give_at_once():
    from app.metronome import Metronome, parse_metronome

    m = Metronome(parse_metronome("metronome:137:skip4,jitter0.05"), seed=5)
    at_once = m.offline(60.0)
    s = m.offline_stream()
    streamed = np.concatenate([s.until(t) for t in np.arange(0.1, 60.05, 0.1)])
    np.testing.assert_array_equal(streamed, at_once)
