"""
From an instrument file to a force curve
========================================

A JPK force curve (``fmt-jpk-fd_spot3-0192.jpk-force``, a CellHesion measurement
from the afmformats test data: a cell, not a vesicle) read through afmformats and
preprocessed step by step: the approach segment, the tip position
(height − force/k), the baseline offset and tilt, the first contact estimate, and
optional cropping and binning. Each step is drawn, and each is recorded in the
curve's ``steps``. ``bayes-ves inspect FILE`` prints and plots the same.

The file ships with bayes_ves (``bayes_ves/data/``, installed with the package),
copied unchanged from the afmformats test data under afmformats' MIT licence
(``bayes_ves/data/LICENSE-afmformats``). Reading instrument files needs the
``afm`` extra (``pip install "bayes_ves[afm]"``); without afmformats the script
says so and stops::

    python examples/instrument_file.py [--out DIR]
"""

# %%
# Where the file is
# -----------------
import argparse
import importlib.util
from importlib import resources
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import bayes_ves as bv
from bayes_ves.curves.afm import read_raw
from bayes_ves.curves.preprocess import Preprocessing

parser = argparse.ArgumentParser(description="Preprocess a JPK force curve step by step.")
parser.add_argument("--out", type=Path, default=Path("instrument_file_output"), help="folder for the figure")
args, _ = parser.parse_known_args()

#: The bundled JPK file (a path inside the installed package).
PATH = Path(str(resources.files("bayes_ves") / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"))
if importlib.util.find_spec("afmformats") is None:
    print('skipped: afmformats is not installed (pip install "bayes_ves[afm]"): instrument files cannot be read')
    raise SystemExit(0)
print(f"reading {PATH.name} ({PATH.stat().st_size / 1e3:.0f} kB, bundled with bayes_ves)")

# %%
# What the file holds
# -------------------
# :func:`bayes_ves.curves.afm.read_raw` returns every curve of the file, unprocessed: piezo
# height [m], force [N] (deflection × sensitivity × spring constant, as afmformats
# computes it) and a segment code (0 approach, 1 retract), with the metadata.
(raw,) = read_raw(PATH)
meta = raw.metadata
for key in ("instrument", "spring constant", "sensitivity", "point count", "speed approach"):
    print(f"{key:16s} {meta[key]}")

fig, ax = plt.subplots(figsize=(6, 3.5))
for seg, name in ((0, "approach"), (1, "retract")):
    sel = raw.segment == seg
    ax.plot(raw.height[sel] * 1e6, raw.force[sel] * 1e9, lw=0.8, label=name)
ax.set(xlabel=f"{meta['height channel']} [µm]", ylabel="force [nN]", title="raw: both segments")
ax.legend()

# %%
# Step by step
# ------------
# :func:`bayes_ves.load_curve` runs all steps; :class:`~bayes_ves.Preprocessing`
# switches each off or sets it. Loading the file three times shows what each step
# does: (1) no tip correction and no baseline, (2) with the tip correction, (3) the
# defaults (tip correction, baseline offset and tilt, contact estimate).
plain = bv.load_curve(PATH, settings=Preprocessing(tip_correction=False, baseline=False))
tip = bv.load_curve(PATH, settings=Preprocessing(baseline=False))
curve = bv.load_curve(PATH)
k = meta["spring constant"]
print(f"the cantilever bends by up to {np.max(np.abs(raw.force)) / k * 1e9:.0f} nm (force / k, k = {k:.4g} N/m)")

fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), sharey=False)
axes[0].plot(plain.depth * 1e6, plain.force * 1e9, lw=0.8, label="tip position = height")
axes[0].plot(tip.depth * 1e6, tip.force * 1e9, lw=0.8, label="tip position = height − force/k")
axes[0].set(xlim=(-0.6, 0.4), title="1-2  tip correction (near the contact)",
            xlabel="depth from the contact estimate [µm]", ylabel="force [nN]")
axes[0].legend(fontsize=7)
axes[1].plot(tip.depth * 1e6, tip.force * 1e9, lw=0.8, label="before")
axes[1].plot(curve.depth * 1e6, curve.force * 1e9, lw=0.8, label="offset and tilt subtracted")
axes[1].axhline(0, color="0.5", lw=0.6)
axes[1].set(title="3  baseline", xlabel="depth from the contact estimate [µm]")
axes[1].legend(fontsize=7)
axes[2].plot(curve.depth * 1e6, curve.force * 1e9, ".", ms=1.5)
axes[2].axvline(0, color="C3", lw=0.8, label="first contact estimate")
axes[2].set(xlim=(-1, None), title="4-5  contact estimate and depth", xlabel="depth [µm]")
axes[2].legend(fontsize=7)
fig.tight_layout()

# %%
# The record
# ----------
# Every step, with its numbers, is kept in ``curve.steps`` (and in every result
# fitted from the curve):
for step in curve.steps:
    print("-", step)

# %%
# Cropping and binning
# --------------------
# ``max_force`` crops the curve at the first point above a force (``--max-force``),
# ``n_points`` averages consecutive points into about that many bins (``--points``).
# Binning lowers the noise per point; the fit estimates the noise of the binned data
# itself, so it does not fake precision. Curves longer than
# :data:`bayes_ves.curves.curve.MAX_POINTS` are binned to that many by default, with a warning.
small = bv.load_curve(PATH, settings=Preprocessing(max_force=2e-9, n_points=300))
for step in small.steps[-2:]:
    print("-", step)

fig2, ax = plt.subplots(figsize=(6, 3.5))
ax.plot(curve.depth * 1e6, curve.force * 1e9, ".", ms=1.5, color="0.7", label=f"{curve.n_points} points")
ax.plot(small.depth * 1e6, small.force * 1e9, ".", ms=3, label=f"cropped at 2 nN, binned: {small.n_points} points")
ax.set(xlim=(-1, None), xlabel="depth from the contact estimate [µm]", ylabel="force [nN]")
ax.legend(fontsize=8)

# %%
# The same from the command line:
#
# .. code-block:: bash
#
#     cd "$(python -c 'from importlib import resources; print(resources.files("bayes_ves") / "data")')"
#     bayes-ves inspect fmt-jpk-fd_spot3-0192.jpk-force --out ~/   # metadata, steps, raw and preprocessed plots
#     bayes-ves fit fmt-jpk-fd_spot3-0192.jpk-force --max-force 2nN --points 300 --radius 10um
#
# This curve comes from a cell, so the tension model of a vesicle has little to
# say about it: the example :ref:`sphx_glr_auto_examples_real_curves.py` fits it and
# shows how the identifiability report says so.
args.out.mkdir(parents=True, exist_ok=True)
fig.savefig(args.out / "preprocessing_steps.png", dpi=100)
fig2.savefig(args.out / "crop_and_bin.png", dpi=100)
print("wrote", args.out / "preprocessing_steps.png", "and", args.out / "crop_and_bin.png")
