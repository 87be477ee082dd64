"""``corob onsets FILE``: the onsets or beats ``corob play --input FILE`` would hand the robot.

So anyone can check the detector on their own recordings: an audio file (what libsndfile
reads) gets the app's onset detector (:class:`app.onsets.OnsetDetector`, the same streaming
path as the microphone) or the whole-file beat tracker (:func:`app.beats.track_beats`); a
MIDI file its note-ons or its tempo map's beats.  Text: one time in seconds per line;
``--json``: ``{"file": ..., "events": ..., "onsets_s" | "beats_s": [...]}``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from corob.errors import UserError

from .onsets import EVENT_CHOICES

__all__ = ["add_parser", "run", "events_of"]


def add_parser(sub) -> None:
    p = sub.add_parser("onsets", help="print the onsets or beats that corob play finds in an audio or MIDI file")
    p.add_argument("file", help="an audio file (WAV, FLAC, OGG, ...) or a MIDI file (.mid)")
    p.add_argument("--events", default="onsets", choices=EVENT_CHOICES, help="onsets (default) or beats")
    p.add_argument("--json", action="store_true", help="print a JSON object instead of one time per line")
    p.set_defaults(func=run)


def events_of(path, events: str = "onsets"):
    """The event times (s, shape (n,)) of an audio or MIDI file, as ``corob play`` finds them."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such file")
    if path.suffix.lower() in (".mid", ".midi"):
        from .midi import midi_events

        return midi_events(path, events)[0]
    from .audio import FileSource

    return FileSource(path, play=False, events=events).onsets()


def run(args) -> int:
    times = events_of(args.file, args.events)
    if args.json:
        print(json.dumps({"file": str(args.file), "events": args.events,
                          f"{args.events}_s": [round(float(t), 6) for t in times]}))
    else:
        for t in times:
            print(f"{t:.4f}")
        print(f"corob onsets: {len(times)} {args.events} in {args.file}", file=sys.stderr)
    return 0
