"""Audio onset sources: a microphone through PortAudio (``sounddevice``) and audio files.

Timing (the contract of ``app.onsets``): a microphone onset's time is the ADC time of its
sample.  PortAudio stamps each input block with ``inputBufferAdcTime`` on the stream's clock
(``stream.time``; on Linux/ALSA a wall clock that NTP may step), which is converted to
``time.perf_counter()`` by an offset measured by bracketing ``stream.time`` between two
``perf_counter()`` reads, at stream start and again every second.  The sample clock is
modelled as ``t(n) = ref + n / rate`` (:class:`SampleClock`): the samples come at a steady
rate, so ``ref`` is estimated from the stamps robustly, which removes their per-block jitter
and the transients of PulseAudio's ALSA plugin (the usual route to a microphone on Linux, and
CI's null sink): its stamps claim up to 0.7 s of latency for the first two seconds or so of a
stream, and up to 0.3 s when playback starts on a monitored sink.  Onsets found
before the stamps have settled are dropped (:attr:`MicrophoneSource.ready`).

The callback only copies the block and its stamps into a queue; a worker thread runs the
detector, so ``poll()`` costs nothing in the real-time loop.
"""

from __future__ import annotations

import collections
import math
import queue
import threading
import time
from pathlib import Path

import numpy as np

from corob.errors import UserError

from .onsets import EVENT_CHOICES, INPUT_CHOICES, OnsetDetector, detect_onsets

__all__ = ["AudioError", "AudioUnavailable", "AudioInputError", "AudioFileError", "list_devices",
           "MicrophoneSource", "FileSource", "SampleClock", "OutputClock", "open_output", "start_output",
           "StartedOutput", "clock_offset"]

PORTAUDIO_MISSING = "sounddevice needs the PortAudio library (apt install libportaudio2)"
FILE_FORMATS = "WAV, FLAC, OGG (and the other formats libsndfile reads: AIFF, MP3, ...)"


class AudioError(UserError, RuntimeError):
    """Base of the audio errors; the message is meant for the user as it stands."""


class AudioUnavailable(AudioError):
    """No audio library or no usable device (output side: callers fall back to silence)."""


class AudioInputError(AudioError):
    """A microphone cannot be used; the message lists the devices and the other inputs."""


class AudioFileError(AudioError):
    """An audio file cannot be read; one line naming the file and the supported formats."""


def _sounddevice():
    try:
        import sounddevice
    except ImportError:
        raise AudioUnavailable("audio needs the sounddevice package (pip install 'corob[app]')") from None
    except OSError:  # sounddevice raises OSError at import when libportaudio is absent
        raise AudioUnavailable(PORTAUDIO_MISSING) from None
    return sounddevice


def list_devices() -> str:
    """A readable list of the input and output devices PortAudio sees (or why there are none)."""
    try:
        sd = _sounddevice()
        devices = sd.query_devices()
        default_in, default_out = sd.default.device
        apis = [a["name"] for a in sd.query_hostapis()]
    except AudioUnavailable as e:
        return str(e)
    except Exception as e:  # PortAudio refusing to enumerate: say so rather than crash a listing
        return f"PortAudio cannot list devices: {e}"
    lines = []
    for kind, default in (("input", default_in), ("output", default_out)):
        key = f"max_{kind}_channels"
        found = [d for d in devices if d[key] > 0]
        lines.append(f"{kind} devices:" + ("" if found else " none"))
        for d in found:
            mark = "  (default)" if d["index"] == default else ""
            lines.append(f"  {d['index']}: {d['name']} ({apis[d['hostapi']]}), {d[key]} channels, "
                         f"{d['default_samplerate']:g} Hz{mark}")
    return "\n".join(lines)


def _input_error(what: str) -> AudioInputError:
    return AudioInputError(f"{what}\n{list_devices()}\nOther --input choices: {INPUT_CHOICES}")


