# %% [markdown]
# # The QZS isolator's static design space (paper Section 2.2)
#
# A QZS isolator is a vertical spring Kv with two pre-compressed horizontal springs
# (Kh = alpha Kv, length L, compressed to l = l_hat L). The horizontal springs lower the
# stiffness near the rest position; too much of them and the stiffness there turns negative
# (a bistable, unusable isolator). This script maps, over Kv and alpha at L = 10 mm and
# l_hat = 0.6, the stiffness at rest, whether the isolator is usable over the slab's ±3 mm,
# and the natural frequency of the 2400 kg it carries, relative to the 10 kN/mm steel spring
# of Table 4 case 1.
#
#     python examples/isolator_design_space.py [--out DIR]

# %%
import argparse
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import fstdyn

parser = argparse.ArgumentParser(description="The QZS isolator's static design space over Kv and alpha (paper Section 2.2).")
parser.add_argument("--out", default="results/examples", help="folder for the figure")
parser.add_argument("--reduced", action="store_true", help="a coarser grid (for the tests)")
args = parser.parse_args()
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)

# %% The grid: Kv in kN/mm, alpha (-)
n = 7 if args.reduced else 25
Kv_grid = np.linspace(8.0, 30.0, n)
alpha_grid = np.linspace(0.0, 2.0, n)
ratio = np.full((n, n), np.nan)       # natural frequency at rest / case 1's, where usable
K0 = np.zeros((n, n))                 # stiffness at rest, kN/mm
for i, Kv in enumerate(Kv_grid):
    for j, alpha in enumerate(alpha_grid):
        design = fstdyn.Case("grid", Kv_kN_per_mm=Kv, alpha=alpha, L_mm=10.0, l_hat=0.6)
        ev = fstdyn.qzs.evaluate(design, limit_mm=3.0)
        K0[j, i] = ev.K0 / 1e6
        if ev.usable:
            ratio[j, i] = ev.ratio_min

# %% The Table 4 designs for reference
table4 = {name: fstdyn.qzs.evaluate(name) for name in ("case1", "case4", "case5")}
for name, ev in table4.items():
    print(f"{name}: K(0) = {ev.K0 / 1e6:.2f} kN/mm, usable {ev.usable}, "
          f"f/f_case1 = {ev.ratio_min:.2f}–{ev.ratio_max:.2f}")

# %% The map
fig, ax = plt.subplots(figsize=(6.5, 4.5), layout="constrained")
cs = ax.contourf(Kv_grid, alpha_grid, ratio, levels=12, cmap="viridis")
fig.colorbar(cs, ax=ax, label="lowest natural frequency / case 1's (-)")
ax.contour(Kv_grid, alpha_grid, K0, levels=[0.0], colors="red", linewidths=1.5)
for name in ("case4", "case5"):
    iso = fstdyn.Case.table4(name).isolator
    ax.plot(iso["Kv_kN_per_mm"], iso["alpha"], "w^", ms=8)
    ax.annotate(name, (iso["Kv_kN_per_mm"], iso["alpha"]), color="w", xytext=(4, 4),
                textcoords="offset points")
ax.set_xlabel("vertical stiffness Kv (kN/mm)")
ax.set_ylabel("stiffness ratio alpha (-)")
ax.set_title("QZS isolator, L = 10 mm, l_hat = 0.6: usable designs over ±3 mm\n"
             "(blank: stiffness not positive somewhere; red: K(0) = 0)", fontsize=9)
path = out / "isolator_design_space.png"
fig.savefig(path, dpi=120)
print(f"figure: {path}")
