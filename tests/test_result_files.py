"""Result files: small, checksummed, and complete again when loaded (derived groups recomputed)."""

import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest

import bayes_ves as bv
from bayes_ves.errors import ConvergenceWarning, OutputError, ResultFileError
from bayes_ves.results.result import load_result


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
    path = r.to_netcdf(tmp_path / "r.nc")
    with h5py.File(path, "r") as f:                              # not in the file ...
        assert "log_likelihood" not in f and "posterior_predictive" not in f and "posterior" in f
    back = load_result(path)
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


# -- where a result is written: a folder is refused, failures are OutputError, the old file survives -------------

@pytest.fixture(scope="module")
def small():
    return _fit(120, max_steps=200)


def test_a_folder_as_the_path_is_refused_with_a_file_name_to_use(small, tmp_path):
    # before: IsADirectoryError from the final rename, naming neither the folder nor the fix
    with pytest.raises(OutputError) as exc:
        small.to_netcdf(tmp_path)
    msg = str(exc.value)
    assert f"{tmp_path} is a folder, not a file" in msg and f"{tmp_path / 'simulated.nc'}" in msg
    assert list(tmp_path.iterdir()) == []                        # nothing written, no temporary left


def test_a_file_in_the_way_of_the_folder_is_an_output_error(small, tmp_path):
    blocker = tmp_path / "results"
    blocker.write_text("not a folder")
    with pytest.raises(OutputError, match=r"writing .*results/r\.nc failed: a file is in the way of its folder"):
        small.to_netcdf(blocker / "r.nc")
    assert blocker.read_text() == "not a folder"


def test_an_unwritable_folder_is_an_output_error(small, tmp_path, monkeypatch):
    import errno
    import tempfile

    def refuse(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", str(tmp_path / ".r.nc.x.tmp"))

    monkeypatch.setattr(tempfile, "mkstemp", refuse)          # as for a folder without write permission
    with pytest.raises(OutputError, match=rf"writing {tmp_path / 'r.nc'} failed: Permission denied in {tmp_path}; "
                                          "no partial file is left: choose a folder you can write to"):
        small.to_netcdf(tmp_path / "r.nc")


def test_a_write_that_fails_midway_keeps_the_previous_result(small, tmp_path, monkeypatch):
    import errno
    from pathlib import Path

    path = small.to_netcdf(tmp_path / "r.nc")
    before = path.read_bytes()

    def half_then_full(self, data):
        with open(self, "wb") as fh:
            fh.write(data[: len(data) // 2])
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_bytes", half_then_full)
    with pytest.raises(OutputError, match=r"r\.nc failed: no space left on the device; no partial file is left"):
        small.to_netcdf(path)
    monkeypatch.undo()
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["r.nc"]
    assert load_result(path).summary.equals(small.summary)


_KILL_MIDWAY = """
import os, signal, sys
from pathlib import Path
from bayes_ves.results.result import load_result

def half_then_killed(self, data):
    with open(self, "wb") as fh:
        fh.write(data[: len(data) // 2])
        fh.flush()
    os.kill(os.getpid(), signal.SIGKILL)

result = load_result(sys.argv[1])
Path.write_bytes = half_then_killed
result.to_netcdf(sys.argv[1])
"""


def test_a_run_killed_while_writing_leaves_the_previous_result_whole(small, tmp_path):
    import signal
    import subprocess
    import sys

    path = small.to_netcdf(tmp_path / "r.nc")
    before = path.read_bytes()
    p = subprocess.run([sys.executable, "-c", _KILL_MIDWAY, str(path)], capture_output=True, timeout=120)
    assert p.returncode == -signal.SIGKILL, p.stderr[-500:]
    assert path.read_bytes() == before                          # the rename never happened
    leftovers = [q.name for q in tmp_path.iterdir() if q.name != "r.nc"]
    assert len(leftovers) == 1 and leftovers[0].startswith(".r.nc.") and leftovers[0].endswith(".tmp")
    assert load_result(path).summary.equals(small.summary)


def test_a_file_written_before_the_subpackages_reads_back(tmp_path):
    """tests/data/result_before_the_layers.nc was written by the package as it stood before its modules
    moved into subpackages (commit d37c244): it loads, its checksum verifies, its summary and the derived
    groups (recomputed from the stored draws by the moved modules) are there, and it plots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bayes_ves import plots

    path = Path(__file__).parent / "data" / "result_before_the_layers.nc"
    r = bv.load_result(path)
    assert r.summary.loc["K_A", "mean"] == pytest.approx(0.07395016798766936, rel=1e-9)
    assert "deterministic posterior: grid over d0" in r.format_summary()
    assert r.datatree["log_likelihood"]["force"].shape[-1] == 120
    fig = plots.plot_fit(r)
    assert fig.axes
    plt.close(fig)
    again = bv.load_result(r.to_netcdf(tmp_path / "again.nc"))
    np.testing.assert_array_equal(again.summary.values, r.summary.values)


@pytest.mark.parametrize("with_lp", [True, False])
def test_the_fits_groups_are_the_ones_arviz_makes(with_lp):
    """The stored groups, built with xarray directly, are what ``arviz_base.from_dict`` makes of the same arrays
    (values, dims, coordinates, dtypes, attributes but the creation time), with 32 chains of fewer draws too."""
    import arviz_base as azb
    import xarray as xr

    from bayes_ves.inference.posterior import _datatree, _lp_group

    from support import small_curve

    curve = small_curve(3)
    rng = np.random.default_rng(0)
    post = {name: rng.standard_normal((32, 5)) for name in ("T0", "K_A", "d0", "sigma")}
    lp = rng.standard_normal((32, 5))
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Found chain dimension to be longer")
        ref = azb.from_dict({"posterior": post, **({"sample_stats": {"lp": lp}} if with_lp else {}),
                             "observed_data": {"force": curve.force}, "constant_data": {"depth": curve.depth}},
                            dims={"force": ["obs"], "depth": ["obs"]}, coords={"obs": np.arange(curve.n_points)})
    ours = _datatree(post, lp if with_lp else None, curve)
    if not with_lp:
        ours["sample_stats"] = _lp_group(lp)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Found chain dimension to be longer")
            ref["sample_stats"] = azb.from_dict({"sample_stats": {"lp": lp}})["sample_stats"]
    assert sorted(ours.children) == sorted(ref.children)
    for group in ref.children:
        a, b = ours[group].to_dataset(), ref[group].to_dataset()
        assert a.attrs.pop("created_at") and b.attrs.pop("created_at")
        xr.testing.assert_identical(a, b)
        for name in b.variables:
            assert a[name].dtype == b[name].dtype and a[name].dims == b[name].dims
