"""
What the tension model predicts (the paper's Fig. 2)
=====================================================

Schäfer et al., Soft Matter 2015, Fig. 2, recomputed with the exact solver
(:func:`bayes_ves.force_curve`, :func:`bayes_ves.solve_shape`): a giant vesicle of
radius R_v = 10 µm with pre-stress T0 = 0.1 mN/m and area compressibility modulus
K_A = 0.1 N/m, indented by a cone of half-angle θ = 18° unless a panel varies it.
Nothing is fitted here; every number is SI (m, N, N/m) and converted to µm and nN
only for the axes.

As a script it writes the six panels as one figure::

    python examples/forward_model.py [--out fig2.png]
"""

# %%
# Setup
# -----
# The model has four numbers: T0, K_A, the vesicle radius and the indenter.
import argparse
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from bayes_ves import Cone, depth_at_force, domain, force_curve, max_depth, solve_shape
from bayes_ves.plots import plot_outline

parser = argparse.ArgumentParser(description="The paper's Fig. 2 with the exact solver.")
parser.add_argument("--out", default="fig2_forward_model.png", help="PNG to write (the six panels)")
args, _ = parser.parse_known_args()

T0, K_A, RV = 1e-4, 0.1, 10e-6           # N/m, N/m, m
UM, NN = 1e-6, 1e-9                      # for the axes only
cone = Cone(18)
depth = np.linspace(0, 8 * UM, 300)      # indentation depth delta [m]


# %%
# A: the force rises faster for a stiffer membrane
# ------------------------------------------------
# At small depths the force is set by the pre-stress (f ≈ R_v T0 g); as the area
# strain grows, the tension T = T0 + K_A ε grows with it and K_A takes over.
def panel_a(ax):
    for ka in (0.025, 0.05, 0.1, 0.2, 0.4):
        ax.plot(depth / UM, force_curve(depth, T0=T0, K_A=ka, radius=RV, indenter=cone) / NN, label=f"{ka:g} N/m")
    ax.set(title="A  varying $K_A$", xlabel="indentation δ [µm]", ylabel="force [nN]")
    ax.legend(title="$K_A$", fontsize=8)


panel_a(plt.subplots(figsize=(5, 3.6))[1])

# %%
# B: the pre-stress sets the start of the curve
# ---------------------------------------------
def panel_b(ax):
    for t0 in (0.05e-3, 0.1e-3, 0.2e-3, 0.5e-3, 1e-3):
        ax.plot(depth / UM, force_curve(depth, T0=t0, K_A=K_A, radius=RV, indenter=cone) / NN,
                label=f"{t0 * 1e3:g} mN/m")
    ax.set(title="B  varying $T_0$", xlabel="indentation δ [µm]", ylabel="force [nN]")
    ax.legend(title="$T_0$", fontsize=8)


panel_b(plt.subplots(figsize=(5, 3.6))[1])

# %%
# C: contact radii
# ----------------
# The shape at each depth is one member of the family labelled by λ = a R_i; its
# contact radius on the substrate R_i and on the tip R_1 follow from it. The shape
# does not depend on T0 and K_A (only the force does), so ``solve_shape`` takes
# only the geometry.
shape = solve_shape(depth, radius=RV, indenter=cone)
print(f"at δ = 8 µm: R_i = {shape.R_i[-1] / UM:.3f} µm, R_1 = {shape.R_1[-1] / UM:.3f} µm, "
      f"area strain {shape.area_strain[-1]:.3%}")


def panel_c(ax):
    ax.plot(depth / UM, shape.R_i / UM, label="$R_i$ (substrate)")
    ax.plot(depth / UM, shape.R_1 / UM, label="$R_1$ (tip)")
    ax.set(title="C  contact radii", xlabel="indentation δ [µm]", ylabel="radius [µm]")
    ax.legend(fontsize=8)


panel_c(plt.subplots(figsize=(5, 3.6))[1])