def clock_offset(stream, tries: int = 5) -> float:
    """``time.perf_counter() - stream.time`` in seconds, from the tightest of ``tries``
    brackets of ``stream.time`` between two ``perf_counter()`` reads."""
    best = (math.inf, 0.0)
    for _ in range(tries):
        a = time.perf_counter()
        st = stream.time
        b = time.perf_counter()
        best = min(best, (b - a, (a + b) / 2.0 - st))
    return best[1]


def open_output(make_callback, *, device=None, sample_rate=None, channels: int = 1, blocksize: int = 512):
    """An unstarted ``sounddevice.OutputStream`` on ``device`` (None: the default output).

    ``make_callback(sample_rate)`` returns the stream callback, called with ``blocksize``
    frames.  Returns ``(stream, sample_rate, device_name)``; raises :class:`AudioUnavailable` when there is no library,
    no output device or the device refuses the stream.
    """
    sd = _sounddevice()
    try:
        if device is None and sd.default.device[1] < 0:
            raise AudioUnavailable("no audio output device")
        info = sd.query_devices(device, "output")
        sr = float(sample_rate or info["default_samplerate"])
        ch = max(1, min(int(channels), int(info["max_output_channels"])))
        # High latency: the sound is placed by time stamps, so a deep buffer costs no accuracy
        # and spares the underruns a Python callback gets at PulseAudio's low latency.
        stream = sd.OutputStream(device=info["index"], samplerate=sr, channels=ch, dtype="float32",
                                 blocksize=int(blocksize), latency="high", callback=make_callback(sr))
    except AudioUnavailable:
        raise
    except Exception as e:  # PortAudioError, ValueError (no such device): all mean "no sound"
        raise AudioUnavailable(f"cannot open audio output ({e})") from None
    return stream, sr, info["name"]


class StartedOutput(collections.namedtuple("StartedOutput", "stream clock sample_rate name status")):
    """What :func:`start_output` got: a started stream and its :class:`OutputClock`, or None and None
    with ``status`` saying why the output is silent (``"silent: ..."``)."""


def start_output(make_callback, t0: float, *, device=None, blocksize: int = 512, attach=None) -> StartedOutput:
    """Open and start an output stream, falling back to silence: the one place the app's sound outputs
    (the metronome's clicks, the session's footsteps) decide that there is no sound and say why.

    ``make_callback`` and ``device`` as for :func:`open_output`; ``t0`` the session's
    ``perf_counter`` origin for the :class:`OutputClock`; ``attach(clock)``, if given, runs before the
    stream starts, so a callback that reads the clock has it from the first block.  Never raises
    for a missing or refusing device.
    """
    try:
        stream, sr, name = open_output(make_callback, device=device, blocksize=blocksize)
    except AudioUnavailable as e:
        return StartedOutput(None, None, 0.0, "", f"silent: {e}")
    try:
        clock = OutputClock(stream, sr, blocksize, t0)
        if attach is not None:
            attach(clock)
        stream.start()
    except Exception as e:  # PortAudioError on start: no sound, but the session runs on
        close_stream(stream)
        return StartedOutput(None, None, float(sr), name, f"silent: cannot start audio output ({e})")
    return StartedOutput(stream, clock, float(sr), name, "playing")


def close_stream(stream) -> None:
    """Stop and close a PortAudio stream, best effort (None: nothing to do)."""
    if stream is None:
        return
    try:
        stream.stop()
        stream.close()
    except Exception:  # a device that vanished mid-run; closing is best effort
        pass


