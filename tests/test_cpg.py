"""Tests for corob.model.cpg: the compiled CPG + filter kernel against the plain NumPy step.

The slow reference is ``corob.model.reference.run`` (docs/model.md §1.2, 3, written term by term); the
seeded initial states are drawn again here by hand (docs/model.md §1.4, 11.3).  Networks are the
paper's worked examples (docs/model.md §8.7) with their best filters, and random genomes.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from corob.model import reference, stimulus
from corob.model.cpg import CPG, CPGState, Stepper, run_batch
from corob.model.genome import CPGGenome, FilterGenome, GenomeError

# docs/model.md §8.7: (CPG genome, best filter genome, recorded T0 in steps).
EXAMPLES = {
    "N1-1": ([3, 9, 4, 1, 7, 7, 4, 4, 10, 10, 3, 10, 1, 1, 8, 2, 1, 10, 2, 10, 10, 9, 5, 7, 9, 8, 9, 9, 6, 8, 9, 1],
             [7, 2, 6, 4, 7, 9, 8, 3, 8, 5, 5, 4, 10, 2, 5, 6, 1, 3, 8, 5, 10, 3, 10, 6, 5, 5, 10, 7, 1, 9, 6, 6, 10,
              5, 4, 10, 9, 9, 5, 6, 7, 4, 10, 6, 9, 4, 8, 6, 9, 6, 9, 8, 3, 4, 1, 5, 6, 5, 10, 4, 8, 1], 32),
    "N5-4": ([2, 7, 5, 2, 3, 3, 4, 4, 10, 10, 3, 3, 10, 8, 10, 10, 10, 10, 1, 4, 10, 8, 3, 7, 7, 10, 4, 7, 4, 8, 9, 2],
             [9, 5, 1, 4, 2, 3, 1, 10, 10, 4, 4, 9, 9, 8, 6, 4, 8, 3, 1, 3, 4, 5, 10, 10, 8, 1, 6, 3, 5, 2, 3, 4, 7,
              10, 9, 7, 7, 10, 4, 8, 7, 4, 1, 6, 10, 8, 6, 9, 2, 10, 5, 4, 3, 6, 5, 5, 1, 2, 6, 4, 9, 1], 26),
    "S3-4": ([1, 10, 1, 2, 8, 5, 5, 3, 10, 10, 5, 9, 8, 8, 9, 6, 4, 9, 1, 2, 8, 8, 5, 9, 10, 7, 2, 10, 2, 1, 1, 2],
             [2, 5, 10, 5, 9, 8, 3, 9, 1, 6, 6, 1, 1, 2, 1, 6, 8, 8, 7, 8, 5, 5, 8, 3, 1, 7, 9, 9, 8, 9, 9, 8, 6, 7, 9,
              5, 3, 7, 10, 3, 2, 7, 10, 1, 6, 9, 6, 6, 8, 6, 9, 9, 9, 8, 5, 6, 4, 5, 5, 5, 6, 1], 51),
}
NAMES = list(EXAMPLES)
STEPS = 2000
# Kernel vs NumPy reference: the kernel's exp is a polynomial (about 1 ulp) and it fuses
# multiply-adds, so the two agree to round-off, which these stable networks do not amplify.
REF_ATOL = 1e-12


def example(name, with_filter=True) -> CPG:
    cpg, filt, _ = EXAMPLES[name]
    return CPG(cpg, filt if with_filter else None)


def reference_run(net: CPG, state: CPGState, steps, i_dc, stimulus=None, feedback=None):
    filt = None if net.filter is None else net.filter.params
    return reference.run(net.params, state.u, state.v, steps, i_dc, feedback=feedback, filt=filt,
                         fu=state.filter_u, fv=state.filter_v, stimulus=stimulus, lowpass=state.lowpass)


@pytest.fixture(scope="module")
def inputs():
    """Per-step inputs shared by the tests: I_DC ramp, impulse train, random feedback."""
    rng = np.random.default_rng(2024)
    return {
        "i_dc": np.linspace(0.3, 1.0, STEPS),
        "stimulus": stimulus.impulse_train(27, STEPS, jitter=0.02, seed=5),
        "feedback": rng.normal(0.0, 0.3, (STEPS, 4, 2)),
    }


# --- construction and seeded states (docs/model.md §1.4, 11.3) --------------------------------


def test_cpg_accepts_genomes_or_alleles():
    cpg, filt, _ = EXAMPLES["N1-1"]
    a = CPG(cpg)
    b = CPG(CPGGenome.from_alleles(cpg), FilterGenome.from_alleles(filt))
    assert a.filter is None
    assert a.genome == b.genome and b.filter == FilterGenome.from_alleles(filt)
    assert a.params is a.genome.cpg
    c = CPG(cpg, filter=filt)
    assert c.filter == b.filter


def test_cpg_refuses_bad_genomes():
    cpg, filt, _ = EXAMPLES["N1-1"]
    with pytest.raises(GenomeError):
        CPG(cpg[:31])
    with pytest.raises(GenomeError):
        CPG(cpg, filt[:61])
    with pytest.raises(GenomeError):
        CPG(cpg, cpg)  # a CPG genome is not a filter genome


@pytest.mark.parametrize("seed", [0, 1, 111, 2**40])
def test_initial_state_draws_as_the_reference(seed):
    rng = np.random.default_rng(seed)
    expect = np.zeros((4, 3))
    for limb in range(4):  # for limbs 0..3 in turn, u = -rng.random(3)
        expect[limb] = -rng.random(3)
    s = example("N1-1", with_filter=False).initial_state(seed)
    np.testing.assert_array_equal(s.u, expect)
    np.testing.assert_array_equal(s.v, np.zeros((4, 3)))
    assert s.filter_u is None and s.filter_v is None
    assert np.all((s.u <= 0) & (s.u > -1))


@pytest.mark.parametrize("seed", [0, 111])
def test_filter_state_is_drawn_from_seed_plus_one(seed):
    rng = np.random.default_rng(seed + 1)
    expect = np.array([-rng.random() for _ in range(6)])  # one value per neuron in turn
    s = example("N1-1").initial_state(seed)
    np.testing.assert_array_equal(s.filter_u, expect)
    np.testing.assert_array_equal(s.filter_v, np.zeros(6))
    assert s.lowpass == 0.0
    # The CPG part is drawn as without a filter.
    np.testing.assert_array_equal(s.u, example("N1-1", with_filter=False).initial_state(seed).u)


@pytest.mark.parametrize("filter_seed", [0, 7])
def test_explicit_filter_seed(filter_seed):
    rng = np.random.default_rng(filter_seed)
    expect = np.array([-rng.random() for _ in range(6)])
    s = example("N1-1").initial_state(111, filter_seed=filter_seed)
    np.testing.assert_array_equal(s.filter_u, expect)
    np.testing.assert_array_equal(s.u, example("N1-1").initial_state(111).u)


def test_filter_needs_a_seed():
    with pytest.raises(ValueError, match="seed"):
        example("N1-1").initial_state(None)
    s = example("N1-1").initial_state(None, filter_seed=3)  # random CPG state, seeded filter
    assert s.u.shape == (4, 3)


def test_state_arrays_are_read_only_copies():
    u = -np.ones((4, 3))
    s = CPGState(u=u, v=np.zeros((4, 3)))
    u[0, 0] = 5.0
    assert s.u[0, 0] == -1.0
    with pytest.raises(ValueError):
        s.u[0, 0] = 1.0


# --- record and advance ---------------------------------------------------------------


def test_record_shape_and_indexing():
    net = example("N1-1", with_filter=False)
    s = net.initial_state(3)
    final, u = net.record(s, 50, 0.5)
    assert u.shape == (50, 4, 3)
    np.testing.assert_array_equal(u[-1], final.u)
    np.testing.assert_array_equal(net.advance(s, 50, 0.5).u, final.u)
    one = net.advance(s, 1, 0.5)
    _, u1 = net.record(s, 1, 0.5)
    np.testing.assert_array_equal(u1[0], one.u)
    np.testing.assert_array_equal(u[0], one.u)  # u[k] is after k + 1 steps
    np.testing.assert_array_equal(u[9], net.advance(s, 10, 0.5).u)
    assert not np.array_equal(u[0], s.u)


def test_zero_steps_leave_the_state():
    net = example("N1-1")
    s = net.initial_state(3)
    final, u = net.record(s, 0, 0.5)
    assert u.shape == (0, 4, 3)
    np.testing.assert_array_equal(final.u, s.u)
    np.testing.assert_array_equal(final.filter_u, s.filter_u)


def test_record_all_filter_output_shape():
    net = example("N5-4")
    final, u, out = net.record_all(net.initial_state(1), 100, 0.5)
    assert out.shape == (100, 4)
    _, _, out0 = example("N5-4", with_filter=False).record_all(net.initial_state(1), 100, 0.5)
    np.testing.assert_array_equal(out0, 0.0)


def test_inputs_do_not_change_the_given_state():
    net = example("N1-1")
    s = net.initial_state(3)
    u, fu = s.u.copy(), s.filter_u.copy()
    net.advance(s, 100, 0.5, stimulus=np.ones(100))
    np.testing.assert_array_equal(s.u, u)
    np.testing.assert_array_equal(s.filter_u, fu)


# --- the kernel equals the NumPy reference (style habit 8) ----------------------------


CASES = {
    "plain": dict(),
    "i_dc per step": dict(i_dc=True),
    "feedback": dict(feedback=True),
    "everything": dict(i_dc=True, feedback=True),
}


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("case", list(CASES))
def test_cpg_alone_equals_reference(inputs, name, case):
    opts = CASES[case]
    net = example(name, with_filter=False)
    s = net.initial_state(111)
    i_dc = inputs["i_dc"] if opts.get("i_dc") else 0.5
    fb = inputs["feedback"] if opts.get("feedback") else None
    final, u = net.record(s, STEPS, i_dc, feedback=fb)
    ru, rv, rtrace, *_ = reference_run(net, s, STEPS, i_dc, feedback=fb)
    np.testing.assert_allclose(u, rtrace, rtol=0, atol=REF_ATOL)
    np.testing.assert_allclose(final.v, rv, rtol=0, atol=REF_ATOL)
    assert np.ptp(u[-500:, 0, 0]) > 0.1  # really oscillating, not a trivially equal rest


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("with_stimulus", [False, True])
@pytest.mark.parametrize("case", list(CASES))
def test_cpg_with_filter_equals_reference(inputs, name, with_stimulus, case):
    opts = CASES[case]
    net = example(name)
    s = net.initial_state(111)
    i_dc = inputs["i_dc"] if opts.get("i_dc") else 0.5
    fb = inputs["feedback"] if opts.get("feedback") else None
    stim = inputs["stimulus"] if with_stimulus else None
    final, u, out = net.record_all(s, STEPS, i_dc, stimulus=stim, feedback=fb)
    ru, rv, rtrace, rout, rfu, rfv, rlp = reference_run(net, s, STEPS, i_dc, stimulus=stim, feedback=fb)
    np.testing.assert_allclose(u, rtrace, rtol=0, atol=REF_ATOL)
    np.testing.assert_allclose(final.v, rv, rtol=0, atol=REF_ATOL)
    np.testing.assert_allclose(out, rout, rtol=0, atol=REF_ATOL)
    np.testing.assert_allclose(final.filter_u, rfu, rtol=0, atol=REF_ATOL)
    np.testing.assert_allclose(final.filter_v, rfv, rtol=0, atol=REF_ATOL)
    assert final.lowpass == pytest.approx(rlp, rel=1e-13, abs=1e-15)
    if with_stimulus:
        assert rlp > 0 and final.lowpass > 0  # impulses went through the low-pass


def test_stimulus_changes_the_rhythm(inputs):
    # A check that the filter cases above are not vacuous: the stimulus does reach the CPG.
    net = example("N1-1")
    s = net.initial_state(111)
    _, u_free = net.record(s, STEPS, 0.5)
    _, u_stim = net.record(s, STEPS, 0.5, stimulus=inputs["stimulus"])
    assert np.abs(u_free - u_stim).max() > 1e-3


# --- consecutive calls continue exactly -----------------------------------------------


@pytest.mark.parametrize("with_filter", [False, True])
def test_two_calls_continue_one(inputs, with_filter):
    net = example("S3-4", with_filter)
    s = net.initial_state(111)
    stim = inputs["stimulus"][:1000] if with_filter else None
    fb = inputs["feedback"][:1000]
    idc = inputs["i_dc"][:1000]
    whole = net.advance(s, 1000, idc, stimulus=stim, feedback=fb)
    half = net.advance(s, 500, idc[:500], stimulus=None if stim is None else stim[:500], feedback=fb[:500])
    both = net.advance(half, 500, idc[500:], stimulus=None if stim is None else stim[500:], feedback=fb[500:])
    np.testing.assert_array_equal(both.u, whole.u)
    np.testing.assert_array_equal(both.v, whole.v)
    if with_filter:
        np.testing.assert_array_equal(both.filter_u, whole.filter_u)
        np.testing.assert_array_equal(both.filter_v, whole.filter_v)
        assert both.lowpass == whole.lowpass
        assert half.lowpass > 0  # the low-pass state really is carried across the split


def test_split_records_concatenate(inputs):
    net = example("N5-4")
    s = net.initial_state(5)
    stim = inputs["stimulus"]
    f_all, u_all, o_all = net.record_all(s, 1000, 0.5, stimulus=stim)
    f_a, u_a, o_a = net.record_all(s, 300, 0.5, stimulus=stim[:300])
    f_b, u_b, o_b = net.record_all(f_a, 700, 0.5, stimulus=stim[300:1000])
    np.testing.assert_array_equal(np.concatenate([u_a, u_b]), u_all)
    np.testing.assert_array_equal(np.concatenate([o_a, o_b]), o_all)
    assert f_b.lowpass == f_all.lowpass


def test_longer_inputs_are_cut_to_steps(inputs):
    net = example("N1-1")
    s = net.initial_state(2)
    a = net.advance(s, 300, inputs["i_dc"], stimulus=inputs["stimulus"], feedback=inputs["feedback"])
    b = net.advance(s, 300, inputs["i_dc"][:300], stimulus=inputs["stimulus"][:300],
                    feedback=inputs["feedback"][:300])
    np.testing.assert_array_equal(a.u, b.u)


# --- refusals --------------------------------------------------------------------------


def test_stimulus_without_filter_is_refused():
    net = example("N1-1", with_filter=False)
    with pytest.raises(ValueError, match="filter"):
        net.advance(net.initial_state(1), 10, 0.5, stimulus=np.ones(10))
    with pytest.raises(ValueError, match="filter"):
        net.record(net.initial_state(1), 10, 0.5, stimulus=np.ones(10))


@pytest.mark.parametrize("method", ["advance", "record"])
def test_short_inputs_are_refused(method):
    net = example("N1-1")
    s = net.initial_state(1)
    call = getattr(net, method)
    with pytest.raises(ValueError, match="stimulus"):
        call(s, 10, 0.5, stimulus=np.ones(9))
    with pytest.raises(ValueError, match="feedback"):
        call(s, 10, 0.5, feedback=np.zeros((9, 4, 2)))
    with pytest.raises(ValueError, match="i_dc"):
        call(s, 10, np.full(9, 0.5))
    with pytest.raises(ValueError, match="feedback"):
        call(s, 10, 0.5, feedback=np.zeros((10, 4, 3)))
    with pytest.raises(ValueError):
        call(s, 10, np.zeros((10, 2)))


@pytest.mark.parametrize("steps", [-1, 2.5, True, "10", None, np.float64(3.0)])
def test_bad_steps_are_refused(steps):
    net = example("N1-1", with_filter=False)
    with pytest.raises(ValueError, match="steps"):
        net.advance(net.initial_state(1), steps, 0.5)
    with pytest.raises(ValueError, match="steps"):
        net.record(net.initial_state(1), steps, 0.5)


def test_numpy_integer_steps_are_accepted():
    net = example("N1-1", with_filter=False)
    s = net.initial_state(1)
    np.testing.assert_array_equal(net.advance(s, np.int64(20), 0.5).u, net.advance(s, 20, 0.5).u)


def test_filter_cpg_needs_a_filter_state():
    net = example("N1-1")
    plain = example("N1-1", with_filter=False).initial_state(1)
    with pytest.raises(ValueError, match="filter"):
        net.advance(plain, 10, 0.5)


# --- NaN is not hidden (style habit 7) --------------------------------------------------


def test_nan_in_the_state_shows_up():
    net = example("N1-1", with_filter=False)
    s = net.initial_state(1)
    u = s.u.copy()
    u[0, 0] = np.nan
    final, trace = net.record(CPGState(u=u, v=s.v), 20, 0.5)
    assert np.isnan(trace[0, 0, 0])
    assert np.isnan(final.u).all()  # spread through the coupling to every neuron
    assert np.isnan(final.v).any()


def test_nan_in_the_filter_reaches_the_cpg():
    net = example("N1-1")
    s = net.initial_state(1)
    fu = s.filter_u.copy()
    fu[2] = np.nan
    final = net.advance(CPGState(s.u, s.v, fu, s.filter_v), 20, 0.5)
    assert np.isnan(final.filter_u).all()
    assert np.isnan(final.u).any()


def test_nan_drive_shows_up():
    net = example("N5-4", with_filter=False)
    idc = np.full(30, 0.5)
    idc[10] = np.nan
    _, u = net.record(net.initial_state(1), 30, idc)
    assert np.isfinite(u[:10]).all()
    assert np.isnan(u[10:]).any() and np.isnan(u[-1]).all()


# --- the population kernel equals one network at a time ---------------------------------

B = 40
BATCH_STEPS = 100  # short: batch and single paths round differently, and random networks can amplify it


@pytest.fixture(scope="module")
def population():
    rng = np.random.default_rng(int(os.environ.get("COROB_TEST_SEED", "7")))
    return {
        "genomes": [rng.integers(1, 11, 32) for _ in range(B)],
        "filters": [rng.integers(1, 11, 62) for _ in range(B)],
        "u": np.stack([-rng.random((4, 3)) for _ in range(B)]),
        "v": rng.random((B, 4, 3)) * 0.5,
        "filter_u": -rng.random((B, 6)),
        "filter_v": rng.random((B, 6)) * 0.5,
        "lowpass": rng.random(B),
        "i_dc": rng.uniform(0.2, 1.0, (B, BATCH_STEPS)),
        "stimulus": np.stack([stimulus.impulse_train(int(p), BATCH_STEPS, skip_every=None)
                              for p in rng.integers(7, 40, B)]),
        "feedback": rng.normal(0.0, 0.1, (B, BATCH_STEPS, 4, 2)),
    }


def _single(pop, b, with_filter, i_dc, stim, fb):
    net = CPG(pop["genomes"][b], pop["filters"][b] if with_filter else None)
    if with_filter:
        s = CPGState(pop["u"][b], pop["v"][b], pop["filter_u"][b], pop["filter_v"][b], float(pop["lowpass"][b]))
    else:
        s = CPGState(pop["u"][b], pop["v"][b])
    return net.record_all(s, BATCH_STEPS, i_dc, stimulus=stim, feedback=fb)


@pytest.mark.parametrize("per_network", [False, True])
def test_batch_equals_single_without_filter(population, per_network):
    pop = population
    i_dc = pop["i_dc"] if per_network else 0.7
    fb = pop["feedback"] if per_network else None
    r = run_batch(pop["genomes"], pop["u"], pop["v"], BATCH_STEPS, i_dc, feedback=fb, record=True)
    assert r.trace.shape == (B, BATCH_STEPS, 4, 3) and r.u.shape == (B, 4, 3)
    assert r.filter_u is None and r.filter_out is None and r.lowpass is None
    for b in range(B):
        final, u, _ = _single(pop, b, False, i_dc[b] if per_network else i_dc, None,
                              None if fb is None else fb[b])
        np.testing.assert_allclose(r.trace[b], u, rtol=1e-12, atol=1e-12, err_msg=f"network {b}")
        np.testing.assert_allclose(r.u[b], final.u, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(r.v[b], final.v, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("per_network", [False, True])
def test_batch_equals_single_with_filters(population, per_network):
    pop = population
    i_dc = pop["i_dc"] if per_network else pop["i_dc"][0]  # (B, steps) or one shared (steps,)
    stim = pop["stimulus"] if per_network else pop["stimulus"][0]
    fb = pop["feedback"] if per_network else None
    r = run_batch(pop["genomes"], pop["u"], pop["v"], BATCH_STEPS, i_dc, stimulus=stim, feedback=fb,
                  filter_params=pop["filters"], filter_u=pop["filter_u"], filter_v=pop["filter_v"],
                  lowpass=pop["lowpass"], record=True)
    assert r.filter_out.shape == (B, BATCH_STEPS, 4)
    for b in range(B):
        final, u, out = _single(pop, b, True, i_dc[b] if per_network else i_dc,
                                stim[b] if per_network else stim, None if fb is None else fb[b])
        tol = dict(rtol=1e-12, atol=1e-12, err_msg=f"network {b}")
        np.testing.assert_allclose(r.trace[b], u, **tol)
        np.testing.assert_allclose(r.filter_out[b], out, **tol)
        np.testing.assert_allclose(r.u[b], final.u, **tol)
        np.testing.assert_allclose(r.v[b], final.v, **tol)
        np.testing.assert_allclose(r.filter_u[b], final.filter_u, **tol)
        np.testing.assert_allclose(r.filter_v[b], final.filter_v, **tol)
        assert r.lowpass[b] == pytest.approx(final.lowpass, rel=1e-12, abs=1e-12)


def test_batch_without_record_gives_the_same_final_state(population):
    pop = population
    a = run_batch(pop["genomes"], pop["u"], pop["v"], BATCH_STEPS, 0.5)
    b = run_batch(pop["genomes"], pop["u"], pop["v"], BATCH_STEPS, 0.5, record=True)
    assert a.trace is None
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(b.trace[:, -1], b.u)


def test_batch_accepts_packed_parameters(population):
    from corob.model.cpg import pack_cpg
    from corob.model.filter import pack_filter
    pop = population
    cp = np.stack([pack_cpg(CPGGenome.from_alleles(g).cpg) for g in pop["genomes"]])
    fp = np.stack([pack_filter(FilterGenome.from_alleles(f).params) for f in pop["filters"]])
    kw = dict(stimulus=pop["stimulus"][0], filter_u=pop["filter_u"], filter_v=pop["filter_v"])
    a = run_batch(cp, pop["u"], pop["v"], 50, 0.5, filter_params=fp, **kw)
    b = run_batch(pop["genomes"], pop["u"], pop["v"], 50, 0.5, filter_params=pop["filters"], **kw)
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.filter_u, b.filter_u)


def test_batch_of_paper_networks_equals_single_over_a_long_run(inputs):
    # The worked examples with their filters, a stimulus, 2000 steps: stable networks keep
    # the batch and single paths together to round-off.
    names = NAMES * 3
    nets = [example(n) for n in names]
    states = [net.initial_state(100 + k) for k, net in enumerate(nets)]
    r = run_batch([n.genome for n in nets], np.stack([s.u for s in states]), np.stack([s.v for s in states]),
                  STEPS, 0.5, stimulus=inputs["stimulus"], filter_params=[n.filter for n in nets],
                  filter_u=np.stack([s.filter_u for s in states]), filter_v=np.stack([s.filter_v for s in states]),
                  record=True)
    for k, (net, s) in enumerate(zip(nets, states)):
        _, u = net.record(s, STEPS, 0.5, stimulus=inputs["stimulus"])
        np.testing.assert_allclose(r.trace[k], u, rtol=0, atol=1e-10, err_msg=names[k])


def test_networks_in_a_batch_do_not_interact(population):
    pop = population
    u = pop["u"].copy()
    u[3, 1, 2] = np.nan
    r = run_batch(pop["genomes"], u, pop["v"], 50, 0.5, record=True)
    clean = run_batch(pop["genomes"], pop["u"], pop["v"], 50, 0.5, record=True)
    assert np.isnan(r.u[3]).all()
    others = np.arange(B) != 3
    np.testing.assert_array_equal(r.trace[others], clean.trace[others])


def test_batch_refusals(population):
    pop = population
    g, u, v = pop["genomes"], pop["u"], pop["v"]
    with pytest.raises(ValueError, match="filter"):
        run_batch(g, u, v, 10, 0.5, stimulus=np.ones(10))
    with pytest.raises(ValueError, match="u must have shape"):
        run_batch(g, u[:-1], v, 10, 0.5)
    with pytest.raises(ValueError, match="i_dc"):
        run_batch(g, u, v, 10, np.ones((B, 9)))
    with pytest.raises(ValueError, match="stimulus"):
        run_batch(g, u, v, 10, 0.5, stimulus=np.ones((B, 9)), filter_params=pop["filters"])
    with pytest.raises(ValueError, match="feedback"):
        run_batch(g, u, v, 10, 0.5, feedback=np.zeros((B, 9, 4, 2)))
    with pytest.raises(ValueError, match="filter"):
        run_batch(g, u, v, 10, 0.5, filter_params=pop["filters"][:-1])
    with pytest.raises(ValueError, match="steps"):
        run_batch(g, u, v, -1, 0.5)
    with pytest.raises(GenomeError):
        run_batch([x[:31] for x in g], u, v, 10, 0.5)


# --- the Stepper: in place, and uncoupled (the embodied burn-in, docs/model.md §11.1 item 5) -------------


def test_stepper_in_place_equals_advance(inputs):
    net = example("N5-4")
    s = net.initial_state(9)
    st = net.stepper(s)
    assert isinstance(st, Stepper) and st.size == 1
    stim = inputs["stimulus"]
    for k in range(0, 600, 12):  # 12 steps a decision, as the body loop calls it
        st.step(12, 0.5, stim[k:k + 12, None])
    got = CPG.state_of(st)
    want = net.advance(s, 600, 0.5, stimulus=stim[:600])
    np.testing.assert_array_equal(got.u, want.u)
    np.testing.assert_array_equal(got.filter_u, want.filter_u)
    assert got.lowpass == want.lowpass


def test_uncoupled_filter_does_not_affect_the_cpg(inputs):
    net = example("N1-1")
    s = net.initial_state(111)
    st = net.stepper(s)
    st.step(STEPS, 0.5, inputs["stimulus"][:, None], coupled=False)
    got = CPG.state_of(st)
    plain = example("N1-1", with_filter=False).advance(CPGState(s.u, s.v), STEPS, 0.5)
    np.testing.assert_array_equal(got.u, plain.u)
    np.testing.assert_array_equal(got.v, plain.v)
    # The filter still runs, exactly as when coupled (it is fed forward only) and as the reference.
    coupled = net.advance(s, STEPS, 0.5, stimulus=inputs["stimulus"])
    np.testing.assert_array_equal(got.filter_u, coupled.filter_u)
    np.testing.assert_array_equal(got.filter_v, coupled.filter_v)
    assert got.lowpass == coupled.lowpass
    *_, rfu, rfv, rlp = reference_run(net, s, STEPS, 0.5, stimulus=inputs["stimulus"])
    np.testing.assert_allclose(got.filter_u, rfu, rtol=0, atol=REF_ATOL)
    # ...and coupling it does change the CPG, so the comparison above is not vacuous.
    assert np.abs(coupled.u - plain.u).max() > 1e-6


def test_uncoupled_then_coupled_continues(inputs):
    # The embodied schedule: burn-in with the filter uncoupled, then coupled, in one stepper.
    net = example("S3-4")
    s = net.initial_state(4)
    st = net.stepper(s)
    st.step(1000, 0.5, coupled=False)
    burned = CPG.state_of(st)
    st.step(500, 0.5, inputs["stimulus"][:500, None])
    after = CPG.state_of(st)
    want_cpg = example("S3-4", with_filter=False).advance(CPGState(s.u, s.v), 1000, 0.5)
    np.testing.assert_array_equal(burned.u, want_cpg.u)
    want = net.advance(burned, 500, 0.5, stimulus=inputs["stimulus"][:500])
    np.testing.assert_array_equal(after.u, want.u)
    np.testing.assert_array_equal(after.filter_u, want.filter_u)


def test_diverging_networks_diverge_as_in_the_reference():
    # Random genomes include unstable ones (docs/model.md §11.1 item 2: nothing clips them); the kernel must
    # show the same blow-up as the NumPy step, not hide it.
    rng = np.random.default_rng(0)
    genomes = [rng.integers(1, 11, 32) for _ in range(40)]
    states = [CPG(g).initial_state(k) for k, g in enumerate(genomes)]
    r = run_batch(genomes, np.stack([s.u for s in states]), np.stack([s.v for s in states]), STEPS, 0.5)
    big = ~np.isfinite(r.u).all(axis=(1, 2)) | (np.abs(r.u).max(axis=(1, 2)) > 1e6)
    assert 1 <= big.sum() < 40
    with np.errstate(over="ignore", invalid="ignore"):
        for b in np.flatnonzero(big)[:3]:
            ru, *_ = reference_run(CPG(genomes[b]), states[b], STEPS, 0.5)
            assert not np.isfinite(ru).all() or np.abs(ru).max() > 1e6
        b = int(np.flatnonzero(~big)[0])
        ru, *_ = reference_run(CPG(genomes[b]), states[b], STEPS, 0.5)
        assert np.abs(ru).max() < 1e6
