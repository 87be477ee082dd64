"""Reproducible anywhere (docs/model.md §13): what decides the bits of a figure, and what must not.

The kernels fuse multiply-adds only where they say so, so numba's target CPU cannot change a
number; the analysis avoids NumPy's and OpenBLAS's CPU-dispatched paths; every recorded figure
says where it was measured.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from corob import fingerprint, presets

#: A short CPG run, a filtered one, their analysis and a few embodied decisions: one hash each.
PROBE = r"""
import hashlib, json, numpy as np
from corob import presets
from corob.measures import analysis
from corob.model.cpg import CPG
from corob.sim.body import Body
from corob.sim.evaluate import constant_schedule, rollout

def h(a):
    return hashlib.sha256(np.ascontiguousarray(np.asarray(a, dtype=float)).tobytes()).hexdigest()[:16]

p = presets.load("N1-1")
cpg = CPG(p.cpg.alleles, p.filter.alleles)
st = cpg.initial_state(seed=111)
stim = np.zeros(1200); stim[::40] = 1.0
st, u = cpg.record(st, 1200, i_dc=0.5, stimulus=stim)
r = rollout(p.cpg, Body(p.body), constant_schedule(0.5, 0.0, 30), seed=111, filter=p.filter,
            stimulus=stim)
out = {"cpg": h(u), "wavelet": h(analysis.wavelet_sync(u, 0.4)), "corr": h(analysis.limb_correlation(u)[0]),
       "period": analysis.period_steps(u), "rollout": h(r.u), "position": h(r.position)}
print(json.dumps(out))
"""


def _probe(env: dict, tmp_path) -> dict:
    full = {**os.environ, **env, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    p = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=full, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def here(tmp_path_factory):
    return _probe({}, tmp_path_factory.mktemp("host"))


@pytest.mark.slow
def test_the_kernels_give_the_same_bits_on_every_numba_target(here, tmp_path):
    """numba for the oldest x86-64 (no FMA, no AVX) computes the same CPG, filter and robot as for this CPU."""
    assert _probe({"NUMBA_CPU_NAME": "generic"}, tmp_path) == here


@pytest.mark.slow
def test_the_analysis_gives_the_same_bits_without_avx512_and_with_another_blas_kernel(here, tmp_path):
    """NumPy without its AVX-512 code paths and OpenBLAS with its Haswell kernels (an AVX2 CPU's choices)."""
    env = {"NPY_DISABLE_CPU_FEATURES": "AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL X86_V4",
           "OPENBLAS_CORETYPE": "Haswell"}
    full = {**os.environ, **env}
    probe = subprocess.run([sys.executable, "-c", "import numpy"], capture_output=True, text=True, env=full)
    if probe.returncode != 0:  # a NumPy built without those features refuses to disable them: nothing to show
        pytest.skip(f"this NumPy cannot disable AVX-512: {probe.stderr.strip()[-200:]}")
    assert _probe(env, tmp_path) == here


def test_a_fingerprint_names_the_versions_the_cpu_and_the_numba_target():
    fp = fingerprint.current()
    assert set(fp["versions"]) >= {"python", "corob", "mujoco", "numba", "llvmlite", "numpy", "scipy"}
    assert fp["versions"]["numpy"] == np.__version__
    assert fp["machine"] and fp["cpu"] and fp["numba_target"] and fp["libc"]
    assert set(fp["flags"]) <= {"fma", "avx2", "avx512f"}
    json.dumps(fp)  # recorded in JSON files as it is


def test_the_bits_key_leaves_out_what_does_not_change_a_number():
    fp = fingerprint.current()
    other = json.loads(json.dumps(fp))
    other["cpu"], other["numba_target"] = "another CPU", "generic"
    other["flags"] = [f for f in fp["flags"] if f != "avx512f"]
    other["versions"]["corob"] = "9.9"
    assert fingerprint.same_bits(fp, other) == ({"fma", "avx2"} <= set(fp["flags"]))
    newer = json.loads(json.dumps(fp))
    newer["versions"]["mujoco"] = "0.0.1"
    assert not fingerprint.same_bits(fp, newer)
    assert "mujoco" in " ".join(fingerprint.differences(fp, newer))
    assert not fingerprint.same_bits(None, fp) and fingerprint.differences(None, fp) == ["no fingerprint recorded"]


def test_every_recorded_figure_says_where_it_was_measured():
    for name in presets.available():
        p = presets.load(name)
        assert p.provenance.get("measured_on", {}).get("versions", {}).get("mujoco"), name
        if p.tempo:
            assert p.tempo.get("measured_on", {}).get("cpu"), name


def test_the_lock_pins_what_decides_the_bits_and_the_readme_commands_install_it():
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    lock = (root / "constraints.txt").read_text()
    pins = dict(line.split("==", 1) for line in lock.splitlines() if "==" in line and not line.startswith("#"))
    for lib in ("mujoco", "numba", "llvmlite", "numpy", "scipy"):
        assert lib in pins, lib
    dev = (root / "dev").read_text()
    assert '-c "$LOCK"' in dev and "LOCK=constraints.txt" in dev
    # This environment is the locked one, or the figures' exactness is not what is tested.
    from importlib import metadata

    mismatched = {k: (pins[k], metadata.version(k)) for k in ("mujoco", "numba", "numpy", "scipy")
                  if metadata.version(k) != pins[k]}
    if mismatched:
        pytest.skip(f"not the locked versions (the drift test compares across machines): {mismatched}")
