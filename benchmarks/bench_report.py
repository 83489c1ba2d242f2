"""Report benchmark: ``bayes_ves.report`` of a fit folder of 100 stored results (goal <= 60 s), with its
figures and without, and the size of the page.

Ten simulated curves of 2000 points (five bare and five actin-shelled vesicles, one of them shallow:
flagged) are fitted once; each result file is then written ten times under different names, with a
manifest row each, so the folder holds 100 results as ``bayes-ves fit`` writes them.  The ten distinct
fits are pooled (a pooled result in the folder: its section and figures are part of the time).  The
report reads the stored results only: fitting is not part of the time.

    python benchmarks/bench_report.py [--curves 100] [--points 2000] [--keep DIR]
"""

import argparse
import csv
import shutil
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import bayes_ves as bv
from bayes_ves.batch.folder import MANIFEST_COLUMNS, read_manifest
from bayes_ves.curves.text import save_text


def make_folder(folder: Path, n_curves: int, n_points: int) -> None:
    """``n_curves`` results in ``folder`` (ten distinct fits, copied), a manifest and a pooled result."""
    rng = np.random.default_rng(3)
    curves = folder / "curves"
    curves.mkdir(parents=True)
    files, groups = [], []
    for k in range(10):
        group, K_A = ("bare", 0.04) if k < 5 else ("actin", 0.3)
        depth = 0.4e-6 if k == 4 else 5e-6
        c = bv.simulate_curve(T0=10 ** rng.normal(np.log10(6e-4), 0.2), K_A=10 ** rng.normal(np.log10(K_A), 0.2),
                              radius=rng.uniform(8e-6, 14e-6), n_points=n_points, max_depth_m=depth, rng=rng)
        files.append(save_text(c, curves / f"{group}_{k}.csv"))
        groups.append(group)
    fits = folder / "fits"
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rows = bv.fit_many(files, out_dir=fits, executor="inline", seed=1)
        results = [bv.load_result(fits / f"{r['name']}.nc") for r in rows]
        bv.pool(results, groups, reference="bare", exclude_unreliable=True).to_netcdf(fits / "pooled" / "pooled.nc")
    print(f"fitted and pooled the 10 distinct curves in {time.perf_counter() - t0:.1f} s (not part of the report)")
    originals = read_manifest(fits / "manifest.csv")
    out_rows = []
    for j in range(n_curves):
        row = dict(originals[j % len(originals)])
        name = f"{row['name']}_{j // len(originals):02d}"
        shutil.copyfile(fits / f"{row['name']}.nc", fits / f"{name}.nc")
        out_rows.append({**row, "name": name, "output": str(fits / f"{name}.nc")})
    for row in originals:
        (fits / f"{row['name']}.nc").unlink()
    with open(fits / "manifest.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=MANIFEST_COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(out_rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--curves", type=int, default=100, help="stored results in the folder (default 100)")
    ap.add_argument("--points", type=int, default=2000, help="points per curve (default 2000)")
    ap.add_argument("--keep", type=Path, default=None, help="make the folder here and keep it")
    args = ap.parse_args()
    tmp = None if args.keep else tempfile.TemporaryDirectory()
    root = args.keep or Path(tmp.name)
    try:
        make_folder(root, args.curves, args.points)
        fits = root / "fits"
        bv.report(fits, figures=False, out=root / "warm.html")          # imports, first loads
        t0 = time.perf_counter()
        page = bv.report(fits, figures=False, out=root / "tables_only.html")
        t_plain = time.perf_counter() - t0
        t0 = time.perf_counter()
        page = bv.report(fits)
        t_full = time.perf_counter() - t0
        print(f"report of {args.curves} stored results ({args.points} points each) with a pooled result:")
        print(f"  with figures     {t_full:6.1f} s  ({t_full / args.curves * 1e3:.0f} ms per curve; goal <= 60 s: "
              f"{'met' if t_full <= 60 else 'MISSED'})  -> {page.stat().st_size / 1e6:.1f} MB")
        print(f"  tables only      {t_plain:6.1f} s  ({(root / 'tables_only.html').stat().st_size / 1e6:.2f} MB)")
        if args.keep:
            print(f"  the page: {page}")
    finally:
        if tmp is not None:
            tmp.cleanup()


if __name__ == "__main__":
    main()
