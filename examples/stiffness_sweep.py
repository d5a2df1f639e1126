# %% [markdown]
# # A small sweep: the QZS isolator's Kv, with and without the horizontal springs
#
# Case 4's isolator with Kv from 10 to 20 kN/mm, each as a QZS isolator (alpha 0.8) and as a
# plain steel spring (alpha 0) of the same Kv, on the same irregularity. For each run: the
# maximum slab displacement over the observed slab (limit 3 mm), the wheel-load reduction
# (limit 0.65) and the slab's vibration level VAL in the 10 Hz band. Shows what the
# negative-stiffness elements buy at a given vertical spring. For statistics over
# irregularity seeds use `fstdyn.ensemble` or `fstdyn sweep` with a sweep file.
#
#     python examples/stiffness_sweep.py [--out DIR] [--reduced]

# %%
import argparse
import csv
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import fstdyn

parser = argparse.ArgumentParser(description="A small sweep over Kv, QZS isolator against steel spring.")
parser.add_argument("--out", default="results/examples", help="results folder")
parser.add_argument("--reduced", action="store_true", help="the reduced model, two points")
args = parser.parse_args()
out = Path(args.out)

base = fstdyn.Case.table4("case4")
if args.reduced:
    base = base.reduced().with_integrator(method="zhai")
Kv_values = [10.0, 20.0] if args.reduced else list(np.linspace(10.0, 20.0, 6))

# %% Run the points (saved results with the same key are reused)
rows = []
for alpha in (0.0, 0.8):
    for Kv in Kv_values:
        case = base.with_isolator(Kv_kN_per_mm=Kv, alpha=alpha).renamed(f"kv{Kv:g}_alpha{alpha:g}")
        r = fstdyn.simulate(case, out=out)
        bands = list(r.summary["bands"]["nominal_hz"])
        rows.append({"Kv_kN_per_mm": Kv, "alpha": alpha,
                     "max_slab_slab_mm": r.summary["max_slab_slab_mm"],
                     "wheel_load_reduction": r.summary["wheel_load_reduction"],
                     "VAL_10Hz_dB": r.summary["VAL_dB"][bands.index(10.0)], "key": r.key})
        print(rows[-1])

# %% A table and a figure
out.mkdir(parents=True, exist_ok=True)
with open(out / "stiffness_sweep.csv", "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.5), layout="constrained")
for alpha, style in ((0.0, "s--"), (0.8, "o-")):
    pts = [r for r in rows if r["alpha"] == alpha]
    label = "steel spring (alpha 0)" if alpha == 0 else f"QZS (alpha {alpha:g})"
    axes[0].plot([r["Kv_kN_per_mm"] for r in pts], [r["max_slab_slab_mm"] for r in pts], style,
                 label=label)
    axes[1].plot([r["Kv_kN_per_mm"] for r in pts], [r["VAL_10Hz_dB"] for r in pts], style,
                 label=label)
axes[0].axhline(3.0, color="r", lw=0.8)
axes[0].set_ylabel("max slab displacement, observed slab (mm)")
axes[1].set_ylabel("VAL in the 10 Hz band (dB re 1e-6 m/s²)")
for ax in axes:
    ax.set_xlabel("Kv (kN/mm)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
path = out / "stiffness_sweep.png"
fig.savefig(path, dpi=120)
print(f"table: {out / 'stiffness_sweep.csv'}; figure: {path}")
