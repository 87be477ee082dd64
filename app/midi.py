"""MIDI onset sources: a live MIDI input (keyboards, drum pads) and MIDI files.

* :class:`MidiInputSource` (``--input midi[:PORT]``): every note-on (velocity > 0) is an
  onset, stamped with ``time.perf_counter()`` when python-rtmidi's callback receives it.  A
  USB MIDI message takes about 1 ms to arrive and the callback runs on rtmidi's own thread, so
  the declared latency is small (:attr:`MidiInputSource.latency_s`).
* :class:`MidiFileSource` (``--input FILE.mid``): the exact note-on times of the file (notes
  struck within ``CHORD_S`` of each other are one onset), or with ``events="beats"`` every
  quarter note of its tempo map, in real time by the clock; like the metronome's beats, the
  session's sound clicks them (``needs_clicks``), silent headless.

mido reads the files; the ports need python-rtmidi and, on Linux, the ALSA sequencer
(``/dev/snd/seq``), which containers often lack: the error then says so in one line.
"""

from __future__ import annotations

import collections
import time
from pathlib import Path

import numpy as np

from corob.errors import SetupError, UserError

from .onsets import EVENT_CHOICES, INPUT_CHOICES

__all__ = ["MidiError", "MidiInputSource", "MidiFileSource", "midi_events", "list_midi_inputs"]

#: Note-ons closer than this are one onset (a chord, a flam).
CHORD_S = 0.010


class MidiError(UserError):
    """A MIDI port or file cannot be used; the message says why and what is valid."""


class MidiUnavailable(MidiError, SetupError):
    """No MIDI system on this machine (no python-rtmidi, no ALSA sequencer)."""


def _mido():
    try:
        import mido
    except ImportError:
        raise MidiUnavailable("MIDI needs the mido package (pip install 'corob[app]')") from None
    return mido


def _input_names() -> list[str]:
    mido = _mido()
    try:
        return list(mido.get_input_names())
    except ImportError:
        raise MidiUnavailable("MIDI ports need python-rtmidi (pip install 'corob[app]')") from None
    except Exception as e:  # rtmidi's SystemError: no ALSA sequencer (/dev/snd/seq) and the like
        raise MidiUnavailable(f"no MIDI system here ({' '.join(str(e).split())})") from None


def list_midi_inputs() -> str:
    """A readable list of the MIDI input ports (or why there are none)."""
    try:
        names = _input_names()
    except MidiError as e:
        return f"MIDI inputs: none ({e})"
    if not names:
        return "MIDI inputs: none"
    return "MIDI inputs:\n" + "\n".join(f"  {i}: {n}" for i, n in enumerate(names))


def _merge(times, within: float) -> np.ndarray:
    t = np.sort(np.asarray(times, dtype=np.float64))
    if t.size == 0:
        return t
    keep = [t[0]]
    for x in t[1:]:
        if x - keep[-1] > within:
            keep.append(x)
    return np.asarray(keep)


def midi_events(path, events: str = "onsets") -> tuple[np.ndarray, float]:
    """(event times in s, the file's length in s) of a MIDI file: its note-ons (velocity > 0,
    those within :data:`CHORD_S` merged) or, for ``events="beats"``, every quarter note of its
    tempo map from 0 to the last note-on.  Raises :class:`MidiError` naming the file."""
    mido = _mido()
    path = Path(path)
    if events not in EVENT_CHOICES:
        raise MidiError(f"events must be one of {', '.join(EVENT_CHOICES)}, got {events!r}")
    try:
        mid = mido.MidiFile(str(path))
    except (OSError, EOFError, ValueError, KeyError, IndexError) as e:
        raise MidiError(f"{path}: cannot read a MIDI file ({' '.join(str(e).split()) or type(e).__name__})") from None
    t, tick, on = 0.0, 0, []
    tempo = 500000  # microseconds per quarter note until the first set_tempo (the MIDI default)
    changes = [(0, 0.0, tempo)]  # (tick, seconds, tempo)
    for msg in mido.merge_tracks(mid.tracks):
        if msg.time:
            t += mido.tick2second(msg.time, mid.ticks_per_beat, tempo)
            tick += msg.time
        if msg.type == "set_tempo":
            tempo = msg.tempo
            changes.append((tick, t, tempo))
        elif msg.type == "note_on" and msg.velocity > 0:
            on.append(t)
    if not on:
        raise MidiError(f"{path}: the MIDI file has no notes")
    onsets = _merge(on, CHORD_S)
    if events == "onsets":
        return onsets, t
    beats = []
    k = 0
    while True:
        bt = k * mid.ticks_per_beat
        tk, ts, tp = [c for c in changes if c[0] <= bt][-1]  # the latest change (one at tick 0 replaces the default)
        b = ts + mido.tick2second(bt - tk, mid.ticks_per_beat, tp)
        if b > onsets[-1] + 1e-9:
            break
        beats.append(b)
        k += 1
    return np.asarray(beats), t


