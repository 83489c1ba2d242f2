"""The compiled-kernel switch (bayes_ves.compiled): what it says, what it turns off, what it restores."""

import os
import subprocess
import sys

import numpy as np
import pytest

from bayes_ves import Cone, compiled
from bayes_ves.physics.forward import ForwardModel


def test_disabled_turns_the_kernels_off_and_restores_them_after_an_error():
    before = compiled.enabled()
    assert before == compiled.INSTALLED
    with pytest.raises(RuntimeError), compiled.disabled():
        assert not compiled.enabled()
        with compiled.disabled():                   # nested: still off, and off again after the inner block
            assert not compiled.enabled()
        assert not compiled.enabled()
        raise RuntimeError("inside")
    assert compiled.enabled() == before


def test_both_paths_give_the_same_forces():
    fm = ForwardModel(Cone(18))
    d = np.linspace(-0.3e-6, 5e-6, 400)
    args = (np.array([5e-4, 1e-3]), np.array([0.05, 0.2]), 10e-6)
    fast = fm.force(d, *args, shift=np.array([0.0, 1e-7]))
    with compiled.disabled():
        slow = fm.force(d, *args, shift=np.array([0.0, 1e-7]))
    np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=0)


def test_the_environment_variable_keeps_numba_out_of_the_process():
    code = ("import sys, bayes_ves as bv; from bayes_ves import compiled; "
            "print(compiled.INSTALLED, compiled.enabled(), 'numba' in sys.modules)")
    env = {**os.environ, "BAYES_VES_NO_NUMBA": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False", "False"], out.stdout + out.stderr


@pytest.mark.skipif(not compiled.INSTALLED, reason="numba is not installed (extra 'fast')")
def test_words_that_mean_no_leave_numba_on():
    """BAYES_VES_NO_NUMBA=false (or no, off, 0, empty) keeps the kernels on: before, any value but '' and '0'
    turned them off, so 'false' did the opposite of what it says."""
    code = "from bayes_ves import compiled; print(compiled.INSTALLED)"
    for value in ("false", "No", "off", "0", ""):
        env = {**os.environ, "BAYES_VES_NO_NUMBA": value}
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        assert out.stdout.split() == ["True"], (value, out.stdout + out.stderr)


@pytest.mark.skipif(not compiled.INSTALLED, reason="numba is not installed (extra 'fast')")
def test_a_kernel_asked_for_by_name_runs_inside_disabled():
    """disabled() changes the default path only: the GP's numba backend asked for by name still runs (it said
    'needs numba (pip install ...)' with numba installed), and equals celerite2."""
    pytest.importorskip("celerite2")
    from bayes_ves.noise.gp_algebra import GPNoise

    depth = np.linspace(-0.5e-6, 5e-6, 300)
    gp = GPNoise(depth, ripple=False)
    v = {"sigma": np.array([2e-11]), "gp_sigma": np.array([3e-11]), "gp_length": np.array([1e-6])}
    r = np.random.default_rng(3).standard_normal((1, depth.size)) * 3e-11
    with compiled.disabled():
        fused = gp.loglike(r, v, backend="numba")
    np.testing.assert_allclose(fused, gp.loglike(r, v, backend="celerite2"), rtol=1e-9)
