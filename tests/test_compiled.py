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


@pytest.mark.skipif(not compiled.INSTALLED, reason="numba is not installed: only the numpy path exists")
def test_both_paths_solve_the_same_gaussian_blocks():
    """solve_block's fused kernel against its numpy steps, and both against a direct solve: scales ten orders
    apart (amplitudes and baseline), rows with a zero, a non-finite or an indefinite block, a row passed as bad."""
    from bayes_ves.inference.marginal import solve_block

    rng = np.random.default_rng(5)
    W, m = 40, 4
    X = rng.normal(size=(W, 30, m)) * np.array([1e-6, 1e-5, 1e-4, 1e5])
    A = np.einsum("wna,wnb->wab", X, X)
    bvec = np.einsum("wna,wn->wa", X, rng.normal(size=(W, 30)))
    s = np.einsum("wa,wa->w", bvec, np.linalg.solve(A, bvec[:, :, None])[:, :, 0]) + rng.uniform(1, 2, W)
    A[3, 1, 1] = 0.0                                   # a zero diagonal
    A[5, 0, 2] = np.nan                                # a non-finite entry
    A[7] = -A[7]                                       # not positive definite
    good = np.ones(W, dtype=bool)
    good[9] = False
    fast = solve_block(A, bvec, s, good)
    with compiled.disabled():
        slow = solve_block(A, bvec, s, good)
    bad = [3, 5, 7, 9]
    np.testing.assert_array_equal(fast[4], np.isin(np.arange(W), bad, invert=True))
    np.testing.assert_array_equal(slow[4], fast[4])
    for a, b in zip(fast[:4], slow[:4], strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=0)
    ok = fast[4]
    mean, root, quad, logdet_a = (a[ok] for a in fast[:4])
    np.testing.assert_allclose(mean, np.linalg.solve(A[ok], bvec[ok][:, :, None])[:, :, 0], rtol=1e-8)
    np.testing.assert_allclose(root @ np.swapaxes(root, 1, 2), np.linalg.inv(A[ok]), rtol=1e-8, atol=0)
    np.testing.assert_allclose(logdet_a, np.linalg.slogdet(A[ok])[1], rtol=1e-12)
    np.testing.assert_allclose(quad, s[ok] - np.einsum("wa,wa->w", bvec[ok], mean), rtol=1e-8)
    assert np.all(fast[1][~ok] == 0) and np.all(fast[0][~ok] == 0)
    np.testing.assert_array_equal(fast[2][~ok], s[~ok])
