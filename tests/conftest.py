"""Shared fixtures (helpers in ``support.py``).

* ``afm_data``: the folder of real AFM files, or a skip saying where it was looked for;
* ``clean_fit``: one converged white-noise fit of a clean simulated curve, made once per session
  for the tests that only read a result (files, plots, summaries, displays).
"""

from __future__ import annotations

import pytest

import bayes_ves as bv

from support import AFM_DATA, quiet_fit


@pytest.fixture(scope="session")
def afm_data():
    if not AFM_DATA.is_dir():
        pytest.skip(f"the real AFM files are absent ({AFM_DATA}: the afmformats test data beside the repository, "
                    "or set BAYES_VES_AFM_DATA)")
    return AFM_DATA


@pytest.fixture(scope="session")
def clean_curve():
    return bv.simulate_curve(T0=0.76e-3, K_A=0.026, radius=11.4e-6, n_points=600, max_depth_m=5e-6,
                             noise_sd=20e-12, d0=80e-9, rng=2015)


@pytest.fixture(scope="session")
def clean_fit(clean_curve):
    return quiet_fit(clean_curve, seed=1)
