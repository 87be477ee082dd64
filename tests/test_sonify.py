"""The sound of a run (corob.media.sonify): clicks and footsteps placed to the sample, told apart by pitch."""

from __future__ import annotations

import wave

import numpy as np
import pytest

from corob.media import sonify
from corob.media.sonify import BEAT, FOOTSTEP_HZ, SoundSet, footstep, mix, parse_sound_set, write_wav

SR = sonify.SAMPLE_RATE


def _peak_hz(x, sr=SR):
    spec = np.abs(np.fft.rfft(x, 1 << 16))
    return np.fft.rfftfreq(1 << 16, 1 / sr)[spec.argmax()]


def test_each_leg_knocks_at_its_own_pitch_and_the_beat_clicks_far_above_them():
    for leg, hz in enumerate(FOOTSTEP_HZ):
        f = _peak_hz(footstep(SR, leg))
        assert abs(f - 0.95 * hz) < 0.08 * hz  # the pitch falls by a tenth over the knock
    assert _peak_hz(sonify.click(SR)) > 2000 > 4 * max(FOOTSTEP_HZ)
    assert len({round(_peak_hz(footstep(SR, g))) for g in range(4)}) == 4


def test_a_sound_starts_at_the_sample_of_its_time():
    events = [(0.25, BEAT), (0.5, 0), (0.7503, 3)]
    x = mix(events, 1.0)
    assert x.shape == (SR,) and x.dtype == np.float32
    for t, kind in events:
        i = int(round(t * SR))
        assert np.all(x[i - 50:i] == 0) and np.abs(x[i:i + 200]).max() > 0.05
    assert np.all(x[:int(0.25 * SR)] == 0)


def test_which_sounds_play_is_chosen_by_the_sound_set():
    events = [(0.1, BEAT), (0.3, 2)]
    beats, steps = mix(events, 0.5, sounds=SoundSet.BEATS), mix(events, 0.5, sounds=SoundSet.STEPS)
    assert np.abs(beats[int(0.3 * SR):]).max() == 0 and np.abs(beats).max() > 0
    assert np.abs(steps[:int(0.3 * SR)]).max() == 0 and np.abs(steps).max() > 0
    assert np.abs(mix(events, 0.5, sounds=SoundSet.OFF)).max() == 0
    assert parse_sound_set(" Both ") is SoundSet.BOTH
    with pytest.raises(ValueError, match="--sound must be one of both, beats, steps, off; got 'loud'"):
        parse_sound_set("loud")


def test_a_wav_file_holds_the_track_as_16_bit_pcm_and_replaces_a_file_only_when_complete(tmp_path):
    x = mix([(0.1, BEAT), (0.2, 1)], 0.4)
    out = tmp_path / "run.wav"
    out.write_bytes(b"an older recording")
    write_wav(out, x)
    with wave.open(str(out)) as w:
        assert (w.getnchannels(), w.getsampwidth(), w.getframerate(), w.getnframes()) == (1, 2, SR, x.size)
        y = np.frombuffer(w.readframes(x.size), "<i2") / 32767.0
    assert np.abs(y - x).max() < 1e-4
    assert not list(tmp_path.glob(".*partial"))


def test_bad_leg_and_duration_are_refused_with_what_is_valid():
    with pytest.raises(ValueError, match="leg must be 0..3"):
        footstep(SR, 4)
    with pytest.raises(ValueError, match="duration_s must be a finite number of seconds >= 0"):
        mix([], float("nan"))
