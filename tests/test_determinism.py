"""Runs repeat bit for bit: the same command and seed give the same arrays (issue #25).

The cause found: ProxSuite's vectorised (AVX2 / AVX-512) build rounds the same QP differently
from one solve to the next (its loops are peeled by the alignment of its own buffers), so
:mod:`wbc.solvers` loads the portable build (``wbc.solvers.load_proxqp``).
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

import robots
from harness.batch import ONE_THREAD
from walking import WalkingController
from walking.gaits import walking_config
from wbc.solvers import proxsuite_build

from example_runs import script_path


def test_wbc_loads_the_portable_proxsuite_build():
    # the tests import wbc before anything imports proxsuite (as the examples do)
    assert proxsuite_build() == "proxsuite_pywrap"


def test_the_same_qp_solved_by_fresh_controllers_is_identical():
    # with the AVX2 build this gave 2 different answers in 8 (the last bits of tau)
    robot = robots.load("cassie")
    taus = []
    for _ in range(6):
        junk = [np.empty(n) for n in range(1, 40, 7)]  # move the heap between the solves
        wbc = WalkingController(robot, walking_config("cassie")).wbc
        wbc.reset_references(robot.q_stand)
        wbc.cache.update(robot.q_stand, np.zeros(robot.model.nv))
        res = wbc.qp.solve(wbc.cache)
        assert res.solved
        taus.append(res.tau.copy())
        del junk
    for tau in taus[1:]:
        assert np.array_equal(tau, taus[0]), np.max(np.abs(tau - taus[0]))


@pytest.mark.slow
def test_a_walk_repeats_bit_for_bit_whatever_the_hash_seed(tmp_path):
    # --seed 1: the launch perturbation and sensor noise drawn from the seed are part of the run;
    # the second run also has one BLAS thread, as a batch worker does (harness.batch.ONE_THREAD)
    outs = []
    for hash_seed, threads in (("1", {}), ("2", ONE_THREAD)):
        out = tmp_path / f"hash{hash_seed}"
        env = {**os.environ, "PYTHONHASHSEED": hash_seed, **threads}
        res = subprocess.run([sys.executable, script_path("walk"), "--duration", "2.0", "--seed", "1",
                              "--no-plot", "--out", str(out)], capture_output=True, text=True, timeout=600, env=env)
        assert res.returncode == 0, res.stderr[-2000:]
        outs.append(out / "timeseries.npz")
    a, b = (dict(np.load(p)) for p in outs)
    assert list(a) == list(b)
    assert "wall" not in " ".join(a)  # no wall-clock column
    for k in a:
        assert np.array_equal(a[k], b[k]), (k, np.max(np.abs(a[k].astype(float) - b[k].astype(float))))
    assert outs[0].read_bytes() == outs[1].read_bytes()
