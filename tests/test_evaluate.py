"""The embodied evaluation (corob.sim.evaluate): schedule, loop, stage measures, fitness, filter scores."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from corob import units
from corob.measures import analysis
from corob.measures.disembodied import cpg_properties
from corob.paper import data as paperdata
from corob.sim.body import Body, get_morphology
from corob.sim.evaluate import (
    UNSTABLE_FITNESS,
    Rollout,
    StageMeasure,
    constant_schedule,
    cpg_schedule,
    evaluate_cpg,
    evaluate_cpg_once,
    evaluate_filter,
    fitness_terms,
    rollout,
    stage_measures,
)

CHAMPS = {c.name: c for c in paperdata.champions()}
N54 = CHAMPS["N5-4"].genome
S34 = CHAMPS["S3-4"].genome
# S3-4's filter of the paper's Fig 6 (docs/model.md §8.7).
S34_FILTER = [2, 5, 10, 5, 9, 8, 3, 9, 1, 6, 6, 1, 1, 2, 1, 6, 8, 8, 7, 8, 5, 5, 8, 3, 1, 7, 9, 9, 8, 9, 9, 8, 6, 7, 9,
              5, 3, 7, 10, 3, 2, 7, 10, 1, 6, 9, 6, 6, 8, 6, 9, 9, 9, 8, 5, 6, 4, 5, 5, 5, 6, 1]


@pytest.fixture(scope="module")
def normal():
    return Body("normal")


@pytest.fixture(scope="module")
def short():
    return Body("short")


# --------------------------------------------------------------------------------------
# Schedules and fitness terms (pure)


def test_cpg_schedule_sweeps_drive_and_ramps_theta_c_as_the_reference():
    s = cpg_schedule(0.05)
    assert s.frames == 300 and s.burn_in_i_dc == 1.0
    np.testing.assert_allclose(s.i_dc[[0, 50, 99, 100, 199, 200, 250]], [1.0, 0.75, 0.505, 0.5, 0.5, 0.5, 0.75])
    np.testing.assert_allclose(s.theta_c[[0, 99, 100, 110, 120, 150, 299]], [-0.05, -0.05, -0.05, 0.0, 0.05, 0.05, 0.05])


def test_fitness_terms_follow_the_coded_formulas():
    stages = [StageMeasure(-1.5, 0.5, 1.0, 0.1), StageMeasure(2.0, 1.0, 0.9, 0.2), StageMeasure(3.0, -2.0, 1.1, 0.3)]
    f1, f2, f3, f4 = fitness_terms(stages)
    assert f1 == pytest.approx(1.5 - 0.2 * 0.25)
    assert f2 == pytest.approx(5 * 2 - 4 - 0.2 * 1)
    assert f3 == pytest.approx(3 - 0.2 * 4)
    assert f4 == pytest.approx(6.25 * 1.0 / 1.2)
    with pytest.raises(ValueError, match="3 stages"):
        fitness_terms(stages[:2])


def test_stage_measures_project_displacement_on_the_stage_start_heading():
    # Heading 90 degrees (facing +y): moving +y is forward, moving -x is sideways.
    frames = 4
    r = Rollout(position=np.array([[0, 0, .25], [0, 1, .25], [0, 2, .25], [-1, 2, .25], [-1, 2, .25]], float),
                heading_rad=np.full(5, math.pi / 2), height_m=np.full(frames, 0.25), tilt=np.full(frames, 0.1),
                u=np.zeros((48, 4, 3)), filter_out=None, targets_rad=np.zeros((4, 3, 4)),
                joints_rad=np.zeros((4, 3, 4)), contacts=np.zeros((4, 4), bool), frames=frames, height_norm_m=0.25)
    (s,) = stage_measures(r, stage_frames=4)
    assert s.y_m == pytest.approx(2.0)
    assert abs(s.x_m) == pytest.approx(1.0)
    assert s.height == pytest.approx(1.0) and s.tilt == pytest.approx(0.1)


# --------------------------------------------------------------------------------------
# The loop on the real body


def test_the_same_seed_gives_bit_identical_fitness(normal):
    a = evaluate_cpg_once(N54, normal, 111)
    b = evaluate_cpg_once(N54, Body("normal"), 111)
    assert a.fitness == b.fitness
    assert a.stages == b.stages


def test_a_paper_champion_walks_upright_at_its_disembodied_period(normal):
    e = evaluate_cpg_once(N54, normal, 111)
    assert e.unstable is None
    assert all(s.height > 0.75 for s in e.stages)
    assert e.fitness[3] > 5.0  # upright and level
    assert e.stages[2].y_m > 1.0  # it walks forward at I_DC 0.5 -> 1
    disembodied = cpg_properties([N54])[0]
    assert abs(e.period_s - disembodied.period_s) <= units.STEP_S + 1e-12


def test_median_over_repeats_uses_consecutive_seeds(normal):
    res = evaluate_cpg(N54, normal, seed=200, repeats=3)
    assert [e.seed for e in res.evaluations] == [200, 201, 202]
    for k in range(4):
        assert res.fitness[k] == pytest.approx(np.median([e.fitness[k] for e in res.evaluations]))


def test_rollout_records_neurons_and_targets(normal):
    r = rollout(N54, normal, constant_schedule(0.5, 0.0, 20), seed=1, detail=True)
    assert r.frames == 20 and r.u.shape == (240, 4, 3) and r.position.shape == (21, 3)
    assert r.targets_rad.shape == (20, 3, 4) and r.contacts.shape == (20, 4)
    bp = N54.body
    # The first frame's amplitude ramp is 0, so the leg and knee targets are the zero angles.
    np.testing.assert_allclose(r.targets_rad[0, 1], units.action_to_rad(bp.leg_zero))
    np.testing.assert_allclose(r.targets_rad[0, 2], units.action_to_rad(bp.knee_zero))
    assert r.contacts.any()


def test_four_times_finer_physics_gives_the_same_gait():
    """The evidence for the 5 ms step: gait measures of paper champions barely move at 1.25 ms."""
    for name in ("N5-4", "S3-4"):
        c = CHAMPS[name]
        coarse = evaluate_cpg_once(c.genome, Body(c.body), 111)
        fine = evaluate_cpg_once(c.genome, Body(c.body, timestep_s=0.00125), 111)
        assert coarse.unstable is None and fine.unstable is None
        assert abs(coarse.period_s - fine.period_s) <= units.STEP_S + 1e-12
        assert coarse.gait == fine.gait
        assert abs(coarse.corrmax - fine.corrmax) < 0.1
        for a, b in zip(coarse.stages, fine.stages):
            assert abs(a.height - b.height) < 0.05
            assert abs(a.tilt - b.tilt) < 0.05
        assert abs(coarse.fitness[3] - fine.fitness[3]) < 0.3


def test_an_exploding_simulation_ends_with_the_worst_fitness_and_a_reason():
    wild = dataclasses.replace(get_morphology("normal"), kp_nm_per_rad=5e5, kv_nms_per_rad=0.0,
                               torque_limit_nm=1e6, armature_kgm2=0.0, timestep_s=0.02)
    e = evaluate_cpg_once(N54, Body(wild), 111, interp_chunks=1)
    assert e.unstable is not None and len(e.unstable) > 5
    assert e.fitness == UNSTABLE_FITNESS


def test_bad_inputs_are_refused(normal):
    with pytest.raises(ValueError, match="needs a filter"):
        rollout(N54, normal, constant_schedule(0.5, 0, 10), seed=1, stimulus=np.zeros(120))
    with pytest.raises(ValueError, match="interp_chunks"):
        rollout(N54, normal, constant_schedule(0.5, 0, 10), seed=1, interp_chunks=3)
    with pytest.raises(ValueError, match="at least 120 steps"):
        rollout(N54, normal, constant_schedule(0.5, 0, 10), seed=1, filter=S34_FILTER, stimulus=np.zeros(50))


# --------------------------------------------------------------------------------------
# The filter evaluation


def test_filter_evaluation_scores_h_t_out_and_q_per_ratio(short):
    t0 = CHAMPS["S3-4"].base_period_s + units.STEP_S  # corob's true-lag convention
    res = evaluate_filter(S34, S34_FILTER, short, t0_s=t0, ratios=(0.618, 1.618), frames=200)
    assert res.ratios == (0.618, 1.618) and len(res.runs) == 2
    assert res.sigma0 == pytest.approx(0.0, abs=1e-9)  # docs/model.md §5: the best filters have sigma_0 = 0
    for h, t, q in zip(res.height, res.t_out_s, res.q):
        assert h > 0.75
        assert t > 0
        assert 0 <= q <= 1
    # Delivered periods are whole CPG steps of ratio * T0.
    assert [r.period_steps for r in res.runs] == [round(0.618 * t0 / units.STEP_S), round(1.618 * t0 / units.STEP_S)]
    assert res.hq == tuple(h * q for h, q in zip(res.height, res.q))


def test_filter_evaluation_needs_a_natural_period(short):
    with pytest.raises(ValueError, match="t0_s"):
        evaluate_filter(S34, S34_FILTER, short, t0_s=0.0)


# --------------------------------------------------------------------------------------
# The command line


def test_cli_evaluate_prints_fitness_stages_and_gait(capsys):
    from corob.cli import main

    rc = main(["evaluate", "--genome", str(N54), "--body", "normal", "--repeats", "1", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["F"]) == 4 and len(out["stages"]) == 3
    assert set(out["stages"][0]) == {"y_m", "x_m", "height", "tilt"}
    assert out["gait"] in analysis.GAITS and out["period_s"] > 0


def test_cli_evaluate_with_a_filter_reports_how_much_gait_it_keeps(capsys):
    from corob import presets
    from corob.cli import main

    p = presets.load("N1-1")  # its paper filter silences the CPG under the beats
    rc = main(["evaluate", "--genome", str(p.cpg), "--filter", str(p.filter), "--repeats", "1",
               "--ratios", "0.786", "--json"])
    assert rc == 0
    fo = json.loads(capsys.readouterr().out)["filter"]
    assert fo["free_swing"] > 1 and fo["swing_ratio"][0] < 0.25 and fo["Q"][0] > 0.9
    main(["evaluate", "--genome", str(p.cpg), "--filter", str(p.filter), "--repeats", "1", "--ratios", "0.786"])
    assert "swing  0.06 of the free gait" in capsys.readouterr().out


def test_cli_evaluate_takes_a_preset_with_its_body_and_filter(capsys):
    from corob.cli import main

    assert main(["evaluate", "--preset", "S3-4", "--repeats", "1", "--ratios", "0.8", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["body"] == "short" and out["filter"]["swing_ratio"][0] > 0.5
    assert main(["evaluate", "--preset", "S3-4", "--genome", str(N54)]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["evaluate", "--preset", "nope"]) == 2
    assert "unknown preset 'nope'; available:" in capsys.readouterr().err


def test_cli_evaluate_rejects_a_bad_genome_in_one_line(capsys):
    from corob.cli import main

    assert main(["evaluate", "--genome", "1,2,3"]) == 2
    err = capsys.readouterr().err
    assert "32 alleles" in err and len(err.strip().splitlines()) == 1


def test_cli_render_writes_a_video_and_a_contact_sheet(tmp_path):
    import os
    import subprocess
    import sys

    iio = pytest.importorskip("imageio.v3")
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    for name in ("gait.mp4", "gait.png"):
        out = tmp_path / name
        p = subprocess.run([sys.executable, "-m", "corob.cli", "render", "--genome", str(N54), "--duration", "0.5",
                            "--width", "160", "--height", "120", "--out", str(out)], env=env, capture_output=True,
                           text=True, timeout=300)
        if p.returncode != 0 and "renderer" in p.stderr:
            pytest.skip(f"no offscreen GL here: {p.stderr.strip()}")
        assert p.returncode == 0, p.stderr
        assert out.exists() and out.stat().st_size > 1000
    sheet = iio.imread(tmp_path / "gait.png")
    assert sheet.shape[0] == 2 * (120 + 48) and sheet.shape[1] == 4 * 160  # each tile: the view and its strip


def test_the_leg_swing_tells_entrainment_from_silencing(short, normal):
    """S3-4's filter entrains its gait at 0.8 T0; N1-1's best paper filter silences it (a perfect Q of a ripple)."""
    from corob import presets
    from corob.sim.evaluate import natural_gait

    for name, body, entrains in (("S3-4", short, True), ("N1-1", normal, False)):
        p = presets.load(name)
        _, free = natural_gait(p.cpg, body)
        fr = evaluate_filter(p.cpg, p.filter, body, t0_s=p.t0_s, ratios=(0.8,), frames=200)
        ratio = fr.swing[0] / free
        assert (ratio > 0.5) if entrains else (ratio < 0.25), (name, ratio)
