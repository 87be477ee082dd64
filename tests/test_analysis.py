"""Tests for corob.measures.analysis: synthetic traces with known answers, plus the paper's gait counts."""

from __future__ import annotations

import ast
import warnings
from pathlib import Path

import numpy as np
import pytest

import corob
from corob import units
from corob.measures import analysis as A

PAPER = Path(corob.__file__).parent / "data" / "paper"
SIGNS = np.array([-1.0, 1.0, -1.0, 1.0])


def oscillator(n_steps, period_steps, phases=(0.0, 0.0, 0.0, 0.0), offset=0.0, amp=1.0):
    """u of shape (n, 4, 3): A = offset + amp sin(2 pi (k/T + phase_i)), B in antiphase."""
    k = np.arange(n_steps)[:, None]
    x = 2 * np.pi * (k / period_steps + np.asarray(phases)[None, :])
    u = np.zeros((n_steps, 4, 3))
    u[:, :, 0] = offset + amp * np.sin(x)
    u[:, :, 1] = offset + amp * np.sin(x + np.pi)
    u[:, :, 2] = -0.3
    return u


def reference_period(u, start=0.33, mindelay=6, maxdelay=-1):
    """The reference's period as docs/model.md §6.1 describes it, with np.correlate and its indexing."""
    z = SIGNS * (np.maximum(u[..., 0], 0) + 1j * np.maximum(u[..., 1], 0))
    n = z.shape[0]
    seg = z[round(n * start):]
    n_seg = seg.shape[0]
    total = np.zeros(2 * n_seg - 1)
    for i in range(4):
        x = seg[:, i] - seg[:, i].mean()
        total += np.real(np.correlate(x, x, mode="full"))
    if maxdelay < 0:
        maxdelay = n_seg
    peak = mindelay + int(np.argmax(total[n_seg + mindelay: n_seg + maxdelay]))
    return 0 if peak == mindelay else peak


def random_trace(rng, n=3600):
    u = np.zeros((n, 4, 3))
    k = np.arange(n)
    period = rng.uniform(15, 90)
    for i in range(4):
        ph = rng.uniform(0, 1)
        for j in range(2):
            u[:, i, j] = (rng.uniform(-0.3, 0.5) + np.sin(2 * np.pi * (k / period + ph + 0.5 * j))
                          + 0.3 * np.sin(2 * np.pi * k / rng.uniform(10, 200)) + 0.2 * rng.standard_normal(n))
    return u


# --- limb signal and period ----------------------------------------------------------


def test_limb_signal_applies_relu_and_reference_signs():
    u = np.zeros((2, 4, 3))
    u[0, :, 0] = [1.0, 2.0, -1.0, 3.0]
    u[0, :, 1] = [-5.0, 0.5, 4.0, 1.0]
    z = A.limb_signal(u)
    assert z.shape == (2, 4)
    np.testing.assert_array_equal(z[0], [-1.0, 2.0 + 0.5j, -4.0j, 3.0 + 1.0j])
    np.testing.assert_array_equal(z[1], 0)


def test_fft_autocorrelation_equals_np_correlate():
    rng = np.random.default_rng(0)
    z = rng.standard_normal((300, 4)) + 1j * rng.standard_normal((300, 4))
    direct = np.zeros(599)
    via_parts = np.zeros(599)
    for i in range(4):
        x = z[:, i] - z[:, i].mean()
        direct += np.real(np.correlate(x, x, mode="full"))
        via_parts += np.correlate(x.real, x.real, "full") + np.correlate(x.imag, x.imag, "full")
    np.testing.assert_allclose(direct, via_parts, rtol=1e-12, atol=1e-9)
    fast = A._summed_acf(z[None])[0]
    np.testing.assert_allclose(fast, direct[299:], rtol=1e-10, atol=1e-9)


def test_pure_33_step_oscillation_has_period_33_and_reference_32():
    u = oscillator(4800, 33, phases=(0.0, 0.5, 0.25, 0.75))
    assert A.period_steps(u) == 33
    assert reference_period(u) == 32
    assert A.reference_period_steps(A.period_steps(u)) == 32
    assert A.period_s(u) == pytest.approx(units.steps_to_s(33))