class MidiFileSource:
    """A MIDI file's exact onsets (or tempo-map beats) as an onset source.

    ``offline(d)`` is the events in [0, d).  Live, the events fall at ``start_s + t``, with
    ``start_s`` the session time of ``start()`` plus ``lead_in_s``; the source makes no sound
    itself: like the metronome (``needs_clicks``), the session's sound clicks its events.
    """

    latency_s = 0.0  # the events are known ahead
    period_hint_s = None
    needs_clicks = True

    def __init__(self, path, *, events: str = "onsets", lead_in_s: float = 0.1):
        self.path = Path(path)
        self.events = events
        self.times, self.length_s = midi_events(self.path, events)
        self.lead_in_s = float(lead_in_s)
        kind = "beats" if events == "beats" else "notes"
        self.name = f"MIDI file {self.path.name} ({self.times.size} {kind})"
        self.start_s: float | None = None
        self._t0 = 0.0
        self._released = 0

    def offline(self, duration_s: float) -> np.ndarray:
        if not isinstance(duration_s, (int, float)) or isinstance(duration_s, bool) or not duration_s >= 0:
            raise UserError(f"duration_s must be a number of seconds >= 0, got {duration_s!r}")
        return self.times[self.times < duration_s].copy()

    def start(self, t0: float) -> None:
        self._t0 = float(t0)
        self._released = 0
        self.start_s = time.perf_counter() - self._t0 + self.lead_in_s

    def poll(self) -> list[float]:
        if self.start_s is None:
            return []
        now = time.perf_counter() - self._t0
        j = int(np.searchsorted(self.times, now - self.start_s, side="right"))
        out = (self.times[self._released:j] + self.start_s).tolist()
        self._released = max(self._released, j)
        return out

    def stop(self) -> None:
        self.start_s = None


class MidiInputSource:
    """Onsets from a MIDI input port: note-on = onset, stamped on arrival (see the module docstring).

    ``port``: a port name, the start of one, or its index in :func:`list_midi_inputs`
    (None: the first port).  Raises :class:`MidiError` when there is no such port.
    """

    period_hint_s = None
    latency_s = 0.003  # the message's trip and rtmidi's callback thread waking

    def __init__(self, port=None):
        names = _input_names()
        if not names:
            raise MidiError(f"no MIDI input ports; connect a MIDI keyboard or pad, or use another --input: "
                            f"{INPUT_CHOICES}")
        if port is None or port == "":
            name = names[0]
        elif isinstance(port, int) or str(port).isdigit():
            i = int(port)
            if not 0 <= i < len(names):
                raise MidiError(f"MIDI port {port} does not exist; " + list_midi_inputs().replace("\n", "; "))
            name = names[i]
        else:
            found = [n for n in names if n == port] or [n for n in names if n.startswith(str(port))] \
                or [n for n in names if str(port).lower() in n.lower()]
            if not found:
                raise MidiError(f"no MIDI input port {port!r}; " + list_midi_inputs().replace("\n", "; "))
            name = found[0]
        self.port_name = name
        self.name = f"MIDI {name}"
        self._port = None
        self._onsets: collections.deque = collections.deque()
        self._t0 = 0.0
        self.received = 0  # note-ons since start()

    def start(self, t0: float) -> None:
        self.stop()
        self._t0 = float(t0)
        self.received = 0
        mido = _mido()

        def callback(msg):
            if msg.type == "note_on" and msg.velocity > 0:
                t = time.perf_counter() - self._t0
                self._onsets.append(t)
                self.received += 1

        try:
            self._port = mido.open_input(self.port_name, callback=callback)
        except Exception as e:  # rtmidi errors: the port vanished or is busy
            raise MidiError(f"cannot open MIDI input {self.port_name!r}: {' '.join(str(e).split())}") from None

    def poll(self) -> list[float]:
        out = []
        while self._onsets:
            out.append(self._onsets.popleft())
        return out

    def stop(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except Exception:  # a device unplugged mid-run; closing is best effort
                pass

    def offline(self, duration_s: float) -> np.ndarray:
        raise MidiError("a MIDI input has no offline mode: it needs a player and real time; "
                        "use --input FILE.mid for headless runs")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
