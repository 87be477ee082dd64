"""``corob play``: a champion, an input, the robot in a window (or headless), everything in Rerun.

Inputs (``--input``): ``keyboard`` (space bar in the viewer, or in the terminal), ``mic``
(``mic:DEVICE`` for a given one), an audio file path, a MIDI file (``FILE.mid``), a MIDI input
(``midi[:PORT]``), or ``metronome[:BPM[:PATTERN]]`` (``metronome`` alone plays at the preset's
natural period / 0.8, see ``corob.model.metronome``).  ``--events`` picks what an audio input hands
the robot: its beats (the default: a song's beat, not its every note) or its onsets; a MIDI
file's default is its notes.  ``--list-inputs`` lists the audio and MIDI devices.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from corob import checks
from corob.errors import UserError

from .onsets import EVENT_CHOICES, INPUT_CHOICES
from .options import INPUT_HELP, add_run_options

__all__ = ["add_parser", "run", "list_inputs", "make_source", "inner_source", "check_wav", "check_window_and_sound"]

DEFAULT_RRD = "corob-play.rrd"
#: The default metronome: beats at 1.25 x the robot's natural period (the paper's Fig 6 slower case).
DEFAULT_RATIO = 1.25


class PlayError(UserError):
    """A user error of ``corob play``: one line, exit status 2."""


def add_parser(sub) -> None:
    p = sub.add_parser("play", help="tap or play a rhythm and watch the robot fall into step")
    p.add_argument("--preset", default=None, type=checks.nonempty_name, help="a preset name (see `corob presets`); default: the default preset")
    p.add_argument("--genome", help="a CPG genome instead of a preset (32 alleles)")
    p.add_argument("--filter", help="its filter genome (62 alleles)")
    p.add_argument("--body", default=None, help="normal or short (default: the preset's)")
    p.add_argument("--input", default="metronome", help=f"{INPUT_HELP} (default: metronome)")
    p.add_argument("--events", default=None, choices=EVENT_CHOICES,
                   help="what an audio input (FILE, mic) or a MIDI file hands the robot: its beats or its onsets "
                        "(default: beats for audio, the notes' onsets for a MIDI file)")
    p.add_argument("--list-inputs", action="store_true", help="list the audio and MIDI input devices and exit")
    add_run_options(p, duration_s=20, rrd=DEFAULT_RRD, seed_help="the CPG's and the filter's noise seed",
                    json_help="print the run's scores as one JSON object on the last line of stdout, with "
                              "locked_since_s: the simulated time from which the robot has been locked to the "
                              "beats without a break (or null)")
    p.add_argument("--stim-window", type=checks.window_arg, default=None, metavar="ON:OFF",
                   help="stimulus only between these times in s (e.g. 8:16, as the paper's Fig 6)")
    p.set_defaults(func=run)


def _robot_spec(args):
    from corob import presets
    from corob.model.genome import CPGGenome, FilterGenome, parse_alleles

    if args.filter and not args.genome:
        raise PlayError("--filter needs --genome (a preset brings its own filter)")
    if args.preset is not None and args.genome:
        raise PlayError("give either --preset or --genome/--filter, not both")
    if args.genome:
        cpg = CPGGenome.from_alleles(parse_alleles(args.genome))
        filt = FilterGenome.from_alleles(parse_alleles(args.filter)) if args.filter else None
        return [("custom", cpg, filt, args.body or "normal", None, None)]
    first = args.preset or presets.default_name()
    try:
        p = presets.load(first)
    except presets.PresetError as e:
        raise PlayError(str(e)) from None
    # "Next preset" cycles through the presets of the same body: the window's model is fixed.
    # A broken preset file is skipped with a warning (presets.load_all), never blocking this one.
    order = [p] + [q for q in presets.load_all() if q.name != p.name and q.body == p.body]
    # Each preset is played as it records: its filter and any adaptive time scale (corob.model.adaptive).
    return [(q.name, q.cpg, q.filter, args.body or q.body, q.t0_s, q.adaptive) for q in order]


def make_source(text: str, t0_s: float | None, seed: int, *, headless: bool, events: str | None = None):
    """The onset source named by ``--input`` (``events``: ``--events``, None for the default)."""
    audio = text == "mic" or text.startswith("mic:") or not (
        text in ("keyboard", "midi") or text.startswith(("midi:", "metronome")) or _is_midi_file(text))
    if events is not None and not (audio or _is_midi_file(text)):
        raise PlayError(f"--events is for audio inputs (FILE, mic) and MIDI files, not --input {text!r}")
    if text == "midi" or text.startswith("midi:"):
        from .midi import MidiError, MidiInputSource

        try:
            return MidiInputSource(text.split(":", 1)[1] if ":" in text else None)
        except MidiError as e:
            raise PlayError(str(e)) from None
    if _is_midi_file(text):
        from .midi import MidiError, MidiFileSource

        if not Path(text).exists():
            raise PlayError(f"--input {text!r}: no such MIDI file")
        try:
            return MidiFileSource(text, events=events or "onsets")
        except MidiError as e:
            raise PlayError(str(e)) from None
    events = events or "beats"
    if text == "keyboard":
        from .keyboard import TapSource

        return TapSource()
    if text == "mic" or text.startswith("mic:"):
        from .audio import AudioInputError, MicrophoneSource

        dev = text.split(":", 1)[1] if ":" in text else None
        try:
            return MicrophoneSource(device=int(dev) if dev and dev.isdigit() else dev, events=events)
        except AudioInputError as e:
            raise PlayError(str(e)) from None
    if text == "metronome" or text.startswith("metronome:"):
        from .metronome import Metronome, parse_metronome

        if text in ("metronome", "metronome:auto"):
            if not t0_s:
                raise PlayError("metronome without a tempo needs the robot's natural period; give metronome:BPM")
            text = f"metronome:{60.0 / (DEFAULT_RATIO * t0_s):.2f}"
        try:
            spec = parse_metronome(text)
        except ValueError as e:
            raise PlayError(str(e)) from None
        # The session's sound (app.sound) clicks the beats, on the window's delay.
        return Metronome(spec, seed=seed, audible=False)
    from .audio import AudioFileError, FileSource

    path = Path(text)
    if not path.exists():
        raise PlayError(f"--input {text!r}: no such file; valid inputs: {INPUT_CHOICES}")
    try:
        return FileSource(path, play=not headless, events=events)
    except AudioFileError as e:
        raise PlayError(str(e)) from None


def _is_live(text: str) -> bool:
    """Whether ``--input`` is played live (keys, a microphone, a MIDI port): the forms make_source reads
    so, not a file whose name begins with "mic"."""
    return text in ("keyboard", "mic", "midi") or text.startswith(("mic:", "midi:"))


def _is_midi_file(text: str) -> bool:
    return text.lower().endswith((".mid", ".midi"))


def list_inputs() -> str:
    """The audio devices and MIDI input ports, for ``--list-inputs``."""
    from .audio import list_devices
    from .midi import list_midi_inputs

    return f"{list_devices()}\n{list_midi_inputs()}\nOther --input choices: {INPUT_CHOICES}"


class _Windowed:
    """Only the stimulus inside [on, off) s passes (the Fig 6 protocol)."""

    def __init__(self, source, on: float, off: float):
        self.source, self.on, self.off = source, on, off
        self.name = f"{source.name} from {on:g} s to {off:g} s"
        self.period_hint_s = getattr(source, "period_hint_s", None)

    @property
    def latency_s(self) -> float:
        return getattr(self.source, "latency_s", 0.0)

    def _keep(self, times):
        import numpy as np

        t = np.asarray(times, dtype=float)
        return t[(t >= self.on) & (t < self.off)]

    def start(self, t0):
        self.source.start(t0)

    def poll(self):
        return list(self._keep(self.source.poll()))

    def stop(self):
        self.source.stop()

    def offline(self, duration_s):
        return self._keep(self.source.offline(duration_s))

    def offline_stream(self):
        """The inner source's lazy schedule (:meth:`app.metronome.Metronome.offline_stream`), windowed; or None."""
        make = getattr(self.source, "offline_stream", None)
        inner = make() if make is not None else None
        return None if inner is None else _KeptStream(inner, self._keep)


