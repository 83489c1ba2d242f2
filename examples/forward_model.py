"""The paper's Fig. 2: what the tension-based membrane model predicts.

Schäfer et al., Soft Matter 2015, Fig. 2, recomputed with the exact solver:
T0 = 0.1 mN/m, K_A = 0.1 N/m, R_v = 10 µm, theta = 18° unless varied.

    python examples/forward_model.py [--out fig2.png]
"""

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from bayes_ves import Cone, depth_at_force, force_curve, max_depth, solve_shape
from bayes_ves.plots import plot_outline

T0, K_A, RV = 1e-4, 0.1, 10e-6
UM, NN = 1e-6, 1e-9


def main(out: str = "fig2_forward_model.png") -> str:
    fig, axes = plt.subplots(2, 3, figsize=(13, 8))
    (a, b, c), (d, e, f) = axes
    cone = Cone(18)
    depth = np.linspace(0, 8 * UM, 300)

    for ka in (0.025, 0.05, 0.1, 0.2, 0.4):
        a.plot(depth / UM, force_curve(depth, T0=T0, K_A=ka, radius=RV, indenter=cone) / NN,
               label=f"{ka:g} N/m")
    a.set(title="A  varying $K_A$", xlabel="indentation δ [µm]", ylabel="force [nN]")
    a.legend(title="$K_A$", fontsize=8)

    for t0 in (0.05e-3, 0.1e-3, 0.2e-3, 0.5e-3, 1e-3):
        b.plot(depth / UM, force_curve(depth, T0=t0, K_A=K_A, radius=RV, indenter=cone) / NN,
               label=f"{t0 * 1e3:g} mN/m")
    b.set(title="B  varying $T_0$", xlabel="indentation δ [µm]", ylabel="force [nN]")
    b.legend(title="$T_0$", fontsize=8)

    s = solve_shape(depth, radius=RV, indenter=cone)
    c.plot(depth / UM, s.R_i / UM, label="$R_i$ (substrate)")
    c.plot(depth / UM, s.R_1 / UM, label="$R_1$ (tip)")
    c.set(title="C  contact radii", xlabel="indentation δ [µm]", ylabel="radius [µm]")
    c.legend(fontsize=8)

    for theta in (10, 18, 35, 60, 85):
        ind = Cone(theta)
        dd = np.linspace(0, min(8 * UM, max_depth(radius=RV, indenter=ind)), 300)
        d.plot(dd / UM, force_curve(dd, T0=T0, K_A=K_A, radius=RV, indenter=ind) / NN, label=f"{theta}°")
    d.set(title="D  varying half-angle θ", xlabel="indentation δ [µm]", ylabel="force [nN]")
    d.legend(title="θ", fontsize=8)

    for force, color in ((0.0, "k"), (10 * NN, "C0"), (100 * NN, "C3")):
        dep = depth_at_force(force, T0=T0, K_A=K_A, radius=RV, indenter=cone)
        sh = solve_shape(dep, radius=RV, indenter=cone)
        plot_outline(sh, ax=e, color=color, label=f"{force / NN:g} nN (δ = {float(dep) / UM:.2f} µm)",
                     indenter=force > 0)
    e.set_title("E  outlines, θ = 18°")
    e.set_ylim(-9, None)
    e.legend(fontsize=7, loc="lower center")

    for theta, color in ((10, "C0"), (80, "C3")):
        ind = Cone(theta)
        dep = depth_at_force(45 * NN, T0=T0, K_A=K_A, radius=RV, indenter=ind)
        plot_outline(solve_shape(dep, radius=RV, indenter=ind), ax=f, color=color,
                     label=f"θ = {theta}° (δ = {float(dep) / UM:.2f} µm)")
    f.set_title("F  outlines at 45 nN")
    f.set_ylim(-7, None)
    f.legend(fontsize=7, loc="lower center")

    fig.suptitle("Tension-based membrane model: $T_0$ = 0.1 mN/m, $K_A$ = 0.1 N/m, $R_v$ = 10 µm")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="fig2_forward_model.png", help="PNG to write")
    print("wrote", main(p.parse_args().out))