class SampleClock:
    """The stream-clock time of an input stream's sample 0, from the blocks' ADC stamps.

    Every block k gives ``ref_k = stamp_k - n_k / rate`` (n_k: index of its first sample).
    The samples arrive at a steady rate, so the true ``ref`` only drifts slowly (audio clock
    against system clock) and jumps only when samples are lost (an input overflow); the
    stamps are trusted only as far as that allows:

    * a block whose reported latency (callback time minus stamp) exceeds ``plausible_s`` is
      ignored: PulseAudio's ALSA plugin claims up to 0.7 s for about the first two seconds
      of a stream, and up to 0.3 s for a second when playback starts on a monitored sink,
      while the samples keep coming on time;
    * the estimate starts once the plausible ``ref_k`` stay within ``tol_s`` over
      ``settle_s`` (after ``settle_max_s`` with no such run, every stamp is taken as it is);
    * it follows drift by a one-pole filter (``alpha``) of the ``ref_k`` within ``tol_s`` of
      it and ignores the others; it re-anchors after an overflow, on a steady run of later
      stamps (``settle_s``: the stamps had been claiming too much latency, as PulseAudio's do
      in plateaus of a few ms for the first seconds), and on earlier stamps that hold
      steady for ``jump_s``.
    """

    def __init__(self, sample_rate: float, block: int, *, tol_s: float = 0.002, settle_s: float = 0.15,
                 settle_max_s: float = 3.0, plausible_s: float = 0.1, jump_s: float = 2.0, alpha: float = 0.02):
        self.sample_rate = float(sample_rate)
        self.tol_s, self.settle_max_s, self.plausible_s, self.jump_s, self.alpha = \
            tol_s, settle_max_s, plausible_s, jump_s, alpha
        self._recent: collections.deque = collections.deque(maxlen=max(4, int(round(settle_s * sample_rate / block))))
        self.ref: float | None = None
        self._unsettled_from = 0  # sample index where the current settling began
        self._outlier_from: int | None = None
        self.reanchors = 0
        self.ignored = 0  # blocks with an implausible reported latency

    def update(self, stamp_s: float, n_first: int, *, overflow: bool = False, reported_latency_s: float = 0.0) -> bool:
        """Take the stamp (stream clock, s) of the block whose first sample is ``n_first``;
        returns whether :meth:`time_of` is usable."""
        rec = self._recent
        if overflow:
            self.ref, self._unsettled_from = None, n_first
            rec.clear()
        waited = (n_first - self._unsettled_from) / self.sample_rate
        if self.ref is None and waited > self.settle_max_s:
            self.plausible_s = math.inf  # the stamps never looked right: take them as they come
        if reported_latency_s > self.plausible_s:
            self.ignored += 1
            return self.ref is not None
        r = stamp_s - n_first / self.sample_rate
        rec.append(r)
        steady = len(rec) == rec.maxlen and max(rec) - min(rec) < self.tol_s
        if self.ref is None:
            if steady or waited > self.settle_max_s:
                self.ref, self._outlier_from = float(np.median(rec)), None
            return self.ref is not None
        d = r - self.ref
        if abs(d) < self.tol_s:
            self.ref += self.alpha * d
            self._outlier_from = None
            return True
        if self._outlier_from is None:
            self._outlier_from = n_first
        # Stamps that err claim too much latency (too early), never too little: a steady run
        # of later stamps is the truth at once, a steady run of earlier ones only if it lasts.
        hold = 0.0 if d > 0 else self.jump_s
        if steady and (n_first - self._outlier_from) / self.sample_rate >= hold:
            self.ref, self._outlier_from = float(np.median(rec)), None
            self.reanchors += 1
        return True

    def time_of(self, t_s: float) -> float:
        """Stream-clock time of the sample ``t_s`` seconds after sample 0."""
        return self.ref + t_s


