"""``corob duet``'s command line: its options (those it shares with ``corob play`` come from
:mod:`app.options`) and checks, without the session, so ``corob --help`` imports no runtime module.
The session is :mod:`app.duet`."""

from __future__ import annotations

from corob import checks
from corob.errors import UserError

from .options import INPUT_HELP, add_run_options

__all__ = ["add_parser", "DEFAULT_PRESETS", "DEFAULT_RRD", "MAX_ROBOTS"]

DEFAULT_RRD = "corob-duet.rrd"
DEFAULT_PRESETS = ("cpg-normal-seeded-m1", "cpg-normal-seeded-m2")
#: Most robots: the sound has this many voices, and real time ends well before.
MAX_ROBOTS = 8

COUPLING = checks.Number(0.0, 10.0, meaning="the height of a heard footstep's impulse, 1 = a tap's")
DELAY_MS = checks.Number(0.0, 2000.0, meaning="ms added to the one-decision latency")
ROBOTS = checks.Integer(2, MAX_ROBOTS, meaning="robots")
REFRACTORY_MS = checks.Number(0.0, 2000.0, meaning="ms within which later footsteps merge into the first")


def add_parser(sub, run) -> None:
    """``corob duet``'s options; ``run(args)`` runs the session (:func:`app.duet.run`, imported when it runs)."""
    p = sub.add_parser("duet", help="two or more robots that hear each other's footsteps fall into step")
    p.add_argument("--preset", action="append", default=None, type=checks.nonempty_name,
                   help="a robot's preset, once per robot, named A, B, ... in this order "
                        f"(default: {' and '.join(DEFAULT_PRESETS)}); with --robots N they repeat in turn")
    p.add_argument("--robots", type=ROBOTS, default=None, help="how many robots (default: one per --preset, at least 2)")
    p.add_argument("--coupling", type=COUPLING, default=0.5,
                   help="the height of a heard footstep's impulse, 1 = a tap's (default 0.5)")
    p.add_argument("--uncoupled", action="store_true", help="the robots do not hear each other (a person still is heard)")
    p.add_argument("--delay-ms", type=DELAY_MS, default=0.0,
                   help="sound travelling: added to the one-decision (100 ms) latency of hearing a footstep")
    p.add_argument("--topology", choices=("all", "ring"), default="all",
                   help="all: every robot hears every other; ring: each hears its two neighbours")
    p.add_argument("--feet", choices=("LH", "RH", "LF", "RF", "all"), default="LH",
                   help="which touchdowns a robot hears: one foot, one impulse per gait cycle (default LH), or all four")
    p.add_argument("--refractory-ms", type=REFRACTORY_MS, default=200.0,
                   help="a robot hears at most one footstep per this many ms (default 200): in a group, the others' "
                        "steps out of step with each other do not pile up into a faster beat")
    p.add_argument("--couple-at", type=checks.TIME_S, default=0.0, metavar="S",
                   help="the robots hear each other only from this time on (s): first out of step, then together")
    p.add_argument("--video", default=None, metavar="FILE",
                   help="film the run instead (headless, an .mp4 with the footsteps' sound; needs MUJOCO_GL=egl "
                        "or osmesa on a machine without a display)")
    p.add_argument("--video-size", type=_size, default=(960, 544), metavar="WxH",
                   help="the film's frame size in pixels (default 960x544)")
    p.add_argument("--deaf", default=None, metavar="ROBOTS",
                   help="robots that hear no other robot (letters, e.g. A): a leader the others follow")
    p.add_argument("--adaptive", default="auto", metavar="WHICH",
                   help="robots whose CPG retunes its tempo to what it hears (corob.model.adaptive): auto (default: each "
                        "robot that hears a slower one), none, all, or letters")
    p.add_argument("--input", default="none", help=f"a person joins: none (default), or {INPUT_HELP}")
    add_run_options(p, duration_s=40, rrd=f"{DEFAULT_RRD}; with --json none",
                    seed_help="robot i is seeded seed + 7 i (different starting phases)",
                    json_help="print the measures as one JSON object on the last line (runs the robots uncoupled too)")
    p.set_defaults(func=run)


def _size(text: str) -> tuple[int, int]:
    """``WxH`` pixels, each 16-4096 (``--video-size``)."""
    import argparse

    w, sep, h = str(text).lower().partition("x")
    try:
        size = (checks.PIXELS.check(int(w), "width"), checks.PIXELS.check(int(h), "height"))
    except (ValueError, UserError):
        size = None
    if not sep or size is None:
        raise argparse.ArgumentTypeError(f"must be WxH pixels, each 16-4096 (e.g. 960x544), got {text!r}")
    return size


_size.__name__ = "size"
