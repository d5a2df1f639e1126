"""Text reports of the static and dynamic design optima.
"""
from __future__ import annotations

from fstdyn.runtime.core.groups import KN_PER_MM, MM
from fstdyn.runtime.optimize import design as optimize_design
from fstdyn.runtime.optimize import dynamic as optimize_dynamic
from fstdyn.runtime.optimize import static as optimize_static


def static_report(res: optimize_static.StaticResult) -> str:
    pr = res.problem
    o = res.optimum
    src = res.F_op_source
    if src.get("from") == "user value":
        fop = f"F_op = {res.F_op / 1e3:.3f} kN (user value)"
    else:
        fop = (f"F_op = {res.F_op / 1e3:.3f} kN: largest static isolator force under the train "
               f"({src.get('case')}, model {src.get('model')}, {src.get('n_cars')} car(s), "
               f"slab {src.get('slab')} isolator {src.get('isolator') + 1} at "
               f"{src.get('isolator_x_m'):g} m, smooth rail, t0 = {src.get('t0_s'):g} s"
               + (", cached" if src.get("cached") else "") + ")")
    lines = [
        "Static isolator design: minimise K(x_op), F(x_op) = F_op",
        f"  {fop}",
        f"  constraints: F({pr.limit / MM:g} mm) >= {pr.F_req / 1e3:g} kN; K >= "
        f"{pr.K_min / KN_PER_MM:g} kN/mm over ±{pr.limit / MM:g} mm ({pr.grid | 1}-point grid"
        f"{f', refined {res.grid_refinements}x' if res.grid_refinements else ''}) and at x_op; "
        f"L <= {pr.L_max / MM:g} mm"
        + ("; NSE compressed over the range" if pr.nse_compressed else "")
        + ("; x_op <= limit" if pr.op_within_limit else ""),
        f"  design space: " + ", ".join(
            f"{optimize_design.USER[n][0]} in [{optimize_design.user_value(n, lo):g}, "
            f"{optimize_design.user_value(n, hi):g}]" for n, (lo, hi) in pr.design.free.items())
        + ("; fixed " + ", ".join(f"{optimize_design.USER[n][0]} = {optimize_design.user_value(n, v):g}"
                                  for n, v in pr.design.fixed.items()) if pr.design.fixed else ""),
        f"  Ipopt: {res.ipopt['return_status']} in {res.ipopt['iter_count']} iterations "
        f"(best of {len(res.ipopt['starts'])} start(s): "
        + ", ".join(f"{s['start']} {s['objective_kN_mm']:.6g} ({s['iter_count']} it)"
                    for s in res.ipopt["starts"]) + f"), {res.ipopt['wall_s']:.2f} s",
        "",
        f"{optimize_design.point_name(res.ipopt['success']).capitalize()}: "
        f"{optimize_design.fmt_design(o.values)}; x_op = "
        + (f"{o.x_op / MM:.4f} mm, K(x_op) = {o.objective / KN_PER_MM:.6f} kN/mm"
           if o.x_op is not None else "none"),
        "Re-evaluated independently (closed-form law in NumPy, dense grid; generated functions "
        f"agree to {o.generated_vs_closed_form:.1e} relative):",
    ] + [f"  {c.line()}" for c in o.checks]
    if o.x_op is not None and o.x_op > pr.limit:
        lines.append(f"  note: the static operating point x_op = {o.x_op / MM:.3f} mm lies beyond "
                     f"the {pr.limit / MM:g} mm limit: F_op exceeds the bearing capacity "
                     f"F_req, so the static load alone deflects the slab past the limit "
                     f"(set op_within_limit = true to forbid it)")
    lines += ["", "Beside the compared cases under the same constraints:", "",
              optimize_static.static_table(res), ""]
    cmp = res.not_worse_than_feasible_cases()
    if cmp:
        lines.append("At least as good as each feasible case inside the design space: "
                     + ", ".join(f"{c} {'yes' if ok else 'NO'}" for c, ok in cmp))
    else:
        lines.append("No compared case is feasible inside the design space under these "
                     "constraints.")
    return "\n".join(lines)