@pytest.mark.parametrize("seed", range(12))
def test_period_is_reference_plus_one_on_random_traces(seed):
    rng = np.random.default_rng(seed)
    u = random_trace(rng)
    ours = A.period_steps(u)
    assert A.reference_period_steps(ours) == reference_period(u)
    maxdelay = int(rng.integers(20, 200))
    ours = A.period_steps(u, max_lag=maxdelay)
    assert A.reference_period_steps(ours) == reference_period(u, maxdelay=maxdelay)


def test_batch_period_matches_single():
    rng = np.random.default_rng(5)
    batch = np.stack([random_trace(rng, 1200) for _ in range(6)])
    expect = [A.period_steps(u, max_lag=150) for u in batch]
    np.testing.assert_array_equal(A.period_steps_batch(batch, max_lag=150), expect)


@pytest.mark.parametrize("kind", ["constant", "zero", "ramp", "decay"])
def test_no_period_for_non_oscillating_traces(kind):
    n = 3600
    k = np.arange(n)[:, None, None]
    u = {"constant": np.full((n, 4, 3), 0.7),
         "zero": np.zeros((n, 4, 3)),
         "ramp": np.broadcast_to(k * 1e-3, (n, 4, 3)),
         "decay": np.broadcast_to(np.exp(-k / 500.0), (n, 4, 3))}[kind]
    assert A.period_steps(u) == 0
    assert reference_period(u) == 0
    assert A.period_s(u) == 0.0


def test_max_lag_is_inclusive():
    u = oscillator(3600, 33)
    assert A.period_steps(u, max_lag=33) == 33
    assert A.period_steps(u, max_lag=32) == 32  # the acf is still rising at 32
    assert A.period_steps(u, max_lag=A.MIN_LAG_STEPS) == 0
    assert A.max_lag_steps(units.steps_to_s(33)) == 33
    assert A.max_lag_steps(2.25 * units.steps_to_s(32)) == 72


def test_period_rejects_wrong_shape():
    with pytest.raises(ValueError, match=r"\(steps, 4, 3\)"):
        A.period_steps(np.zeros((100, 4)))


# --- correlation and gait ------------------------------------------------------------

# Physical phase per limb (LH, RH, LF, RF) in cycles; offset 1 keeps h(u_A) unrectified, so
# that the flipped signals' correlations are +-1 exactly as docs/model.md §6.3 reasons.
PHYSICAL = {
    "trot": (0.0, 0.5, 0.5, 0.0),   # diagonals together -> flipped LH-RH, LF-RF positive
    "bound": (0.0, 0.0, 0.5, 0.5),  # girdles together -> flipped LH-RF, RH-LF positive
    "pronk": (0.0, 0.0, 0.0, 0.0),  # all together -> flipped LH-LF, RH-RF positive
}


@pytest.mark.parametrize("gait, corrind, label", [("trot", 1, "trot"), ("bound", 3, "bound"),
                                                   ("pronk", 2, "pace")])
def test_correlation_and_reference_label_of_synthetic_gaits(gait, corrind, label):
    u = oscillator(3600, 40, PHYSICAL[gait], offset=1.0)
    c, cmax, cind = A.limb_correlation(u)
    assert cmax == pytest.approx(1.0)
    assert cind == corrind
    assert A.gait_label(cmax, cind) == label
    assert np.all(np.tril(c) == 0)


def test_physical_pace_correlates_every_flipped_pair():
    # Same-side limbs together: the sign flips make all six pairs +1, so the reference's
    # label hinges on a tie; corob keeps its mapping and documents this.
    u = oscillator(3600, 40, (0.0, 0.5, 0.0, 0.5), offset=1.0)
    c, cmax, _ = A.limb_correlation(u)
    np.testing.assert_allclose(c[np.triu_indices(4, 1)], 1.0, atol=1e-12)


def test_correlation_matches_corrcoef_of_differenced_flipped_signal():
    rng = np.random.default_rng(3)
    u = random_trace(rng, 2000)
    c, cmax, cind = A.limb_correlation(u)
    dx = np.diff(SIGNS * np.maximum(u[1000:, :, 0], 0), axis=0)
    ref = np.triu(np.corrcoef(dx.T), k=1)
    np.testing.assert_allclose(c, ref, atol=1e-12)
    assert cmax == pytest.approx(ref.max())
    assert cind == int(np.argmax(ref))


