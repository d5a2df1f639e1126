# %% [markdown]
# # Steel spring against QZS isolator: Table 4 case 1 against case 4
#
# The paper's headline comparison: the four-car train at 80 km/h over the floating slab track,
# once on 10 kN/mm steel springs (case 1) and once on QZS isolators (case 4, Kv 15 kN/mm,
# alpha 0.8), on the same irregularity sample. Prints the comparison beside the paper's
# numbers, writes the paper-style figures, and draws the slab displacement of both cases.
#
#     python examples/case1_vs_case4.py [--out DIR] [--reduced]
#
# The full run takes about a minute per case (and a minute to generate the model on first
# use); --reduced uses one car over 13 slabs, which takes seconds and is not the paper's run.

# %%
import argparse
from pathlib import Path

import matplotlib.pyplot as plt

import fstdyn
from fstdyn.runtime.report import case as case_report

parser = argparse.ArgumentParser(description="Table 4 case 1 (steel spring) against case 4 (QZS isolator), with the figures.")
parser.add_argument("--out", default="results/examples", help="results folder")
parser.add_argument("--reduced", action="store_true", help="the reduced model (quick look)")
args = parser.parse_args()

cases = [fstdyn.Case.table4("case1"), fstdyn.Case.table4("case4")]
if args.reduced:
    cases = [c.reduced().with_integrator(method="zhai") for c in cases]

# %% Simulate (or reuse) both and compare
# (the paper-style figures take a few seconds more; the quick look draws only its own)
comparison = fstdyn.compare(cases, out=args.out, log=print, figures=not args.reduced)
print(case_report.comparison_text(comparison))
print(f"files and figures: {comparison['folder']}")

# %% The slab displacement of both cases in one plot
fig, ax = plt.subplots(figsize=(7.5, 3.5), layout="constrained")
for name, result in comparison["results"].items():
    result.plot("slab_displacement", ax=ax)
    ax.lines[-1].set_label(f"{name}: max {result.summary['max_slab_mid_mm']:.2f} mm")
ax.set_title("slab displacement at the observed slab's mid-point", fontsize=9)
ax.legend(fontsize=8)
path = Path(args.out) / "case1_vs_case4_slab_displacement.png"
fig.savefig(path, dpi=120)
print(f"figure: {path}")
