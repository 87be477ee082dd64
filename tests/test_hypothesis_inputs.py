"""Property: no input a person can type makes corob print a traceback (issue 15).

Hypothesis draws hostile and careless words (any text, NaN, infinities, huge and negative numbers,
unicode digits, empty strings) for the options of every command and runs ``corob`` in this process
(``app.cli.main``, stdout and stderr captured): the exit status is always 0 or 2, a refusal is one
line that starts ``corob <command>: error:``, and there is never a traceback.  Commands whose valid
inputs would do long work are run with one input that is refused after the drawn ones are checked
(a missing preset, run folder or output folder), or with tiny sizes.  The library's entry points get
the same treatment: a bad value is a ValueError, never an OverflowError, IndexError, ZeroDivisionError.

Seeded (``derandomize``) and small in CI; ``COROB_HYPOTHESIS_EXAMPLES=2000`` runs thousands.
"""

from __future__ import annotations

import contextlib
import io
import os
import warnings
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from app.cli import main  # noqa: E402

EXAMPLES = int(os.environ.get("COROB_HYPOTHESIS_EXAMPLES", "50"))
SETTINGS = settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
ROOT = Path(__file__).resolve().parent.parent
N54 = "3,9,4,10,5,2,6,7,3,2,9,1,6,4,7,3,9,8,6,1,7,10,9,7,1,5,9,2,9,4,7,10"

#: Words people type by mistake or on purpose.
SPECIAL = ["", " ", "-", "--", "nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e309", "-1e309", "1e-320", "0",
           "-0", "-1", "1e6", "1e12", "1e100", str(2**64), str(-(2**63)), "0x10", "1_000", "١٢", "½", "1,2",
           "3:", ":3", "16:8", "8:16", "0:0", "a:b", "1e3:inf", "None", "null", "true", "[1]", "'1'", "\x00", "é",
           "metronome", "metronome:", "metronome:nan", "metronome:1e9", "metronome:120:skip1", "../", "/"]
#: Numbers beyond every bound corob accepts (no valid-but-huge size is ever drawn).
BEYOND = st.one_of(st.integers(-(10**30), -1), st.integers(10**7 + 1, 10**30)).map(str)
FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64).map(repr)
WORDS = st.one_of(st.sampled_from(SPECIAL), st.text(max_size=12), FLOATS, BEYOND)


def _small_int(lo, hi):
    return st.integers(lo, hi).map(str)


def _small_float(lo, hi):
    return st.floats(lo, hi, allow_nan=False).map(repr)