def test_resting_cpg_is_walk_without_nan_or_warning():
    u = np.full((3600, 4, 3), -0.2)
    u[:, :, 0] = 0.4 + 1e-16 * (np.arange(3600)[:, None] % 3)  # at rest up to round-off
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c, cmax, cind = A.limb_correlation(u)
        assert A.period_steps(u) == 0
    assert np.all(np.isfinite(c)) and np.all(c == 0)
    assert (cmax, cind) == (0.0, 0)
    assert A.gait_label(cmax, cind) == "walk"


def test_one_limb_at_rest_zeroes_only_its_pairs():
    u = oscillator(3600, 40, PHYSICAL["trot"], offset=1.0)
    u[:, 3, :] = 0.5
    c, cmax, cind = A.limb_correlation(u)
    np.testing.assert_array_equal(c[:, 3], 0)
    assert cind == 1 and cmax == pytest.approx(1.0)


def test_independent_limbs_are_walk():
    rng = np.random.default_rng(11)
    u = rng.standard_normal((3600, 4, 3))
    _, cmax, cind = A.limb_correlation(u)
    assert cmax < 0.3
    assert A.gait_label(cmax, cind) == "walk"


@pytest.mark.parametrize("corrind, label", [(1, "trot"), (11, "trot"), (2, "pace"), (7, "pace"),
                                            (3, "bound"), (6, "bound"), (11.0, "trot"), (0, "walk")])
def test_gait_label_mapping(corrind, label):
    assert A.gait_label(0.8, corrind) == label
    assert A.gait_label(0.29, corrind) == "walk"
    assert A.gait_label(0.3, corrind) == label


def test_gait_label_rejects_impossible_index():
    with pytest.raises(ValueError, match="corrind 5"):
        A.gait_label(0.9, 5)
    with pytest.raises(ValueError, match="whole number"):
        A.gait_label(0.9, 2.5)


def test_gait_labels_vectorised():
    labels = A.gait_labels(np.array([[0.9, 0.9], [0.1, 0.5]]), np.array([[11.0, 6.0], [1.0, 7.0]]))
    assert labels.shape == (2, 2)
    assert labels.tolist() == [["trot", "bound"], ["walk", "pace"]]
    assert set(A.GAITS) == {"walk", "trot", "pace", "bound"}


def _read_alldata(name):
    lines = (PAPER / name).read_text().splitlines()
    return [ast.literal_eval(line) for line in lines[1::2]]


def test_paper_gait_counts_of_upright_cpgs():
    # docs/model.md §6.3: upright = height > 0.75 at both I_DC and period > 0; labels at I_DC = 0.5.
    rows = []
    for name, n_upright in [("cpg_alldata_5runs_forward.txt", 171),
                            ("cpg_short_alldata_5runs_forward.txt", 249)]:
        upright = [r for r in _read_alldata(name) if r[8] > 0.75 and r[9] > 0.75 and r[6] > 0]
        assert len(upright) == n_upright
        rows += upright
    labels = A.gait_labels([r[12] for r in rows], [r[14] for r in rows])
    counts = {g: int(np.sum(labels == g)) for g in A.GAITS}
    assert counts == {"walk": 83, "trot": 310, "pace": 10, "bound": 17}


# --- Q score -------------------------------------------------------------------------

T0_32 = units.steps_to_s(32)


def test_q_is_one_at_r_two():
    assert A.q_score(T0_32, 1.0, T0_32) == 1.0
    assert A.q_score_paper(T0_32, 1.0, T0_32) == 1.0
    assert A.q_score(2 * T0_32, 1.0, T0_32) == 1.0  # r = 4: a 1:2 lock


def test_q_uses_delivered_period_by_default():
    ratio = 1.618
    steps = units.period_steps(ratio * T0_32)  # 51.78 steps -> 52 delivered
    assert steps == 52
    locked = units.steps_to_s(steps)
    assert A.delivered_period_s(ratio * T0_32) == pytest.approx(locked)
    assert A.q_score(locked, ratio, T0_32) == 1.0
    assert A.q_score(2 * locked, ratio, T0_32) == 1.0
    r = 2 * locked / (ratio * T0_32)
    assert A.q_score_paper(locked, ratio, T0_32) == pytest.approx(1 / (1 + abs(round(r) - r) / 0.1))
    assert A.q_score_paper(locked, ratio, T0_32) < 0.95
    assert A.q_score(locked, ratio, T0_32, paper=True) == A.q_score_paper(locked, ratio, T0_32)
    assert A.q_score(locked, 9.0, 9.0, delivered_period_s=locked) == 1.0
    with pytest.raises(ValueError, match="not both"):
        A.q_score(locked, ratio, T0_32, paper=True, delivered_period_s=locked)


