"""The sound of a run: beat clicks and the robot's footsteps, as samples.

A person watching the robot should *hear* whether it is in step: each beat is a short
high click, each foot touchdown a short low knock with its own pitch per leg, so a trot
sounds as two alternating pairs and a locked gait as knocks falling on (or between) the
clicks.  Everything here is pure: event times in, float32 samples out; the app's live
output (:mod:`app.sound`), ``--wav`` recordings and the videos' audio track all mix with
:func:`mix`, so what a recording carries is what the speaker played.

Times are seconds on the run's own clock (session time: decision j covers [0.1 j, 0.1 (j+1))).
A sound starts at the sample ``round(t * rate)``: sample-accurate to the simulated time.
"""

from __future__ import annotations

import enum
import wave
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from corob.errors import UserError

__all__ = ["SoundSet", "parse_sound_set", "click", "footstep", "FOOTSTEP_HZ", "CLICK_HZ", "Event", "BEAT",
           "mix", "MixBuffer", "write_wav", "SAMPLE_RATE", "VOICES", "VOICE_PITCH", "footstep_kind", "waveform"]

#: The rate of recordings and videos (live output uses the device's own rate).
SAMPLE_RATE = 48_000
#: The beat click's tone: high, well above every footstep, so the two are told apart by ear and by filter.
CLICK_HZ = 2500.0
#: One pitch per leg, CPG order LH, RH, LF, RF (hind legs lower): a low knock, below 500 Hz.
FOOTSTEP_HZ = (196.0, 247.0, 294.0, 370.0)
#: The event kind of a beat; a footstep's kind is its leg index 0..3.
BEAT = -1


class SoundSet(enum.Enum):
    """What a run makes audible (``--sound``)."""

    BOTH = "both"
    BEATS = "beats"
    STEPS = "steps"
    OFF = "off"

    @property
    def beats(self) -> bool:
        return self in (SoundSet.BOTH, SoundSet.BEATS)

    @property
    def steps(self) -> bool:
        return self in (SoundSet.BOTH, SoundSet.STEPS)


def parse_sound_set(text: str) -> SoundSet:
    """``both``, ``beats``, ``steps`` or ``off`` (ValueError naming the valid ones otherwise)."""
    try:
        return SoundSet(str(text).strip().lower())
    except ValueError:
        raise UserError(f"--sound must be one of both, beats, steps, off; got {text!r}") from None


def click(sample_rate: float, duration_s: float = 0.012) -> np.ndarray:
    """The beat click, shape (n,), float32, peak 0.5: a 2.5 kHz tone with a 1.5 ms decay over a
    little noise (fixed seed), broadband enough for an onset detector to hear it."""
    n = max(1, int(round(duration_s * sample_rate)))
    t = np.arange(n) / sample_rate
    env = np.exp(-t / 0.0015)
    noise = np.random.default_rng(0).standard_normal(n)
    x = (np.sin(2 * np.pi * CLICK_HZ * t) + 0.3 * noise) * env
    return (0.5 * x / np.abs(x).max()).astype(np.float32)


#: Robots that hear each other (:mod:`corob.sim.duet`) each get their own footstep voice, so a duet can be
#: heard as two walkers: voice v's pitches are FOOTSTEP_HZ times VOICE_PITCH[v], and its overtone
#: (the second partial's multiple and level) is VOICE_OVERTONE[v].  Voice 0 is the solo robot's sound.
VOICE_PITCH = (1.0, 1.5, 0.75, 2.0, 1.25, 0.6, 1.75, 0.9)
VOICE_OVERTONE = ((2.0, 0.25), (3.0, 0.35), (1.5, 0.3), (2.0, 0.5), (2.5, 0.3), (3.0, 0.2), (1.5, 0.45), (4.0, 0.2))
#: How many robots have a voice of their own (footstep kinds 0 .. 4 VOICES - 1).
VOICES = len(VOICE_PITCH)


def footstep_kind(leg: int, voice: int = 0) -> int:
    """The event kind of a footstep of ``leg`` (0..3) in ``voice`` (0..VOICES-1): ``4 voice + leg``;
    voice 0's kinds are the legs themselves, as a solo run has them."""
    if not 0 <= int(leg) < 4 or not 0 <= int(voice) < VOICES:
        raise UserError(f"leg must be 0..3 and voice 0..{VOICES - 1}, got leg {leg!r}, voice {voice!r}")
    return 4 * int(voice) + int(leg)


def footstep(sample_rate: float, leg: int, duration_s: float = 0.06, voice: int = 0) -> np.ndarray:
    """A footstep of leg ``leg`` (0..3, CPG order), shape (n,), float32, peak 0.35.

    A knock: the leg's pitch with a 2 ms attack and a 12 ms decay, a touch of its octave,
    and a pitch drop of a tenth over the sound, as a padded foot on a hard floor.  ``voice``
    (0..VOICES-1) transposes it and changes its overtone: another robot's feet.
    """
    if not 0 <= int(leg) < 4:
        raise UserError(f"leg must be 0..3 (LH, RH, LF, RF), got {leg!r}")
    if not 0 <= int(voice) < VOICES:
        raise UserError(f"voice must be 0..{VOICES - 1}, got {voice!r}")
    n = max(1, int(round(duration_s * sample_rate)))
    t = np.arange(n) / sample_rate
    f = FOOTSTEP_HZ[int(leg)] * VOICE_PITCH[int(voice)] * (1.0 - 0.1 * t / duration_s)
    phase = 2 * np.pi * np.cumsum(f) / sample_rate
    env = (1.0 - np.exp(-t / 0.002)) * np.exp(-t / 0.012)
    mult, level = VOICE_OVERTONE[int(voice)]
    x = (np.sin(phase) + level * np.sin(mult * phase)) * env
    return (0.35 * x / np.abs(x).max()).astype(np.float32)


