"""How far the adaptive integrators carry a round-off change: a control for refactor proofs.

    python tests/roundoff_sensitivity.py [--rel 1e-13] [--method cvodes]

Simulates case 4 on the reduced model twice, the second time with the isolator's Kv changed by
a relative `--rel` (default 1e-13, the size of a round-off change in the model), and prints the
largest relative difference of each time series and of the summary maxima. With Zhai's fixed
step the differences stay near `--rel`; CVODES and IDAS choose their steps from error estimates,
so a round-off change takes another step sequence and moves the outputs at the level of their
tolerances (rtol 1e-4), far above `--rel`. A refactor that changes the model by round-off can
therefore be held to 1e-10 only on Zhai's method; on CVODES and IDAS it moves the outputs as
much as this control does.
"""
from __future__ import annotations

import argparse

import numpy as np

import fstdyn


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rel", type=float, default=1e-13)
    ap.add_argument("--method", default="cvodes")
    a = ap.parse_args(argv)
    case = fstdyn.Case.table4("case4").reduced().with_integrator(method=a.method)
    kv = case.isolator["Kv_kN_per_mm"]
    r0 = fstdyn.simulate(case)
    r1 = fstdyn.simulate(case.with_isolator(Kv_kN_per_mm=kv * (1 + a.rel)))
    print(f"{a.method}: Kv x (1 + {a.rel:g})")
    for name in ("Z_r", "Z_s", "A_s", "P_w", "F_iso"):
        x, y = r0.series(name), r1.series(name)
        print(f"  {name:6s} max rel diff {np.max(np.abs(x - y)) / np.max(np.abs(x)):.2e}")
    for k in ("max_slab_slab_mm", "max_rail_slab_mm", "wheel_load_reduction", "VLz_dB"):
        v0, v1 = r0.summary[k], r1.summary[k]
        print(f"  {k:22s} {v0:.12g} -> {v1:.12g} (rel {abs(v1 - v0) / abs(v0):.1e})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