def test_q_zero_cases_and_sigma0():
    assert A.q_score(0.0, 1.0, T0_32) == 0.0
    assert A.q_score(2.3 * T0_32, 1.0, T0_32) == 0.0  # r = 4.6 > 4.5
    assert A.q_score(0.2 * T0_32, 1.0, T0_32) == pytest.approx(1 / (1 + 0.4 / 0.1))  # r < 0.5 rounds to 0
    assert A.q_score(1.25 * T0_32, 1.0, T0_32) == pytest.approx(1 / 6)  # r = 2.5
    assert A.q_score(T0_32, 1.0, T0_32, sigma0=0.1) == pytest.approx(0.5)


def test_q_vectorised():
    t_out = np.array([0.0, 1.0, 2.0, 2.3]) * T0_32
    q = A.q_score(t_out, 1.0, T0_32, sigma0=np.array([0.0, 0.0, 0.1, 0.0]))
    np.testing.assert_allclose(q, [0.0, 1.0, 0.5, 0.0])
    qp = A.q_score_paper(T0_32, np.array([0.618, 1.0, 1.618]), T0_32)
    assert qp.shape == (3,) and qp[1] == 1.0


def test_sigma0_is_mean_of_per_limb_std_over_the_slice():
    rng = np.random.default_rng(2)
    f = np.zeros((4801, 4))
    f[2400:] = rng.standard_normal((2401, 4)) * np.array([1.0, 2.0, 0.0, 3.0])
    f[:2400] = 100.0  # outside the slice: ignored
    expect = np.mean([f[2400:, i].std() for i in range(4)])
    assert A.sigma0(f) == pytest.approx(expect)
    assert A.sigma0(np.ones((4801, 4))) == 0.0
    with pytest.raises(ValueError, match=r"\(steps, 4\)"):
        A.sigma0(np.zeros((4801, 3)))


# --- wavelet sync ----------------------------------------------------------------------


def slow_wavelet_sync(u, period_s, dt_s=units.STEP_S, gamma=0.667, gamma2=2.0):
    x = np.diff(SIGNS * np.maximum(u[:, :, 0], 0), axis=0)
    tw = np.arange(-0.5, 0.5, dt_s)
    w = ((np.cos(2 * np.pi * tw / period_s) - np.exp(-0.5 / gamma**2))
         * np.exp(-0.5 * (tw * gamma / period_s) ** 2))
    g = np.exp(-0.5 * gamma2**2 * np.arange(-2, 2, dt_s) ** 2)
    out = [np.convolve(x[:, i], w, "same") / np.sum(w**2) for i in range(4)]
    return np.array([np.convolve(o**2, g, "same") for o in out]).T


def test_wavelet_sync_matches_direct_convolution():
    rng = np.random.default_rng(4)
    u = random_trace(rng, 1500)
    fast = A.wavelet_sync(u, 0.3, per_limb=True)
    slow = slow_wavelet_sync(u, 0.3)
    assert fast.shape == (1499, 4)
    np.testing.assert_allclose(fast, slow, rtol=1e-8, atol=1e-10 * slow.max())
    np.testing.assert_allclose(A.wavelet_sync(u, 0.3), slow.max(axis=1), rtol=1e-8, atol=1e-10 * slow.max())


def test_wavelet_sync_peaks_at_true_period():
    u = oscillator(2400, 40, (0.0, 0.5, 0.5, 0.0))
    t_true = units.steps_to_s(40)
    mid = slice(600, 1800)
    at_true = A.wavelet_sync(u, t_true)[mid].mean()
    at_far = A.wavelet_sync(u, 2.5 * t_true)[mid].mean()
    assert at_far < 0.1 * at_true
    norm = A.wavelet_sync(u, t_true, normalise=True)
    assert norm.max() == pytest.approx(1.0)


def test_wavelet_sync_of_rest_is_zero():
    s = A.wavelet_sync(np.full((1000, 4, 3), 0.3), 0.3, normalise=True)
    assert s.shape == (999,) and np.all(s == 0)


# --- events, PLV, n:m --------------------------------------------------------------------

TS = 0.4  # stimulus period, s


