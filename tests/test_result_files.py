"""Result files: small, checksummed, and complete again when loaded (derived groups recomputed)."""

import warnings

import numpy as np
import pytest

import bayes_ves as bv
from bayes_ves.errors import ConvergenceWarning, ResultFileError
from bayes_ves.results import load_result


def _fit(n_points, noise="gaussian", **kw):
    curve = bv.simulate_curve(T0=5e-4, K_A=0.1, radius=10e-6, n_points=n_points, max_depth_m=3e-6, rng=5,
                              ar1_rho=0.5 if noise == "ar1" else 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return bv.fit(curve, noise=noise, seed=3, **kw)


@pytest.fixture(scope="module")
def big(tmp_path_factory):
    r = _fit(5000, max_steps=300)
    path = r.to_netcdf(tmp_path_factory.mktemp("big") / "big.nc")
    return r, path


def test_a_5000_point_result_is_under_1_mb(big):
    r, path = big
    # the posterior draws are stored (here about 1000); the pointwise terms and replicates are not
    assert r.samples("K_A").size >= 500
    assert path.stat().st_size <= 1_000_000, f"{path.stat().st_size / 1e6:.2f} MB"


@pytest.mark.parametrize("noise", ["gaussian", "ar1", "gp"])
def test_derived_groups_are_recomputed_exactly(noise, tmp_path):
    r = _fit(150, noise=noise, max_steps=200)
    ll0 = r.datatree["log_likelihood"]["force"].values
    pp0 = r.datatree["posterior_predictive"]["force"].values
    back = load_result(r.to_netcdf(tmp_path / "r.nc"))
    assert "log_likelihood" not in back._tree.children          # not read from the file ...
    ll1 = back.datatree["log_likelihood"]["force"].values        # ... recomputed on first use
    pp1 = back.datatree["posterior_predictive"]["force"].values
    np.testing.assert_allclose(ll1, ll0, rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(pp1, pp0, rtol=1e-5, atol=1e-15)
    np.testing.assert_array_equal(back.datatree["posterior_predictive"]["draw"].values,
                                  r.datatree["posterior_predictive"]["draw"].values)
    table = bv.compare({"a": back, "b": r})                     # LOO works on a loaded result
    assert abs(table.loc["a", "elpd"] - table.loc["b", "elpd"]) < 1e-2


def test_flipped_bytes_are_refused_with_the_files_name(big, tmp_path):
    _, path = big
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 4096] = bytes(b ^ 0xFF for b in data[mid:mid + 4096])
    bad = tmp_path / "flipped.nc"
    bad.write_bytes(bytes(data))
    with pytest.raises(ResultFileError, match=r"flipped\.nc"):
        load_result(bad)


def test_a_changed_record_fails_the_checksum(tmp_path):
    import xarray as xr

    r = _fit(120, max_steps=200)
    path = r.to_netcdf(tmp_path / "r.nc")
    dt = xr.open_datatree(path, engine="h5netcdf").load()
    dt.close()
    dt.attrs["summary"] = dt.attrs["summary"].replace("0.", "9.", 1)     # a tampered number
    dt.to_netcdf(tmp_path / "tampered.nc", engine="h5netcdf")
    with pytest.raises(ResultFileError, match=r"tampered.nc is damaged: its checksum"):
        load_result(tmp_path / "tampered.nc")
    assert load_result(path).summary.equals(r.summary)
