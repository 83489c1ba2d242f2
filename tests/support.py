"""Helpers the test files share (the fixtures built on them are in ``conftest.py``).

* :data:`AFM_DATA`: the real AFM files (MIT, from the afmformats test suite), ``../shared/data/afm``
  beside the repository or where ``BAYES_VES_AFM_DATA`` points; :data:`needs_afm_data` skips a test
  with the reason when they are absent.
* :data:`FAST_CLI`: command-line flags for quick fits (plumbing tests, not statistics).
* :func:`quiet_fit`: :func:`bayes_ves.fit` with the convergence warnings of deliberately short runs
  silenced.
* :func:`small_curve`: a quick simulated curve (150 points).
* :func:`run_cli`: the command line in this process: (exit status, stdout, stderr), argparse's exits
  turned into a status, and never a traceback.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest

import bayes_ves as bv
from bayes_ves.errors import ConvergenceWarning

__all__ = ["AFM_DATA", "FAST_CLI", "needs_afm_data", "quiet_fit", "run_cli", "small_curve"]

#: The real AFM files (honours BAYES_VES_AFM_DATA everywhere).
AFM_DATA = Path(os.environ.get("BAYES_VES_AFM_DATA", Path(__file__).resolve().parents[2] / "shared" / "data" / "afm"))
#: Skip a test that needs the real files, saying where they were looked for.
needs_afm_data = pytest.mark.skipif(not AFM_DATA.is_dir(), reason=f"the real AFM files are absent ({AFM_DATA}: the "
                                    "afmformats test data beside the repository, or set BAYES_VES_AFM_DATA)")
#: Quick fits from the command line: white noise, as the test curves are simulated - these tests are about the
#: command line's mechanics (batches, folders, signals, faults); the default noise model (the Gaussian process) is
#: run from the command line by test_cli's test_simulate_then_fit, the demo's tests and test_faults.
FAST_CLI = ["--max-steps", "300", "--no-plots", "--noise", "gaussian"]


def quiet_fit(curve, *, ignore: type[Warning] = ConvergenceWarning, **kw):
    """``bayes_ves.fit(curve, **kw)`` with warnings of class ``ignore`` silenced (short runs on purpose)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ignore)
        return bv.fit(curve, **kw)


def small_curve(rng=0, **kw):
    """A 150-point simulated curve (T0 0.5 mN/m, K_A 0.1 N/m, radius 10 µm, 2 µm deep)."""
    return bv.simulate_curve(**{"T0": 5e-4, "K_A": 0.1, "radius": 10e-6, "n_points": 150, "max_depth_m": 2e-6,
                                "rng": rng, **kw})


def run_cli(capsys, *args) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``bayes-ves ARGS`` run in this process."""
    from bayes_ves.cli import main

    try:
        code = main([str(a) for a in args])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err