def test_event_and_onset_times():
    k = np.arange(2400)
    events = A.event_times(np.sin(2 * np.pi * k / 48 + 0.3))  # offset: no two-sample ties
    np.testing.assert_allclose(np.diff(events), units.steps_to_s(48), atol=1e-12)
    assert A.event_times(np.full(100, 2.0)).size == 0
    train = np.zeros(100)
    train[[3, 50]] = 1
    np.testing.assert_allclose(A.onset_times(train), units.steps_to_s(np.array([3, 50])))


def _skipped_onsets(n_beats, period_s, t0=0.0):
    on = t0 + np.arange(n_beats) * period_s
    return np.delete(on, np.arange(0, n_beats, 4))  # every 4th from the first, as docs/model.md §3.3


def test_plv_locked_events_with_small_jitter_is_high():
    rng = np.random.default_rng(0)
    onsets = _skipped_onsets(100, TS)
    events = np.arange(2, 98) * TS + 0.3 * TS + rng.normal(0, 0.02 * TS, 96)
    assert A.phase_locking_value(events, onsets) > 0.95
    assert A.phase_locking_value(events, onsets, period_s=TS) > 0.95


def test_plv_random_events_is_low():
    rng = np.random.default_rng(1)
    onsets = _skipped_onsets(400, TS)
    events = np.sort(rng.uniform(0, 399 * TS, 400))
    assert A.phase_locking_value(events, onsets) < 0.15


def test_plv_degenerate_inputs_are_zero():
    onsets = np.arange(10) * TS
    assert A.phase_locking_value([1.0], onsets) == 0.0
    assert A.phase_locking_value([], onsets) == 0.0
    assert A.phase_locking_value([1.0, 2.0], [0.5]) == 0.0
    assert A.phase_locking_value([100.0, 200.0], onsets) == 0.0  # all outside the span


@pytest.mark.parametrize("gait_over_stim, n, m", [(1.0, 1, 1), (2.0, 1, 2), (0.5, 2, 1), (1.5, 2, 3),
                                                  (4 / 3, 3, 4)])
def test_nm_locking_names_the_ratio(gait_over_stim, n, m):
    tg = gait_over_stim * TS
    onsets = _skipped_onsets(120, TS)
    events = 0.1 + np.arange(int(118 * TS / tg)) * tg
    lock = A.nm_locking(events, onsets)
    assert (lock.n, lock.m) == (n, m)
    assert lock.index > 0.95
    assert lock.ratio_measured == pytest.approx(n / m, rel=0.02)
    t = np.arange(0, 40, 0.01)
    via_phase = A.nm_locking_phases(2 * np.pi * t / tg, 2 * np.pi * t / TS)
    assert (via_phase.n, via_phase.m) == (n, m) and via_phase.index == pytest.approx(1.0)


def test_nm_locking_of_drifting_gait_is_low():
    rng = np.random.default_rng(7)
    tg = (1 + 5**0.5) / 2 * TS  # incommensurate with the beat
    onsets = np.arange(150) * TS
    events = np.cumsum(tg + rng.normal(0, 0.03 * tg, 90))
    lock = A.nm_locking(events, onsets, period_s=TS)
    assert lock.index < 0.3
    assert A.phase_locking_value(events, onsets, period_s=TS) < 0.3


def test_nm_locking_without_overlap():
    assert A.nm_locking([1.0], [0.0, 1.0]) == A.NMLock(0, 0, 0.0, 0.0)


def test_gait_phase_from_signal_tracks_a_sine():
    t = np.arange(4000) * units.STEP_S
    ph = A.gait_phase_from_signal(np.cos(2 * np.pi * t / TS))
    slope = np.polyfit(t[500:-500], ph[500:-500], 1)[0]
    assert slope == pytest.approx(2 * np.pi / TS, rel=1e-3)


# --- summary -----------------------------------------------------------------------------


def test_entrainment_scores_of_a_locked_run():
    p = 48
    n = 4800
    train = np.zeros(n)
    beats = np.arange(0, n, p)
    train[np.delete(beats, np.arange(0, beats.size, 4))] = 1
    u = oscillator(n, p, PHYSICAL["trot"], offset=0.2)
    t_in = units.steps_to_s(p)
    s = A.entrainment_scores(u, train, t_in)
    assert s.period_s == pytest.approx(t_in)
    assert s.plv > 0.99 and len(s.plv_per_limb) == 4
    assert (s.nm.n, s.nm.m) == (1, 1) and s.nm.index > 0.99
    assert s.sync > 0
    off = A.entrainment_scores(u, train, 2.3 * t_in)
    assert off.sync < s.sync
    with pytest.raises(ValueError, match="match u"):
        A.entrainment_scores(u, train[:-1], t_in)


