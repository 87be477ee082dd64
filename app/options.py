"""The options ``corob play`` and ``corob duet`` share, defined once (with their checks and help).

A parser module imports nothing of the runtime (no NumPy-heavy module, no MuJoCo, no device), so
``corob --help`` stays quick: only :mod:`corob.checks` for the values.
"""

from __future__ import annotations

from corob import checks

__all__ = ["add_run_options", "INPUT_HELP"]

#: Every input the app knows, in the one form both commands accept (parsed by app.play.make_source).
INPUT_HELP = ("keyboard | mic[:DEVICE] | FILE (audio) | FILE.mid | midi[:PORT] | metronome[:BPM[:PATTERN]]; "
              "keyboard, mic and midi need real time: a window, or --headless --realtime")


def add_run_options(p, *, duration_s: float, rrd: str, json_help: str, seed_help: str) -> None:
    """How a session runs and what it leaves: window or headless, time, recording, sound, the robots'
    drive and seed.  ``duration_s``: the headless default; ``rrd``: the headless recording's default."""
    p.add_argument("--headless", action="store_true", help="no window, no sound: write the .rrd (auto without a display)")
    p.add_argument("--realtime", action="store_true", help="with --headless: pace to the wall clock")
    p.add_argument("--duration", type=checks.DURATION_S, default=None,
                   help=f"seconds (default: {duration_s:g} headless, endless in a window)")
    p.add_argument("--rrd", default=None, help=f"record to this .rrd file (headless default: {rrd})")
    p.add_argument("--spawn", action="store_true", help="open the Rerun viewer")
    p.add_argument("--json", action="store_true", help=json_help)
    p.add_argument("--sound", default=None, metavar="WHAT",
                   help="both | beats | steps | off: the beats and the robots' footsteps (one pitch per leg, one voice "
                        "per robot) through the speaker, as the window shows them (default: both when an output exists)")
    p.add_argument("--wav", default=None, metavar="FILE",
                   help="write the session's sound (beat clicks and footsteps, sample-accurate to the simulated "
                        "time) to this .wav file, also headless")
    p.add_argument("--show-ui", action="store_true", help="open the window with MuJoCo's own panels (Tab toggles them)")
    p.add_argument("--i-dc", type=checks.I_DC, default=0.5,
                   help="the brain-stem drive I_DC, which sets the gait's speed (docs/model.md §1.1; default 0.5, "
                        "the evaluations')")
    p.add_argument("--theta-c", type=checks.THETA_C, default=0.0,
                   help="the centre-of-mass command theta_C added to every leg angle, in action units of 90 degrees "
                        "(docs/model.md §2; default 0)")
    p.add_argument("--seed", type=checks.SEED, default=111, help=seed_help)