def dynamic_report(res: optimize_dynamic.DynamicResult) -> str:
    pr = res.problem
    o, s = res.optimum, res.start
    name = optimize_design.point_name(res.success)
    unit = optimize_dynamic.QUANTITIES[pr.quantity][2]
    m = res.model
    lines = [
        f"Dynamic design: minimise the {pr.quantity.replace('_', ' ')} energy in the "
        f"{', '.join(f'{b:g}' for b in pr.bands)} Hz bands ({unit}), seed {pr.seed}",
        f"  model: {m['n_rail_modes']} rail modes, {m['n_slabs']} slabs, {m['n_cars']} car(s), "
        f"{m['n_states']} states ({m['artefact']}); run {pr.run.duration:g} s at "
        f"{pr.run.speed * 3.6:g} km/h; window {res.window['t_start_s']:.3f}–"
        f"{res.window['t_end_s']:.3f} s ({res.window['note']}); point x = "
        f"{res.window['point_m']:g} m",
        f"  constraints: KS (rho = {pr.ks_rho:g}) max slab <= {pr.slab_limit / MM:g} mm, max rail "
        f"<= {pr.rail_limit / MM:g} mm, wheel-load reduction <= {pr.wlr_limit:g}; K >= "
        f"{pr.K_min / KN_PER_MM:g} kN/mm over ±{pr.guard_limit / MM:g} mm",
        f"  Ipopt (L-BFGS, exact gradients by forward sensitivities): {res.ipopt['return_status']}"
        f" in {res.ipopt['iter_count']} iterations, {res.ipopt['wall_min']:.1f} min; "
        f"{res.evaluations['simulations']['nominal']} nominal + "
        f"{res.evaluations['simulations']['sensitivity']} sensitivity simulations",
        f"  start:   {optimize_design.fmt_design(s['values'])}",
        f"  {name + ':':14s}{optimize_design.fmt_design(o['values'])}",
        "",
        f"{'':34s}{'start':>12s}{name:>13s}",
        f"{'objective (dB)':34s}{s['objective_dB']:12.3f}{o['objective_dB']:12.3f}",
    ]
    for k, lab, form in (("slab_mm", "max slab (mm)", ".4f"), ("rail_mm", "max rail (mm)", ".4f"),
                         ("wheel_load_reduction", "wheel-load reduction", ".4f")):
        for src, what in (("ks", "KS"), ("true_max", "sampled max")):
            lines.append(f"{lab + ' ' + what:34s}{s[src][k]:12{form}}{o[src][k]:12{form}}")
    lines.append(f"KS minus true maximum at the {name} (relative): "
                 + ", ".join(f"{v:.2e}" for v in o["ks_minus_true_relative"]))
    lines.append(f"objective recomputed with metrics.band_rms: {o['objective_check_dB']:.6f} dB")
    fm = res.full_model
    if fm:
        lines += ["", "Full default model re-simulation (same seed): maxima over the observed "
                  "slab, the slab VAL at its mid-point per band and combined, dB re 1e-6 m/s^2",
                  f"{'':12s}{'slab mm':>9s}{'rail mm':>9s}{'WLR':>7s}"
                  + "".join(f"{b:>8g}Hz" for b in pr.bands) + f"{'comb dB':>9s}{'safe':>6s}"]
        for n, r in fm["runs"].items():
            safe = r["complete"] and all(c["ok"] for c in r["safety"])
            n = name if n == "optimum" else n
            lines.append(f"{n:12s}{r['max_slab_mm']:9.3f}{r['max_rail_mm']:9.3f}"
                         f"{r['wheel_load_reduction']:7.3f}"
                         + "".join(f"{r['VAL_bands_dB'][str(b)]:10.2f}" for b in pr.bands)
                         + f"{r['VAL_combined_dB']:9.2f}{'yes' if safe else 'NO':>6s}")
        ro = fm["runs"]["optimum"]
        for c in fm["runs"]:
            if c != "optimum":
                lines.append(f"{name} vs {c}: combined {'/'.join(f'{b:g}' for b in pr.bands)} "
                             f"Hz slab VAL {ro[f'VAL_combined_change_vs_{c}_dB']:+.2f} dB")
    return "\n".join(lines)