def _run(argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # MuJoCo/numba warnings are not the CLI's output
        try:
            rc = main([str(a) for a in argv])
        except SystemExit as e:
            rc = e.code
    return rc, out.getvalue(), err.getvalue()


def _check(argv):
    rc, out, err = _run(argv)
    assert "Traceback" not in err, (argv, err)
    assert rc in (0, 2), (argv, rc, err)
    if rc == 2:
        lines = err.strip().splitlines()
        assert lines and lines[-1].startswith(f"corob {argv[0]}"), (argv, err)
        assert "error:" in lines[-1], (argv, err)
    return rc, out, err


def _options(spec: dict):
    """Draw 1-3 of a command's options, each a hostile word or (where given) a small valid value."""
    names = sorted(spec)
    return st.lists(st.sampled_from(names), min_size=1, max_size=3, unique=True).flatmap(
        lambda chosen: st.tuples(*[st.one_of(WORDS, spec[n]).map(lambda v, n=n: (n, v)) if spec[n] is not None
                                   else WORDS.map(lambda v, n=n: (n, v)) for n in chosen]))


def _argv(pairs):
    out = []
    for name, value in pairs:
        out += [name, value] if not value.startswith("-") else [f"{name}={value}"]
    return out


@pytest.fixture(scope="module")
def one_genome(tmp_path_factory):
    p = tmp_path_factory.mktemp("g") / "one.txt"
    p.write_text(N54 + "\n")
    return p


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("scratch")


CPG_PROPS = {"--i-dc": _small_float(0, 1.5), "--seed": _small_int(0, 5), "--burn-in": _small_int(0, 500),
             "--steps": _small_int(1, 2000), "--max-lag": _small_int(8, 300)}


@SETTINGS
@given(opts=_options(CPG_PROPS), json_out=st.booleans())
def test_cpg_props_never_tracebacks(one_genome, opts, json_out):
    _check(["cpg-props", one_genome, *_argv(opts), *(["--json"] if json_out else [])])


@SETTINGS
@given(path=WORDS)
def test_a_genome_path_never_tracebacks(path):
    _check(["cpg-props", path or "''"])


@SETTINGS
@given(content=st.one_of(st.text(max_size=200), st.binary(max_size=200).map(lambda b: b.decode("latin-1"))))
def test_a_genome_file_never_tracebacks(scratch, content):
    p = scratch / "drawn.txt"
    p.write_text(content, encoding="utf-8", errors="surrogateescape")
    _check(["cpg-props", p, "--steps", "300"])


CHAMPIONS = {"--i-dc": _small_float(0, 1.5), "--seed": _small_int(0, 5), "--repeats": None,
             "--body": st.sampled_from(["normal", "short"])}


@SETTINGS
@given(opts=_options(CHAMPIONS))
def test_champions_never_tracebacks(opts):
    _check(["champions", *_argv(opts), "--json"])


GENOME = {"--seed": None, "--body": None, "--genome": st.just(N54), "--filter": None}
EVALUATE = {**GENOME, "--repeats": None, "--theta-c": None, "--ratios": None, "--t0": None, "--filter-repeats": None,
            "--jitter": None}


@SETTINGS
@given(opts=_options(EVALUATE))
def test_evaluate_never_tracebacks(opts):
    # A preset that does not exist: every drawn option is checked first, then this refuses it (no long work).
    opts = [(n, v) for n, v in opts if n != "--genome"]
    _check(["evaluate", "--preset", "no-such-preset", *_argv(opts)])


RENDER = {**GENOME, "--schedule": None, "--duration": None, "--i-dc": None, "--theta-c": None, "--ratio": None,
          "--t0": None, "--stim-on": None, "--stim-off": None, "--skip-every": None, "--fps": None, "--width": None,
          "--height": None}


@SETTINGS
@given(opts=_options(RENDER), out=st.one_of(WORDS, st.sampled_from(["x.mp4", "x.gif", "x.png", "x.avi", "x"])))
def test_render_never_tracebacks(scratch, opts, out):
    # Into a folder that does not exist: refused at the door whatever else is valid.
    _check(["render", *_argv(opts), "--out", str(scratch / "no-such-folder" / out)])


EVOLVE = {"--body": None, "--seed": None, "--pop": None, "--gens": None, "--repeats": None, "--partitions": None,
          "--cxpb": None, "--workers": None, "--backend": None, "--theta-c": None}


@SETTINGS
@given(opts=_options(EVOLVE))
def test_evolve_never_tracebacks(scratch, opts):
    mine = scratch / "a-folder-of-mine"
    mine.mkdir(exist_ok=True)
    (mine / "notes.txt").write_text("mine")
    _check(["evolve", "cpg", "--out", mine, *_argv(opts)])
    assert (mine / "notes.txt").read_text() == "mine"


@SETTINGS
@given(opts=_options({"--repeats": None, "--seed": None, "--workers": None, "--backend": None}), run=WORDS)
def test_select_and_resume_never_traceback(scratch, opts, run):
    run = str(scratch / "no-such-run" / run)
    _check(["select", run, *_argv(opts)])
    _check(["evolve", "resume", run, *_argv([(n, v) for n, v in opts if n in ("--workers", "--backend")])])


@SETTINGS
@given(preset=WORDS, env=st.one_of(st.none(), st.sampled_from(["/nonexistent", "", "/"])))
def test_presets_never_traceback(preset, env):
    saved = os.environ.get("COROB_PRESETS")
    try:
        if env is None:
            os.environ.pop("COROB_PRESETS", None)
        else:
            os.environ["COROB_PRESETS"] = env
        _check(["presets", "--json"])
        if not _is_a_preset(preset):  # a real one would run a whole evaluation
            _check(["evaluate", "--preset", preset, "--json"])
    finally:
        if saved is None:
            os.environ.pop("COROB_PRESETS", None)
        else:
            os.environ["COROB_PRESETS"] = saved


def _is_a_preset(name: str) -> bool:
    from corob import presets

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return name in presets.available()


PLAY = {"--i-dc": _small_float(0, 1.5), "--theta-c": _small_float(-0.2, 0.2), "--seed": _small_int(0, 5),
        "--duration": _small_float(0.1, 0.4), "--stim-window": st.just("0.1:0.3"),
        "--input": st.sampled_from(["metronome:120", "metronome:90:skip4", "keyboard", "mic"]),
        "--preset": None, "--body": st.sampled_from(["normal", "short"])}


@settings(SETTINGS, max_examples=max(10, EXAMPLES // 2))
@given(opts=_options(PLAY))
def test_play_never_tracebacks(scratch, opts):
    # Headless with a tiny duration: a valid draw runs for real (a fraction of a second simulated).
    if not any(n == "--duration" for n, _ in opts):
        opts = (*opts, ("--duration", "0.2"))
    _check(["play", "--headless", "--rrd", scratch / "p.rrd", *_argv(opts)])


# --- the library's entry points --------------------------------------------------------------------------

VALUES = st.one_of(st.none(), st.booleans(), st.integers(-(10**20), 10**20), st.floats(), st.text(max_size=5),
                   st.lists(st.floats(), max_size=3), st.sampled_from([float("nan"), float("inf"), -1, 0, 10**30]))


def _library(call):
    """A call either returns or raises ValueError (GenomeError, PresetError are ValueErrors): nothing else."""
    try:
        call()
    except ValueError as e:
        assert str(e) and "\n" not in str(e)


@SETTINGS
@given(i_dc=VALUES, theta_c=VALUES, frames=st.one_of(VALUES, st.integers(1, 50)), amp=VALUES)
def test_schedules_check_their_inputs(i_dc, theta_c, frames, amp):
    from corob.sim.evaluate import constant_schedule, cpg_schedule

    _library(lambda: constant_schedule(i_dc, theta_c, frames))
    _library(lambda: cpg_schedule(amp))


@SETTINGS
@given(ratio=VALUES, t0=VALUES, period=st.one_of(VALUES, st.integers(1, 100)), n=st.one_of(VALUES, st.integers(0, 500)),
       jitter=VALUES, skip=VALUES)
def test_stimuli_check_their_inputs(ratio, t0, period, n, jitter, skip):
    from corob.model.stimulus import impulse_train, stimulus_period_steps

    _library(lambda: stimulus_period_steps(ratio, t0))
    if not (isinstance(n, int) and n > 10**6):  # a valid giant train is a giant array, not a bug
        _library(lambda: impulse_train(period, n, skip_every=skip, jitter=jitter))


@SETTINGS
@given(i_dc=VALUES, seed=VALUES, burn_in=st.one_of(VALUES, st.integers(0, 300)),
       steps=st.one_of(VALUES, st.integers(1, 1500)), max_lag=VALUES)
def test_cpg_properties_checks_its_inputs(i_dc, seed, burn_in, steps, max_lag):
    from corob.measures.disembodied import cpg_properties

    if isinstance(burn_in, int) and burn_in > 10**5 or isinstance(steps, int) and steps > 10**5:
        return  # valid but long: covered by the bound's own test
    genome = [int(a) for a in N54.split(",")]
    _library(lambda: cpg_properties([genome], i_dc=i_dc, seed=seed, burn_in=burn_in, steps=steps, max_lag=max_lag))


@SETTINGS
@given(text=st.one_of(st.text(max_size=30), st.sampled_from(SPECIAL), st.builds(lambda a, b: f"metronome:{a}:{b}",
                                                                                 WORDS, WORDS)))
def test_metronome_specs_check_their_inputs(text):
    from app.metronome import parse_metronome

    _library(lambda: parse_metronome(text))
