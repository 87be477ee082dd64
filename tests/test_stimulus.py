"""Tests for corob.model.stimulus: impulse trains and the low-pass of docs/model.md §3.3.

Each function is compared with a slow, independent implementation written here from the
spec (a Python loop over list positions, an explicit sum over impulses).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from corob import units
from corob.measures import analysis
from corob.model.cpg import CPG
from corob.model.genome import FilterGenome
from corob.model.stimulus import impulse_train, lowpass, onsets_to_train, stimulus_period_steps

N11 = [3, 9, 4, 1, 7, 7, 4, 4, 10, 10, 3, 10, 1, 1, 8, 2, 1, 10, 2, 10, 10, 9, 5, 7, 9, 8, 9, 9, 6, 8, 9, 1]
N11_FILTER = [7, 2, 6, 4, 7, 9, 8, 3, 8, 5, 5, 4, 10, 2, 5, 6, 1, 3, 8, 5, 10, 3, 10, 6, 5, 5, 10, 7, 1, 9, 6,
              6, 10, 5, 4, 10, 9, 9, 5, 6, 7, 4, 10, 6, 9, 4, 8, 6, 9, 6, 9, 8, 3, 4, 1, 5, 6, 5, 10, 4, 8, 1]


def reference_train(period, n, skip_every=4, sdev=0.0, seed=None):
    """docs/model.md §3.3 step by step: schedule, jitter (one vector draw), delete out of range, set, skip."""
    scheduled = list(range(0, n, period))
    noise = np.random.default_rng(seed).normal(0.0, sdev * period, len(scheduled))
    moved = [k + int(round(float(e))) for k, e in zip(scheduled, noise)]  # Python round: half to even
    kept = [k for k in moved if 0 <= k < n]
    train = [0.0] * n
    for k in kept:
        train[k] = 1.0
    if skip_every:
        for pos in range(0, len(kept), skip_every):
            train[kept[pos]] = 0.0
    return np.array(train)


def reference_lowpass(train, rate):
    """I_f[n] = sum over impulses n_k <= n of 100 f exp(-f (n - n_k)), f = 0.16 rate, written out."""
    f = 0.16 * rate
    onsets = [k for k, x in enumerate(train) if x]
    out = np.zeros(len(train))
    for n in range(len(train)):
        out[n] = sum(100.0 * f * train[k] * math.exp(-f * (n - k)) for k in onsets if k <= n)
    return out


# --- impulse trains -------------------------------------------------------------------


def test_p26_train_without_jitter():
    t = impulse_train(26, 4800)
    assert t.shape == (4800,)
    ones = np.flatnonzero(t)
    # Impulses at 0, 26, 52, ...; list positions 0, 4, 8, ... removed: 0, 104, 208, ...
    assert ones[:6].tolist() == [26, 52, 78, 130, 156, 182]
    assert t[0] == 0 and t[104] == 0 and t[208] == 0
    scheduled = np.arange(0, 4800, 26)
    np.testing.assert_array_equal(ones, np.delete(scheduled, np.arange(0, scheduled.size, 4)))
    assert set(np.unique(t)) == {0.0, 1.0}
    np.testing.assert_array_equal(t, reference_train(26, 4800))


@pytest.mark.parametrize("period, n", [(26, 4800), (7, 100), (51, 3600), (1, 10), (500, 400), (33, 33), (33, 34)])
def test_unjittered_trains_equal_the_reference(period, n):
    np.testing.assert_array_equal(impulse_train(period, n), reference_train(period, n))


@pytest.mark.parametrize("seed", [3, 0, 111])
@pytest.mark.parametrize("period, sdev", [(26, 0.02), (40, 0.1), (30, 0.3)])
def test_jittered_trains_equal_the_reference(seed, period, sdev):
    got = impulse_train(period, 4800, jitter=sdev, seed=seed)
    np.testing.assert_array_equal(got, reference_train(period, 4800, sdev=sdev, seed=seed))


def test_jitter_moves_impulses():
    moved = impulse_train(30, 4800, jitter=0.1, seed=3)
    assert not np.array_equal(impulse_train(30, 4800), moved)
    assert np.array_equal(impulse_train(30, 4800, jitter=0.0, seed=3), impulse_train(30, 4800))
    again = impulse_train(30, 4800, jitter=0.1, seed=3)
    np.testing.assert_array_equal(moved, again)  # seeded: repeatable


def test_a_first_impulse_jittered_below_zero_is_dropped_and_shifts_the_skips():
    # Find a seed whose first draw moves impulse 0 below zero (docs/model.md §3.3's shifted skip pattern).
    period, sdev = 20, 0.2
    for seed in range(1000):
        if round(np.random.default_rng(seed).normal(0.0, sdev * period, 1)[0]) < 0:
            break
    else:  # pragma: no cover
        pytest.fail("no seed found")
    got = impulse_train(period, 400, jitter=sdev, seed=seed)
    np.testing.assert_array_equal(got, reference_train(period, 400, sdev=sdev, seed=seed))
    # The skipped impulses are now scheduled indices 1, 5, 9, ...: the one near 20 is gone.
    assert got[max(0, 20 - 8):20 + 9].sum() == 0


@pytest.mark.parametrize("skip", [None, 0])
def test_no_skipping_keeps_every_impulse(skip):
    t = impulse_train(26, 4800, skip_every=skip)
    np.testing.assert_array_equal(np.flatnonzero(t), np.arange(0, 4800, 26))
    np.testing.assert_array_equal(t, reference_train(26, 4800, skip_every=skip))


@pytest.mark.parametrize("skip", [1, 2, 3, 5])
def test_other_skip_counts(skip):
    np.testing.assert_array_equal(impulse_train(26, 1000, skip_every=skip),
                                  reference_train(26, 1000, skip_every=skip))
    if skip == 1:
        assert impulse_train(26, 1000, skip_every=1).sum() == 0


def test_empty_train():
    assert impulse_train(26, 0).shape == (0,)


def test_numpy_integers_are_accepted():
    np.testing.assert_array_equal(impulse_train(np.int64(26), np.int32(500)), impulse_train(26, 500))


@pytest.mark.parametrize("kwargs, word", [
    (dict(period_steps=0, n_steps=100), "period_steps"),
    (dict(period_steps=-3, n_steps=100), "period_steps"),
    (dict(period_steps=2.5, n_steps=100), "period_steps"),
    (dict(period_steps=True, n_steps=100), "period_steps"),
    (dict(period_steps=26, n_steps=-1), "n_steps"),
    (dict(period_steps=26, n_steps=10.0), "n_steps"),
    (dict(period_steps=26, n_steps=100, jitter=-0.1), "jitter"),
    (dict(period_steps=26, n_steps=100, jitter=float("nan")), "jitter"),
    (dict(period_steps=26, n_steps=100, jitter=float("inf")), "jitter"),
    (dict(period_steps=26, n_steps=100, skip_every=-1), "skip_every"),
    (dict(period_steps=26, n_steps=100, skip_every=2.5), "skip_every"),
])
def test_bad_train_arguments_are_refused(kwargs, word):
    with pytest.raises(ValueError, match=word):
        impulse_train(**kwargs)


@pytest.mark.parametrize("jitter", [None, "0.1"])
def test_non_numeric_jitter_is_a_value_error(jitter):
    # Style habit 6: check inputs at the entry point, ValueError quoting the value.
    with pytest.raises(ValueError, match="jitter"):
        impulse_train(26, 100, jitter=jitter)


def test_stimulus_period_steps():
    # docs/model.md §3.3: P = round(ratio * 19.2 * T0_s / 0.16); N1-1's T0 = 32 steps.
    t0 = 5.12 / 19.2
    assert stimulus_period_steps(1.0, t0) == 32
    assert stimulus_period_steps(0.618, t0) == round(0.618 * 32)
    assert stimulus_period_steps(1.618, t0) == round(1.618 * 32)
    with pytest.raises(ValueError):
        stimulus_period_steps(0.0, t0)
    with pytest.raises(ValueError):
        stimulus_period_steps(1.0, -1.0)


# --- onsets ----------------------------------------------------------------------------

S = units.STEP_S


def test_onsets_land_in_the_step_they_fall_in():
    t = onsets_to_train([0.0, 0.5 * S, 2.5 * S, 10.9 * S, 99.99 * S], 100)
    np.testing.assert_array_equal(np.flatnonzero(t), [0, 2, 10, 99])
    assert set(np.unique(t)) <= {0.0, 1.0}


def test_onsets_outside_the_span_are_dropped():
    t = onsets_to_train([-1e-9, -S, 100 * S + 1e-9, 1e3, 5.5 * S], 100)
    np.testing.assert_array_equal(np.flatnonzero(t), [5])


def test_onset_just_before_a_boundary_stays_in_the_earlier_step():
    t = onsets_to_train([7 * S - 1e-7, 7 * S + 1e-7], 20)
    np.testing.assert_array_equal(np.flatnonzero(t), [6, 7])


def test_onsets_with_a_start_time():
    t = onsets_to_train([1.0 + 3.5 * S, 0.5], 10, start_s=1.0)
    np.testing.assert_array_equal(np.flatnonzero(t), [3])


def test_two_onsets_in_one_step_make_one_impulse():
    t = onsets_to_train([3.1 * S, 3.6 * S], 10)
    np.testing.assert_array_equal(t, np.eye(10)[3])


def test_onsets_at_step_starts_land_in_that_step():
    # The boundary case: an onset at exactly the start time k * STEP_S of step k (the time
    # analysis.onset_times gives to sample k) belongs to step k, not k - 1.
    n = 4800
    k = np.arange(n)
    t = onsets_to_train(k * S, n)
    np.testing.assert_array_equal(np.flatnonzero(t == 0), [])


def test_onset_times_round_trip():
    train = impulse_train(26, 4800, jitter=0.02, seed=3)
    back = onsets_to_train(analysis.onset_times(train), train.size)
    np.testing.assert_array_equal(np.flatnonzero(back), np.flatnonzero(train))


def test_bad_onsets_are_refused():
    with pytest.raises(ValueError):
        onsets_to_train([0.1, float("nan")], 100)
    with pytest.raises(ValueError):
        onsets_to_train([0.1], -1)


# --- the low-pass ------------------------------------------------------------------------


@pytest.mark.parametrize("rate", [0.1, 0.325, 0.55])
def test_lowpass_equals_the_explicit_sum(rate):
    train = impulse_train(26, 600, jitter=0.05, seed=1)
    np.testing.assert_allclose(lowpass(train, rate), reference_lowpass(train, rate), rtol=1e-12, atol=1e-12)


def test_lowpass_jumps_and_decays():
    rate = 0.1
    f = 0.16 * rate
    train = np.zeros(400)
    train[10] = 1.0
    y = lowpass(train, rate)
    np.testing.assert_array_equal(y[:10], 0.0)  # causal: nothing before the impulse
    assert y[10] == pytest.approx(16 * rate, rel=1e-14)  # jumps to 100 f = 16 Gamma at the impulse
    np.testing.assert_allclose(y[11:] / y[10:-1], math.exp(-f), rtol=1e-12)  # decays by e^-f a step
    long = np.zeros(20000)
    long[0] = 1.0
    area = lowpass(long, rate).sum()
    assert area == pytest.approx(100 * f / (1 - math.exp(-f)), rel=1e-10)  # the geometric sum
    assert area == pytest.approx(100, rel=0.01)  # "area about 100"


def test_lowpass_is_linear_in_the_train():
    rng = np.random.default_rng(0)
    a, b = (rng.random(300) < 0.05).astype(float), (rng.random(300) < 0.05).astype(float)
    np.testing.assert_allclose(lowpass(a + 2 * b, 0.3), lowpass(a, 0.3) + 2 * lowpass(b, 0.3), atol=1e-12)


@pytest.mark.parametrize("rate", [0.0, -0.1, float("nan")])
def test_lowpass_refuses_a_bad_rate(rate):
    with pytest.raises(ValueError, match="rate"):
        lowpass(np.zeros(10), rate)


def test_lowpass_refuses_a_2d_train():
    with pytest.raises(ValueError, match="1-D"):
        lowpass(np.zeros((10, 2)), 0.1)


@pytest.mark.parametrize("filter_alleles", [N11_FILTER, [10] * 62])
def test_cpg_internal_lowpass_equals_lowpass(filter_alleles):
    # CPGState.lowpass after k steps is I_f of step k - 1 (docs/model.md §3.3), whatever the filter.
    net = CPG(N11, filter_alleles)
    rate = FilterGenome.from_alleles(filter_alleles).params.rate
    train = impulse_train(26, 400, jitter=0.02, seed=3)
    expect = lowpass(train, rate)
    state = net.initial_state(111)
    for k in range(1, 401):
        state = net.advance(state, 1, 0.5, stimulus=train[k - 1:k])
        assert state.lowpass == pytest.approx(expect[k - 1], rel=1e-12, abs=1e-12), f"step {k}"
    for k in (1, 27, 53, 250, 400):
        s = net.advance(net.initial_state(111), k, 0.5, stimulus=train)
        assert s.lowpass == pytest.approx(expect[k - 1], rel=1e-12, abs=1e-12), f"after {k} steps"