class _KeptStream:
    def __init__(self, inner, keep):
        self.inner, self.keep = inner, keep

    def until(self, t_end):
        return list(self.keep(self.inner.until(t_end)))


def inner_source(source):
    """The source a wrapper (the stimulus window) passes through; the source itself otherwise."""
    return getattr(source, "source", source)


def check_wav(text):
    """The ``--wav`` path, checked before anything runs (its folder exists, the name ends in .wav)."""
    if text is None:
        return None
    path = Path(text)
    if path.suffix.lower() != ".wav":
        raise PlayError(f"--wav must name a .wav file, got {text!r}")
    if not path.parent.is_dir():
        raise PlayError(f"--wav {text!r}: the folder {str(path.parent)!r} does not exist")
    if path.is_dir():
        raise PlayError(f"--wav {text!r} is a folder; give a file name ending in .wav")
    return path


def check_window_and_sound(args, prog: str, error=None, *, window: bool = True):
    """``(headless, sounds, wav)``: the options ``corob play`` and ``corob duet`` share, checked
    before anything runs. No display means headless, said once; ``--realtime`` is for headless
    runs; ``--sound`` names a sound set; ``--wav`` a .wav file in an existing folder.
    ``window=False``: the command opens no window whatever the display (a film)."""
    from corob.media.sonify import SoundSet, parse_sound_set

    from .viewer import display_available

    error = error or PlayError
    headless = args.headless or not window
    if not headless and not display_available():
        print(f"{prog}: no display found; running headless (use --headless to say so, or run under xvfb-run)",
              file=sys.stderr)
        headless = True
    if args.realtime and not headless:
        raise error("--realtime is for --headless runs; the window always runs in real time")
    try:
        sounds = parse_sound_set(args.sound) if args.sound is not None else SoundSet.BOTH
    except ValueError as e:
        raise error(str(e)) from None
    return headless, sounds, check_wav(args.wav)