def test_the_gait_kept_is_the_share_of_the_free_swing_capped_at_one():
    free = A.leg_swing(oscillator(2400, 40, PHYSICAL["trot"]))
    half = A.leg_swing(0.5 * oscillator(2400, 40, PHYSICAL["trot"]))
    assert A.gait_kept(free, free) == pytest.approx(1.0)
    assert A.gait_kept(2 * free, free) == 1.0  # a filter that enlarges the gait is not rewarded beyond keeping it
    assert 0.3 < A.gait_kept(half, free) < 0.7
    assert A.gait_kept(0.0, free) == 0.0
    assert A.gait_kept(free, 0.0) == 0.0  # no free gait: nothing to keep


# --- since when the gait is locked to the beats (A.beat_lock) -------------------------


def _beats(period=0.5, n=40, start=0.2):
    return start + period * np.arange(n)


def test_steps_at_one_phase_of_every_beat_are_locked_one_to_one_from_the_first_step():
    on = _beats()
    ev = on[:-1] + 0.1  # every step 0.1 s after its beat
    lock = A.beat_lock(ev, on)
    assert lock.locked and lock.nm == "1:1"
    assert lock.since_s == pytest.approx(ev[0])
    assert lock.beats_after(on[0]) == pytest.approx(0.2)
    assert lock.tempo_from_s == on[0] and lock.after_beats == pytest.approx(0.2)  # one tempo: from its first beat


def test_two_steps_a_beat_are_a_two_to_one_lock_and_skipped_beats_do_not_break_it():
    on = _beats()
    ev = np.sort(np.concatenate([on[:-1] + 0.05, on[:-1] + 0.3]))
    heard = np.delete(on, np.arange(0, on.size, 4))  # every 4th beat silent, as the paper's stimulus
    lock = A.beat_lock(ev, heard)
    assert lock.nm == "2:1" and lock.since_s <= heard[0] + 0.5


def test_a_gait_a_little_off_the_beat_is_not_locked_though_every_short_window_looks_steady():
    on = _beats(0.5, 60)
    ev = 0.3 + 0.515 * np.arange(57)  # 3 % slow: a deaf robot near the tempo
    lock = A.beat_lock(ev, on)
    assert not lock.locked or lock.since_s > ev[-1] - 10 * 0.5  # never for long: 10 beats at most


def test_the_lock_begins_where_the_steps_took_up_the_beat_and_counts_the_beats_out_of_step():
    on = _beats(0.5, 40)
    free = 0.25 + 0.37 * np.arange(12)  # the robot's own rhythm first ...
    locked = on[10:-1] + 0.1  # ... then a step 0.1 s after every beat from beat 10
    lock = A.beat_lock(np.concatenate([free[free < locked[0] - 0.2], locked]), on)
    assert lock.nm == "1:1"
    assert locked[0] - 1e-9 <= lock.since_s <= locked[1] + 1e-9
    assert 9 <= lock.beats_after(on[0]) <= 11


def test_a_tempo_step_is_counted_in_the_new_beats_and_the_slow_half_keeps_its_own_beats():
    slow = 0.2 + 0.8 * np.arange(12)  # 75 bpm: its beats are not skipped beats of the 150 bpm after it
    fast = slow[-1] + 0.4 * np.arange(1, 30)
    on = np.concatenate([slow, fast])
    ev = np.concatenate([slow[:-1] + 0.1, slow[:-1] + 0.5, fast[3:-1] + 0.1])
    lock = A.beat_lock(np.sort(ev), on)
    assert lock.nm == "1:1"
    assert lock.beats_after(fast[0]) == pytest.approx(3.25, abs=0.5)
    # "Locked after K beats" counts the new tempo's beats, not the whole run's.
    assert slow[-1] <= lock.tempo_from_s <= fast[1] and lock.after_beats <= 5


def test_no_beats_no_lock():
    lock = A.beat_lock([0.1, 0.5, 0.9], [])
    assert not lock.locked and lock.beats_after(0.0) is None and lock.nm == ""