# %%
# D: the half-angle of the cone
# -----------------------------
# Blunter cones push more membrane area: the force rises faster. The model's domain
# (``max_depth``, :func:`bayes_ves.domain`) ends where a sharp cone's apex would reach
# the substrate (δ = 2 R_v), or, for cones blunter than about 25°, where the area
# strain reaches 25 % (:data:`bayes_ves.MAX_AREA_STRAIN`).
for theta in (10, 18, 35, 60, 85):
    print(f"θ = {theta:2d}°: largest depth {max_depth(radius=RV, indenter=Cone(theta)) / UM:5.2f} µm "
          f"({domain(Cone(theta)).reason})")


def panel_d(ax):
    for theta in (10, 18, 35, 60, 85):
        ind = Cone(theta)
        dd = np.linspace(0, min(8 * UM, max_depth(radius=RV, indenter=ind)), 300)
        ax.plot(dd / UM, force_curve(dd, T0=T0, K_A=K_A, radius=RV, indenter=ind) / NN, label=f"{theta}°")
    ax.set(title="D  varying half-angle θ", xlabel="indentation δ [µm]", ylabel="force [nN]")
    ax.legend(title="θ", fontsize=8)


panel_d(plt.subplots(figsize=(5, 3.6))[1])

# %%
# E: outlines at given forces
# ---------------------------
# ``depth_at_force`` inverts the force curve. At 100 nN the vesicle is squeezed to
# δ/R_v = 1.33 and its area has grown by 6.6 % - past the 2-5 % at which bilayers
# lyse (a fit that gets there warns).
def panel_e(ax):
    for force, color in ((0.0, "k"), (10 * NN, "C0"), (100 * NN, "C3")):
        dep = depth_at_force(force, T0=T0, K_A=K_A, radius=RV, indenter=cone)
        sh = solve_shape(dep, radius=RV, indenter=cone)
        plot_outline(sh, ax=ax, color=color, label=f"{force / NN:g} nN (δ = {float(dep) / UM:.2f} µm)",
                     indenter=force > 0)
    ax.set_title("E  outlines, θ = 18°")
    ax.set_ylim(-9, None)
    ax.legend(fontsize=7, loc="lower center")


d100 = depth_at_force(100 * NN, T0=T0, K_A=K_A, radius=RV, indenter=cone)
print(f"100 nN: δ/R_v = {float(d100) / RV:.3f}, area strain "
      f"{float(solve_shape(d100, radius=RV, indenter=cone).area_strain):.2%}")
panel_e(plt.subplots(figsize=(5, 4.5))[1])


# %%
# F: a sharp and a blunt cone at the same force
# ---------------------------------------------
def panel_f(ax):
    for theta, color in ((10, "C0"), (80, "C3")):
        ind = Cone(theta)
        dep = depth_at_force(45 * NN, T0=T0, K_A=K_A, radius=RV, indenter=ind)
        plot_outline(solve_shape(dep, radius=RV, indenter=ind), ax=ax, color=color,
                     label=f"θ = {theta}° (δ = {float(dep) / UM:.2f} µm)")
    ax.set_title("F  outlines at 45 nN")
    ax.set_ylim(-7, None)
    ax.legend(fontsize=7, loc="lower center")


panel_f(plt.subplots(figsize=(5, 4.5))[1])

# %%
# The whole figure
# ----------------
# The six panels together, as the script writes them to ``--out``.
fig, axes = plt.subplots(2, 3, figsize=(13, 8))
for panel, ax in zip((panel_a, panel_b, panel_c, panel_d, panel_e, panel_f), axes.flat, strict=True):
    panel(ax)
fig.suptitle("Tension-based membrane model: $T_0$ = 0.1 mN/m, $K_A$ = 0.1 N/m, $R_v$ = 10 µm")
fig.tight_layout()
Path(args.out).parent.mkdir(parents=True, exist_ok=True)
fig.savefig(args.out, dpi=110)
print("wrote", args.out)