def run_summary(session, name: str, source) -> dict:
    """``--json``: the last scores, measured again at the run's end, and since when it has been locked."""
    from corob import units

    lock = session.tracker.lock()
    scores = session.tracker.scores(session.period_hint_s, lock=lock)
    first = lock.first_beat_s

    def num(x):
        return None if x is None or not math.isfinite(x) else round(float(x), 6)

    return {"preset": name, "input": source.name, "simulated_s": round(session.frame * units.DECISION_S, 6),
            "onsets": session.queue.total, "first_beat_s": num(first),
            "locked_since_s": num(lock.since_s), "lock_nm": lock.nm,
            "lock_beats_from_first": num(lock.beats_after(first)) if first is not None else None,
            "lock_after_beats": num(lock.after_beats), "beat_period_s": num(lock.beat_period_s),
            "scores": {k: (num(v) if isinstance(v, float) else v) for k, v in scores.items()}}


def run(args) -> int:
    if args.list_inputs:
        print(list_inputs())
        return 0
    from corob import units
    from corob.sim.body import Body
    from corob.sim.robot import Robot

    from .loop import Controls, close_all
    from .rerun_log import RerunLogger
    from .session import Session
    from .viewer import Viewer

    from corob.media.sonify import SoundSet

    headless, sounds, wav = check_window_and_sound(args, "corob play")
    rrd = args.rrd or (DEFAULT_RRD if headless and not args.spawn else None)
    if rrd is not None:
        from .rerun_log import check_rrd

        try:
            check_rrd(rrd)  # before anything runs
        except ValueError as e:
            raise PlayError(str(e)) from None
    specs = _robot_spec(args)
    name, cpg, filt, body_name, t0, adaptive = specs[0]
    if filt is None:
        print(f"corob play: {name} has no filter; the robot walks but cannot hear the rhythm", file=sys.stderr)
    try:
        body = Body(body_name)
    except ValueError as e:
        raise PlayError(str(e)) from None
    robot = Robot(cpg, body, filt, adaptive=adaptive)
    if headless and not args.realtime and _is_live(args.input):
        raise PlayError(f"--input {args.input} needs real time: a window, or --headless --realtime")
    source = make_source(args.input, t0, args.seed, headless=headless, events=args.events)
    if args.stim_window:
        source = _Windowed(source, *args.stim_window)
    duration = args.duration if args.duration is not None else (20.0 if headless else None)
    sinks = []
    logger = None
    if rrd or args.spawn:
        logger = RerunLogger(body, rrd=rrd, spawn=args.spawn, name=name)
        sinks.append(logger)
    controls = Controls(i_dc=args.i_dc, theta_c=args.theta_c)
    viewer = None
    terminal = None
    speaker = None
    if not headless and sounds is not SoundSet.OFF:
        from .sound import SoundOut

        speaker = SoundOut(sounds)
    session = Session(robot, source, sinks=sinks, realtime=True if not headless else args.realtime,
                      duration_s=duration, controls=controls, seed=args.seed, sound=speaker,
                      beat_sound=bool(getattr(inner_source(source), "needs_clicks", False)),
                      record_sound=wav is not None)
    # The key presses go to the taps themselves, whatever window of time is let through.
    tap = getattr(inner_source(source), "tap", None)
    cycle = {"i": 0}

    def next_robot():
        cycle["i"] = (cycle["i"] + 1) % len(specs)
        n, c, f, _, _, a = specs[cycle["i"]]
        return Robot(c, body, f, adaptive=a), n

    session.next_robot = next_robot

    def on_key(key):
        msg = controls.apply(key)
        if msg:
            session.event(msg)

    if not headless:
        try:
            viewer = Viewer(body, on_tap=tap, on_key=on_key, show_ui=args.show_ui,
                            title_lines=[f"corob: {name} ({body_name})", f"input: {source.name}"])
        except RuntimeError:
            if logger is not None:
                logger.discard()  # nothing was recorded: the user's file stays as it was
            raise
        # The session copied its sinks when it was made: the window joins the session's own list.
        session.sinks.append(viewer)
        session.stop_when = lambda: not viewer.running
    try:  # from here on, whatever happens (Ctrl-C included), the window and the files are closed
        if headless and args.realtime and args.input == "keyboard":
            from .keyboard import KeyboardInputError, TerminalTaps

            try:
                terminal = TerminalTaps(on_tap=tap, on_key=on_key)
                terminal.start()
            except KeyboardInputError as e:
                raise PlayError(str(e)) from None
        print(f"corob play: {name} on the {body_name} body, input {source.name}"
              + (f", recording {rrd}" if rrd else ""), file=sys.stderr)
        session.run()
    except KeyboardInterrupt:
        pass
    finally:
        close_all(session, "corob play", terminal=terminal, logger=logger, viewer=viewer, wav=wav, sounds=sounds)
    if args.json:
        print(json.dumps(run_summary(session, name, source)))
    if speaker is not None:
        print(f"corob play: sound {speaker.summary()}", file=sys.stderr)
    elif viewer is None and args.sound not in (None, "off"):
        print("corob play: headless runs make no sound; --wav FILE records it", file=sys.stderr)
    ct = sorted(session.compute_times)
    if ct:
        import numpy as np

        print(f"corob play: {session.frame * units.DECISION_S:.1f} s simulated; compute per 0.1 s frame median "
              f"{np.median(ct) * 1000:.2f} ms, 99th percentile {np.percentile(ct, 99) * 1000:.2f} ms; "
              f"{session.queue.total} onsets ({session.queue.late} late); last scores "
              f"{ {k: (round(v, 3) if isinstance(v, float) else v) for k, v in session.scores.items()} }",
              file=sys.stderr)
    return 0
