"""
A force map: many curves, T0 and K_A maps
=========================================

A force map holds one curve per grid position. :func:`bayes_ves.fit_many` fits
every curve of every file given - here the four curves of a 2 × 2 JPK map
(``fmt-jpk-fd_map2x2_extracted.jpk-force-map`` from the afmformats test data: a
cell, so the numbers are not a vesicle's) - on a pool of worker processes, writes
one result file per curve and a ``manifest.csv``, and can be rerun: curves whose
result is up to date are skipped. :func:`bayes_ves.plots.plot_map` draws a fitted
parameter at each curve's position. From the command line::

    bayes-ves fit map.jpk-force-map --radius 10um --points 400 --jobs 2 --out results/

The file is read from the shared data folder beside the repository
(``../shared/data/afm``, or the folder named by ``BAYES_VES_AFM_DATA``); without it
the script says so and stops::

    python examples/force_map.py [--out DIR] [--points 400] [--jobs 2]
"""

# %%
# Fitting the map
# ---------------
# ``load_kwargs`` go to :func:`bayes_ves.load_curve` for every file (here: bin each
# curve of 12030 points to about 400), the other keywords to :func:`bayes_ves.fit`.
# ``jobs=N`` runs the fits on a pool of N processes; any ``concurrent.futures``
# executor can be passed instead (``executor=``, e.g. a Dask cluster's
# ``distributed.Client(...).get_executor()``).
import argparse
import csv
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import matplotlib.pyplot as plt

import bayes_ves as bv
from bayes_ves.batch.run import summary_table
from bayes_ves.curves.preprocess import Preprocessing
from bayes_ves.plots import plot_map

parser = argparse.ArgumentParser(description="Fit the curves of a JPK force map and draw T0 and K_A maps.")
parser.add_argument("--out", type=Path, default=Path("force_map_output"), help="folder for results and manifest")
parser.add_argument("--points", type=int, default=400, help="bin each curve to about this many points")
parser.add_argument("--jobs", type=int, default=2, help="worker processes")
args, _ = parser.parse_known_args()

HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()
DATA = Path(os.environ.get("BAYES_VES_AFM_DATA", HERE.parent.parent / "shared" / "data" / "afm"))
MAP = DATA / "fmt-jpk-fd_map2x2_extracted.jpk-force-map"
if not MAP.exists():
    print(f"skipped: {MAP} is absent (the shared afmformats test data; set BAYES_VES_AFM_DATA to its folder)")
    raise SystemExit(0)

#
# The work runs under ``if __name__ == "__main__":``, as in every script that starts
# worker processes.
#
# These are curves of a cell, which the tension model of a vesicle does not
# describe: their chains do not converge, so the step cap is lowered from the
# default 20000 to keep the example short. The manifest records each failure.
settings = {"load_kwargs": {"settings": Preprocessing(n_points=args.points)}, "radius": 10e-6, "max_steps": 5000}
if __name__ == "__main__":
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = bv.fit_many([MAP], out_dir=args.out, executor=pool, seed=1, progress=False, **settings)
    print(summary_table(rows))

# %%
# The manifest
# ------------
# One row per curve: status, timing, convergence, the amplitudes' means and sds, the
# identifiability flags, the curve's position in the map [m], and the error of a
# curve that failed (a failing curve never stops the batch). It is merged, never
# truncated, and written after every curve, so a killed batch loses nothing done.
if __name__ == "__main__":
    with open(args.out / "manifest.csv", newline="") as fh:
        manifest = list(csv.DictReader(fh))
    for r in manifest:
        if not r["status"].startswith("done"):
            print(f"{r['name']:40s} {r['status']}: {r['error']}")
            continue
        print(f"{r['name']:40s} {r['status']:6s} converged={r['converged']:5s} K_A={float(r['K_A_mean']):.3g} N/m  "
              f"flags: {r['flags'] or '-'}  at ({float(r['position_x']) * 1e6:.0f}, "
              f"{float(r['position_y']) * 1e6:.0f}) µm")

# %%
# Maps
# ----
# Each square is one curve, coloured by its posterior mean.
if __name__ == "__main__":
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    plot_map(rows, parameter="T0", ax=axes[0])
    plot_map(rows, parameter="K_A", ax=axes[1])
    axes[0].set_title("T0 (posterior mean)")
    axes[1].set_title("K_A (posterior mean)")
    fig.tight_layout()

# %%
# Rerunning
# ---------
# A second run with the same input and settings fits nothing: every curve's result
# matches the input's content hash and the settings. Change a setting (or pass
# ``resume=False``, CLI ``--no-resume``) to refit.
if __name__ == "__main__":
    again = bv.fit_many([MAP], out_dir=args.out, jobs=1, seed=1, progress=False, **settings)
    print([r["status"] for r in again])
    fig.savefig(args.out / "maps.png", dpi=100)
    print("results:", sorted(p.name for p in args.out.glob("*.nc")))
