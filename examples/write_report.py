"""
A study report to look at and share
===================================

A lab fits many vesicles, then has to scan them: which fits can be trusted, which
curves misfit, what the groups say. ``bayes-ves report OUT/`` (or
:func:`bayes_ves.report`) turns a fit folder into one HTML page that needs no other
file and no network - it can be mailed: the study table (T0 and K_A with their 90 %
intervals, convergence, flags coloured by severity; sortable and filterable), the
groups of a pooled result (forest plots, the difference with P(Δ > 0), the vesicles
left out and why), and per curve the fit with its residuals, its warnings and links to
its files. The figures are drawn from the stored results: nothing is refitted.

This example simulates a small study (four bare and four actin-shelled vesicles, and
one shallow curve that says little about K_A), fits it into a folder, pools it, writes
the report and shows a screenshot of it (taken with headless Chromium where it is
installed; without it the example says so). It also shows the notebook views of a
result and of the pooled result, which a Jupyter cell displays by itself.

The same from the command line::

    bayes-ves fit curves/*.csv --out study/                        # add --report for the page at the end
    bayes-ves pool study/*.nc --groups groups.csv --out study/pooled --exclude-unreliable
    bayes-ves report study/                                       # -> study/report.html

::

    python examples/write_report.py [--out DIR] [--points 250]
"""

# %%
# A small study
# -------------
# Each group's vesicles scatter around the group's T0 and K_A by 0.2 dex (a factor
# of 1.6), their radii are measured; the last curve is only 0.35 µm deep.
import argparse
import shutil
import subprocess
import warnings
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import bayes_ves as bv
from bayes_ves.curves.text import save_text

parser = argparse.ArgumentParser(description="Fit, pool and report a small two-group study.")
parser.add_argument("--out", type=Path, default=Path("write_report_output"), help="folder for the study")
parser.add_argument("--points", type=int, default=250, help="points per simulated curve")
args, _ = parser.parse_known_args()

rng = np.random.default_rng(2015)
curves = args.out / "curves"
curves.mkdir(parents=True, exist_ok=True)
files, groups = [], {}
for group, K_A in (("bare", 0.04), ("actin", 0.3)):
    for k in range(4):
        curve = bv.simulate_curve(T0=10 ** rng.normal(np.log10(6e-4), 0.2), K_A=10 ** rng.normal(np.log10(K_A), 0.2),
                                  radius=rng.uniform(8e-6, 14e-6), n_points=args.points, max_depth_m=4e-6, rng=rng)
        files.append(save_text(curve, curves / f"{group}_{k}.csv"))
        groups[f"{group}_{k}.csv"] = group
shallow = bv.simulate_curve(T0=6e-4, K_A=0.04, radius=10e-6, n_points=args.points, max_depth_m=0.35e-6, rng=rng)
files.append(save_text(shallow, curves / "bare_shallow.csv"))
groups["bare_shallow.csv"] = "bare"

# %%
# Fit the folder, pool the groups
# -------------------------------
# :func:`bayes_ves.fit_many` writes ``<name>.nc`` per curve and ``manifest.csv`` (what
# ``bayes-ves fit ... --out`` writes); :func:`bayes_ves.pool` pools the vesicles by
# group and leaves out the unreliable fit; its result goes beside the fits, and so does
# the groups table (``groups.csv``: the report's group column, also for the vesicle left
# out).
study = args.out / "study"
with warnings.catch_warnings():
    warnings.simplefilter("ignore")               # every warning is in the results and the report
    rows = bv.fit_many(files, out_dir=study, executor="inline", seed=1)
    results = [bv.load_result(study / f"{r['name']}.nc") for r in rows]
    pooled = bv.pool(results, groups, reference="bare", exclude_unreliable=True, seed=0)
pooled.to_netcdf(study / "pooled" / "pooled.nc")
# the groups as bayes-ves pool reads them (file,group); in the fit folder the report finds it by itself
(study / "groups.csv").write_text("file,group\n" + "".join(f"{f},{g}\n" for f, g in groups.items()))
print(f"{len(rows)} curves fitted into {study}; pooled: {pooled.sampler_text()}")

# %%
# In a notebook a result shows itself: its flags, the summary table with units, how
# the posterior was computed, the warnings and a small figure (``_repr_html_``; the
# plain ``repr`` is one line).
print(repr(results[-1]))
results[-1]

# %%
# And so does the pooled result: the group table, the differences with P(Δ > 0) and
# the forest plot of K_A.
pooled  # noqa: B018 (a notebook, and the gallery, show the last expression of a cell)

# %%
# The report
# ----------
# One file, ``study/report.html``; open it in any browser, or mail it.
page = bv.report(study)
print(f"wrote {page} ({page.stat().st_size / 1e6:.2f} MB): {len(rows)} curves, 1 pooled result")

# %%
# What a colleague sees
# ---------------------
# A screenshot of the top of the page (headless Chromium, if installed: on Debian
# ``apt-get install chromium``). Click a column heading to sort, type in the filter,
# click a figure to enlarge it.
chromium = shutil.which("chromium") or shutil.which("chromium-browser")
shot = args.out / "report_screenshot.png"
if chromium is None:
    print("chromium is not installed: no screenshot of the report (open "
          f"{page} in a browser to see it)")
else:
    profile = args.out / ".chromium-profile"
    subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                    f"--user-data-dir={profile}", f"--screenshot={shot}", "--window-size=1400,1900",
                    page.resolve().as_uri()], capture_output=True, timeout=120, check=False)
    shutil.rmtree(profile, ignore_errors=True)
    if shot.exists():
        image = plt.imread(shot)
        fig, ax = plt.subplots(figsize=(9, 9 * image.shape[0] / image.shape[1]))
        ax.imshow(image)
        ax.set_axis_off()
        fig.subplots_adjust(0, 0, 1, 1)
        print(f"screenshot: {shot}")
    else:
        print(f"chromium did not take a screenshot; open {page} in a browser to see the report")