class OutputClock:
    """When each sample of an output stream reaches the speaker, on the session clock.

    The output callback calls :meth:`update` with its ``time_info`` and the index of the
    block's first sample; :attr:`ready` turns true once the DAC stamps have settled (PulseAudio
    asks for about 0.5 s of audio up front and stamps it as if it played at once), and then
    :meth:`session_time` maps sample indices to session seconds.  :meth:`refresh` (from the
    main thread, now and then) re-measures the stream-to-perf_counter offset.
    """

    def __init__(self, stream, sample_rate: float, block: int, t0: float):
        self.stream = stream
        self.sample_rate = float(sample_rate)
        self.t0 = float(t0)
        self.offset = clock_offset(stream)
        self._clock = SampleClock(sample_rate, block, plausible_s=math.inf)
        self._next_refresh = time.perf_counter() + 1.0
        self.underflows = 0  # blocks the device played before the callback filled them
        self.stalls = 0  # gaps between callbacks long enough to have starved the device
        self._last_perf: float | None = None
        self._stall_s = max(0.1, 8.0 * block / self.sample_rate)

    @property
    def ready(self) -> bool:
        return self._clock.ref is not None

    def update(self, time_info, n_first: int, status=None) -> bool:
        """Take a callback's DAC stamp (and its status flags); returns :attr:`ready`."""
        if status is not None and status.output_underflow:
            self.underflows += 1
        now = time.perf_counter()
        if self.ready and self._last_perf is not None and now - self._last_perf > self._stall_s:
            self.stalls += 1
        self._last_perf = now
        return self._clock.update(time_info.outputBufferDacTime, n_first)

    @property
    def glitches(self) -> int:
        """Underflows, stalls and jumps of the DAC timing: times the sound may have come late."""
        return self.underflows + self.stalls + self._clock.reanchors

    def session_time(self, n: int) -> float:
        """Session time (s) at which output sample ``n`` is heard (requires :attr:`ready`)."""
        return self._clock.time_of(n / self.sample_rate) + self.offset - self.t0

    def refresh(self) -> None:
        if time.perf_counter() > self._next_refresh:
            self._next_refresh = time.perf_counter() + 1.0
            try:
                self.offset = clock_offset(self.stream)
            except Exception:  # a stream closed meanwhile keeps its last offset
                pass