def waveform(sample_rate: float, kind: int) -> np.ndarray:
    """The sound of an event kind: :data:`BEAT` the click, ``4 voice + leg`` a footstep."""
    kind = int(kind)
    if kind == BEAT:
        return click(sample_rate)
    if not 0 <= kind < 4 * VOICES:
        raise UserError(f"event kind must be {BEAT} (a beat) or 0..{4 * VOICES - 1} (4 voice + leg), got {kind!r}")
    return footstep(sample_rate, kind % 4, voice=kind // 4)


@dataclass(frozen=True)
class Event:
    """A sound at ``t_s`` (s, the run's clock): ``kind`` :data:`BEAT`, a leg index 0..3, or another
    robot's footstep ``4 voice + leg`` (:func:`footstep_kind`)."""

    t_s: float
    kind: int


class _Waves:
    """The waveforms at one sample rate, made once."""

    def __init__(self, sample_rate: float):
        self.rate = float(sample_rate)
        self.beat = click(sample_rate)
        self.steps = [footstep(sample_rate, leg) for leg in range(4)]
        self.longest = max(self.beat.size, *(w.size for w in self.steps))
        self._voices: dict[int, np.ndarray] = {}

    def of(self, kind: int) -> np.ndarray:
        if kind == BEAT:
            return self.beat
        if 0 <= kind < 4:
            return self.steps[kind]
        if kind not in self._voices:  # another robot's feet (corob.sim.duet), made when first heard
            self._voices[kind] = waveform(self.rate, kind)
        return self._voices[kind]


def mix(events, duration_s: float, sample_rate: int = SAMPLE_RATE, sounds: SoundSet = SoundSet.BOTH) -> np.ndarray:
    """All ``events`` (``Event`` or ``(t_s, kind)`` pairs) mixed into a mono track of
    ``duration_s`` s, float32 shape (n,), clipped to [-1, 1].  ``sounds`` picks which kinds sound."""
    if not (np.isfinite(duration_s) and duration_s >= 0):
        raise UserError(f"duration_s must be a finite number of seconds >= 0, got {duration_s!r}")
    buf = MixBuffer(sample_rate, sounds)
    buf.add(events)
    return buf.take(int(round(duration_s * sample_rate)))


class MixBuffer:
    """Events mixed into a growing track, block by block (bounded memory for long runs is the
    caller's: :meth:`take` hands finished samples out and forgets them)."""

    def __init__(self, sample_rate: float = SAMPLE_RATE, sounds: SoundSet = SoundSet.BOTH):
        self.waves = _Waves(sample_rate)
        self.sounds = sounds
        self._buf = np.zeros(0, dtype=np.float32)
        self._base = 0  # sample index of _buf[0]

    def _wanted(self, kind: int) -> bool:
        return self.sounds.beats if kind == BEAT else self.sounds.steps

    def add(self, events) -> int:
        """Mix ``events`` in; returns how many fell before the samples already taken (dropped)."""
        dropped = 0
        for ev in events:
            t, kind = (ev.t_s, ev.kind) if isinstance(ev, Event) else ev
            kind = int(kind)
            if not self._wanted(kind) or not np.isfinite(t):
                continue
            w = self.waves.of(kind)
            i = int(round(t * self.waves.rate)) - self._base
            if i < 0:
                dropped += 1
                continue
            end = i + w.size
            if end > self._buf.size:
                grown = np.zeros(max(end, 2 * self._buf.size), dtype=np.float32)
                grown[:self._buf.size] = self._buf
                self._buf = grown
            self._buf[i:end] += w
        return dropped

    def take(self, n: int) -> np.ndarray:
        """The next ``n`` samples (zeros where nothing sounds), removed from the buffer."""
        out = np.zeros(n, dtype=np.float32)
        k = min(n, self._buf.size)
        out[:k] = self._buf[:k]
        self._buf = self._buf[k:].copy() if k < self._buf.size else np.zeros(0, dtype=np.float32)
        self._base += n
        return np.clip(out, -1.0, 1.0)



def write_wav(path, samples: np.ndarray, sample_rate: int = SAMPLE_RATE) -> Path:
    """Write mono float samples in [-1, 1] as 16-bit PCM WAV, through a temporary file moved into
    place when complete (an existing file is replaced only by a finished one)."""
    path = Path(path)
    x = np.clip(np.asarray(samples, dtype=np.float64), -1.0, 1.0)
    pcm = np.round(x * 32767.0).astype("<i2")
    tmp = path.with_name(f".{path.name}.partial")
    with wave.open(str(tmp), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(int(sample_rate))
        w.writeframes(pcm.tobytes())
    tmp.replace(path)
    return path
