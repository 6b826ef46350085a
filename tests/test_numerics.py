"""The numerics fingerprint (ppocma.utils.numerics) and the per-machine fixtures it selects (tests/machine_fixtures.py)."""

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

import machine_fixtures as M
from ppocma.utils.numerics import cpu_model, fingerprint


@pytest.mark.slow  # three fresh processes, each importing torch
def test_the_fingerprint_is_the_same_in_another_process_and_with_other_thread_counts():
    """Neither torch's thread count nor the BLAS threads (OMP_NUM_THREADS, OPENBLAS_NUM_THREADS, which
    follow the cores when unset) change it: it names the machine's kernels, not the process's settings."""
    here = fingerprint()
    assert len(here) == 12 and int(here, 16) >= 0 and cpu_model()
    code = "import torch; torch.set_num_threads(2); from ppocma.utils.numerics import fingerprint; print(fingerprint())"
    base = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    for extra in ({}, {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},
                  {"OMP_NUM_THREADS": "2", "OPENBLAS_NUM_THREADS": "2"}):
        other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                               env={**base, **extra}).stdout.strip()
        assert other == here, extra
    threads = torch.get_num_threads()
    fingerprint.cache_clear()
    assert fingerprint() == here and torch.get_num_threads() == threads  # the probe gives the thread count back


def test_the_probe_leaves_the_global_random_state_alone():
    """machine() runs the probe when a run starts; it must not move torch's or NumPy's global RNG,
    or a run would draw other initial weights the first time in a process (it did, once)."""
    fingerprint.cache_clear()
    torch.manual_seed(7)
    np.random.seed(7)
    fingerprint()
    after = torch.rand(3), np.random.rand(3)
    torch.manual_seed(7)
    np.random.seed(7)
    assert torch.equal(after[0], torch.rand(3)) and np.array_equal(after[1], np.random.rand(3))


def _fixture(path, value):
    np.savez(path, x=np.array([value]))


def _differences(new):
    return lambda p: [] if np.load(p)["x"][0] == new else [f"x: {np.load(p)['x'][0]} != {new}"]


def test_a_fixture_of_another_machine_or_of_this_one_matches(tmp_path):
    base = tmp_path / "rec.npz"
    _fixture(base, 1.0)                                  # an unrecorded machine's
    _fixture(tmp_path / f"rec.{fingerprint()}.npz", 2.0)  # this machine's
    _fixture(tmp_path / "rec.notahexprint.npz", 3.0)     # not a sibling: ignored
    assert [fp for fp, _ in M.variants(base)] == [None, fingerprint()]
    assert M.check_any(base, _differences(1.0), "x") == base
    assert M.check_any(base, _differences(2.0), "x").name == f"rec.{fingerprint()}.npz"


def test_a_change_is_a_failure_where_this_machine_has_a_fixture(tmp_path):
    base = tmp_path / "rec.npz"
    _fixture(base, 1.0)
    _fixture(tmp_path / f"rec.{fingerprint()}.npz", 2.0)
    with pytest.raises(pytest.fail.Exception, match=r"differs from rec\.[0-9a-f]{12}\.npz.*x: 2\.0 != 5\.0"):
        M.check_any(base, _differences(5.0), "x")


def test_a_machine_without_a_fixture_skips_and_says_how_to_write_one(tmp_path):
    base = tmp_path / "rec.npz"
    _fixture(base, 1.0)
    _fixture(tmp_path / "rec.0123456789ab.npz", 2.0)
    with pytest.raises(pytest.skip.Exception, match=r"none of \['rec\.0123456789ab\.npz', 'rec\.npz'\].*make_it"):
        M.check_any(base, _differences(5.0), "make_it")
    with pytest.raises(AssertionError, match="no fixture"):
        M.check_any(tmp_path / "missing.npz", _differences(1.0), "x")