class MicrophoneSource:
    """Onsets from an audio input device (see the module docstring for the timing).

    ``device``: PortAudio index or name substring (None: the default input); ``sample_rate``
    in Hz (None: the device's); ``events``: ``"onsets"`` (the
    :class:`~app.onsets.OnsetDetector`, ``detector`` its keywords) or ``"beats"`` (the causal
    :class:`~app.beats.LiveBeatTracker`); the stream's block is one hop of either.
    Raises :class:`AudioInputError` when there is no such input device; ``start()`` raises it
    when the device cannot be opened.  Onsets flow once the stamps have settled
    (:meth:`wait_ready`; about 1.5 to 3 s after ``start()`` on PulseAudio, at once on plain ALSA).
    """

    period_hint_s = None
    #: Deliver onsets after this long even if the stamps never settle (see :class:`SampleClock`).
    SETTLE_MAX_S = 3.0

    def __init__(self, device=None, sample_rate=None, *, events: str = "onsets", **detector):
        self.events = _events_choice(events)
        try:
            sd = _sounddevice()
        except AudioUnavailable as e:
            raise _input_error(f"no microphone: {e}") from None
        try:
            if device is None:
                d_in = sd.default.device[0]
                if d_in < 0:
                    found = [d for d in sd.query_devices() if d["max_input_channels"] > 0]
                    if not found:
                        raise _input_error("no audio input device found")
                    d_in = found[0]["index"]
                info = sd.query_devices(d_in, "input")
            else:
                info = sd.query_devices(device, "input")
        except AudioInputError:
            raise
        except Exception as e:  # ValueError: no such device / not an input; PortAudioError
            raise _input_error(f"audio input device {device!r} cannot be used: {e}") from None
        self._sd = sd
        self.device = int(info["index"])
        self.device_name = str(info["name"])
        self._max_channels = int(info["max_input_channels"])
        self.sample_rate = float(sample_rate or info["default_samplerate"])
        if self.events == "beats":
            from .beats import LiveBeatTracker

            self.detector = LiveBeatTracker(self.sample_rate)
        else:
            self.detector = OnsetDetector(self.sample_rate, **detector)
        self.name = f"mic ({self.device_name}, device {self.device})" + (" (beats)" if self.events == "beats" else "")
        # What the session waits for: the device's buffering, one block, the detector's wait,
        # and a few milliseconds for the worker thread to wake.
        self.latency_s = float(info["default_low_input_latency"]) + self.detector.hop / self.sample_rate \
            + self.detector.latency_s + 0.005
        self._stream = None
        self._thread = None
        self._blocks: queue.SimpleQueue = queue.SimpleQueue()
        self._onsets: collections.deque = collections.deque()
        self._stop_flag = threading.Event()
        self._ready = threading.Event()
        self.error: BaseException | None = None
        self.dropped = 0  # onsets before the stamps settled
        self.overflows = 0
        self.clock: SampleClock | None = None
        self.processed_until_s: float | None = None

    # -- OnsetSource ---------------------------------------------------------------------------

    def start(self, t0: float) -> None:
        self.stop()
        self._t0 = float(t0)
        self.detector.reset()
        self._stop_flag.clear()
        self._ready.clear()
        self.error = None
        self._blocks = queue.SimpleQueue()
        blocks = self._blocks

        def callback(indata, frames, time_info, status):
            # Copy and stamp only: detection happens in the worker.
            x = indata[:, 0].copy() if indata.shape[1] == 1 else indata.mean(axis=1)
            blocks.put((x, time_info.inputBufferAdcTime, time_info.currentTime, time.perf_counter(),
                        bool(status.input_overflow)))

        stream, error = None, None
        # Some hardware devices open only in stereo; a mono request is tried first.
        for channels in sorted({1, min(2, self._max_channels)}):
            try:
                stream = self._sd.InputStream(device=self.device, samplerate=self.sample_rate, channels=channels,
                                              dtype="float32", blocksize=self.detector.hop, latency="low",
                                              callback=callback)
                break
            except Exception as e:  # PortAudioError: retried, then reported with the device list
                error = e
        try:
            if stream is None:
                raise error
            self._offset = clock_offset(stream)
            stream.start()
        except Exception as e:
            close_stream(stream)
            raise _input_error(f"cannot open audio input device {self.device} ({self.device_name}): {e}") from None
        self._stream = stream
        self._stream_latency = float(stream.latency)
        self.latency_s = self._stream_latency + self.detector.hop / self.sample_rate + self.detector.latency_s + 0.005
        self._thread = threading.Thread(target=self._work, name="corob-mic", daemon=True)
        self._thread.start()

    def poll(self) -> list[float]:
        if self.error is not None:
            err, self.error = self.error, None
            raise AudioInputError(f"the microphone stopped: {err}") from err
        out = []
        while self._onsets:
            out.append(self._onsets.popleft())
        return out

    def stop(self) -> None:
        self._stop_flag.set()
        stream, self._stream = self._stream, None
        close_stream(stream)
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout=2.0)

    def offline(self, duration_s: float) -> np.ndarray:
        raise AudioInputError("a microphone has no offline mode: it needs a device and real time; "
                              "use --input FILE or metronome:BPM for headless runs")

    # -- readiness -----------------------------------------------------------------------------

    # processed_until_s: the session time up to which the input has been analysed (None
    # before ready); every onset before it, less the detector's latency_s, has been queued.

    @property
    def ready(self) -> bool:
        """Whether the stream's ADC stamps have settled and onsets are being delivered."""
        return self._ready.is_set()

    def wait_ready(self, timeout_s: float = 5.0) -> bool:
        """Block until :attr:`ready` (True) or the timeout (False)."""
        return self._ready.wait(timeout_s)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()

    # -- the worker ----------------------------------------------------------------------------

    def _work(self) -> None:
        try:
            self._loop()
        except BaseException as e:  # surfaced by poll(): a silent dead thread would look like silence
            self.error = e

    def _loop(self) -> None:
        sr = self.sample_rate
        det = self.detector
        clock = None
        n = 0  # samples received
        next_offset_check = time.perf_counter() + 1.0
        while not self._stop_flag.is_set():
            try:
                x, adc, cur, perf, overflow = self._blocks.get(timeout=0.1)
            except queue.Empty:
                continue
            self.overflows += overflow
            if clock is None:
                # Host APIs without ADC stamps get callback-time stamps, jittery by a few ms.
                # A stamp is plausible within the stream's buffering, two blocks and some slack.
                clock = SampleClock(sr, x.size, plausible_s=self._stream_latency + 2 * x.size / sr + 0.005,
                                    tol_s=0.002 if adc > 0 else 0.01, settle_max_s=self.SETTLE_MAX_S)
                self.clock = clock
            if adc > 0:
                stamp, reported = adc, (cur - adc if cur > 0 else 0.0)
            elif cur > 0:
                stamp, reported = cur - x.size / sr - self._stream_latency, 0.0
            else:
                stamp, reported = perf - self._offset - x.size / sr - self._stream_latency, 0.0
            ok = clock.update(stamp, n, overflow=overflow, reported_latency_s=reported)
            n += x.size
            if ok and not self._ready.is_set():
                self._ready.set()
            if perf > next_offset_check:
                stream = self._stream
                try:
                    if stream is not None:
                        self._offset = clock_offset(stream)
                except Exception:  # closed by stop() meanwhile; the loop ends next turn
                    pass
                next_offset_check = perf + 1.0
            onsets = det.process(x)
            if not ok:
                self.dropped += len(onsets)
                continue
            shift = self._offset - self._t0
            self._onsets.extend(clock.time_of(t) + shift for t in onsets)
            self.processed_until_s = clock.time_of(n / sr) + shift


def _events_choice(events: str) -> str:
    if events not in EVENT_CHOICES:
        raise AudioError(f"events must be one of {', '.join(EVENT_CHOICES)}, got {events!r}")
    return events


class FileSource:
    """Onsets or beats of an audio file.

    ``events="onsets"``: the onsets, found by the same streaming detector as the microphone's
    (``offline(d)``: :func:`~app.onsets.detect_onsets` over the whole file); ``"beats"``: the beats, from the
    whole-file tracker :func:`app.beats.track_beats` (the file is known ahead).  Live, the file plays in real
    time, audibly on the default output when there is one (``play=True``), else silently by
    the clock (``audio_status`` says which); ``poll()`` returns the onsets whose time has come,
    at ``play_start_s + file time``.  Silent, ``play_start_s`` is the session time of
    ``start()``; audible, it is when the file's first sample reaches the speaker: the output
    plays silence until its timing has settled (:class:`OutputClock`), so no onset is late.
    ``detector``: keywords of :class:`~app.onsets.OnsetDetector`.
    """

    period_hint_s = None
    latency_s = 0.0  # onsets are known ahead of the sound
    #: Give up on a silent output after this long and play by the clock instead.
    OUTPUT_TIMEOUT_S = 5.0
    OUTPUT_BLOCK = 512

    def __init__(self, path, play: bool = True, *, device=None, events: str = "onsets", **detector):
        self.path = Path(path)
        self.events = _events_choice(events)
        try:
            import soundfile
        except (ImportError, OSError):
            raise AudioFileError(f"{self.path}: reading audio files needs the soundfile package "
                                 f"(pip install soundfile)") from None
        try:
            data, sr = soundfile.read(str(self.path), dtype="float32", always_2d=True)
        except Exception as e:  # LibsndfileError, TypeError for odd files: all mean "unreadable"
            reason = " ".join(str(e).split())
            raise AudioFileError(f"{self.path}: cannot read audio ({reason}); "
                                 f"supported formats: {FILE_FORMATS}") from None
        if data.shape[0] == 0:
            raise AudioFileError(f"{self.path}: the file has no samples; supported formats: {FILE_FORMATS}")
        if not np.all(np.isfinite(data)):
            bad = int(np.count_nonzero(~np.isfinite(data)))
            raise AudioFileError(f"{self.path}: {bad} samples are NaN or infinite (a float file written "
                                 f"from a broken computation?); the file cannot be used")
        self.sample_rate = float(sr)
        self.data = data  # (n, channels), for playback
        self.duration_s = data.shape[0] / self.sample_rate
        self.play = bool(play)
        self.device = device
        self._detector_kw = detector
        self.detector = OnsetDetector(self.sample_rate, **detector)
        self.name = f"file {self.path.name}" + (" (beats)" if self.events == "beats" else "")
        self._onsets: np.ndarray | None = None
        self._lock = threading.Lock()
        self._stream = None
        self._clock: OutputClock | None = None
        self.play_start_s: float | None = None
        self._released = 0
        self.audio_status = "off (play=False)" if not self.play else "not started"

    @property
    def output_glitches(self) -> int:
        """Output underflows and timing jumps so far (the sound may then run late)."""
        return self._clock.glitches if self._clock is not None else 0

    def onsets(self) -> np.ndarray:
        """All events of the file (s from its start), shape (n,): the onsets (:func:`~app.onsets.detect_onsets`)
        or the beats."""
        if self._onsets is None and self.events == "beats":
            from .beats import track_beats

            self._onsets = track_beats(self.data, self.sample_rate)
        if self._onsets is None:
            # The streaming detector cuts any block into hops, so the whole file at once gives the
            # onsets the live stream would.
            self._onsets = detect_onsets(self.data, self.sample_rate, **self._detector_kw)
        return self._onsets

    def offline(self, duration_s: float) -> np.ndarray:
        if not isinstance(duration_s, (int, float)) or isinstance(duration_s, bool) or not duration_s >= 0:
            raise UserError(f"duration_s must be a number of seconds >= 0, got {duration_s!r}")
        t = self.onsets()
        return t[t < duration_s].copy()

    def start(self, t0: float) -> None:
        self.stop()
        self.onsets()
        self._t0 = float(t0)
        self._released = 0
        self.play_start_s = None
        self._started_s = time.perf_counter() - self._t0
        if self.play:
            try:
                self._open_output()
                return
            except AudioUnavailable as e:
                self.audio_status = f"silent: {e}"
        self.play_start_s = time.perf_counter() - self._t0

    def poll(self) -> list[float]:
        if self._onsets is None:
            return []
        now = time.perf_counter() - self._t0
        if self._clock is not None:
            self._clock.refresh()
        if self.play_start_s is None:
            if self._stream is not None and now - self._started_s > self.OUTPUT_TIMEOUT_S:
                self.stop()
                self.audio_status = "silent: the audio output never started playing"
                self.play_start_s = now
            return []
        j = int(np.searchsorted(self._onsets, now - self.play_start_s, side="right"))
        with self._lock:
            out = (self._onsets[self._released:j] + self.play_start_s).tolist()
            self._released = max(self._released, j)
        return out

    def stop(self) -> None:
        stream, self._stream = self._stream, None
        close_stream(stream)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()

    def _open_output(self) -> None:
        data = self.data
        state = {"n": 0, "first": None}  # output samples so far; output index of the file's sample 0

        def make_callback(sr):
            sd = _sounddevice()

            def callback(outdata, frames, time_info, status):
                n = state["n"]
                state["n"] = n + frames
                outdata.fill(0)
                clock = self._clock
                if clock is None or not clock.update(time_info, n, status):
                    return  # silence until the stamps can be trusted
                if state["first"] is None:
                    state["first"] = n + frames  # the file starts with the next block
                first = state["first"]
                # Re-read every block: the clock follows drift between audio and system clocks.
                self.play_start_s = clock.session_time(first)
                if n < first:
                    return
                chunk = data[n - first:n - first + frames]
                ch = min(chunk.shape[1], outdata.shape[1])
                outdata[:chunk.shape[0], :ch] = chunk[:, :ch]
                if ch < outdata.shape[1]:
                    outdata[:chunk.shape[0], ch:] = chunk[:, :1]
                if chunk.shape[0] < frames:
                    raise sd.CallbackStop

            return callback

        stream, sr, name = open_output(make_callback, device=self.device, sample_rate=self.sample_rate,
                                       channels=min(2, data.shape[1]), blocksize=self.OUTPUT_BLOCK)
        self._clock = OutputClock(stream, sr, self.OUTPUT_BLOCK, self._t0)
        try:
            stream.start()
        except Exception as e:
            close_stream(stream)
            raise AudioUnavailable(f"cannot start audio output ({e})") from None
        self._stream = stream
        self.audio_status = f"playing on {name}"
