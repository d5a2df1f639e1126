"""The bench's right-hand-side section (runtime/bench.py) on a synthetic record: flop counts of
the rail–slab products, the targets judged, the section rendered."""
from fstdyn.runtime import bench


def test_product_flops_dense_and_slab_by_slab():
    # dense: A v and A^T w, 430 × 215 each, a multiply and an add per entry
    assert bench.rail_slab_product_flops(430, 43, 5, factored=False) == 4 * 430 * 215
    # slab by slab, 43 slabs (odd: no halving): spread 2 × 2 × 2 N c; the transform folded
    # over the 21 slab pairs, both ways: two halves of 44 rows × 22 columns (a multiply and an
    # add each) per slab mode, and the pairs' 21 sums and 21 differences
    assert bench.rail_slab_product_flops(430, 43, 5, factored=True) == \
        8 * 430 * 5 + 2 * (2 * 2 * 44 * 22 * 5 + 2 * 21 * 5)
    # doubling the track at the same density: the factored count grows about twofold
    f43, f86 = (bench.rail_slab_product_flops(10 * S, S, 5, True) for S in (43, 86))
    assert 1.9 < f86 / f43 < 2.3


def _record(dense, t43, t86, t172):
    models = {}
    for key, S, us in (("dense", 43, dense), ("43", 43, t43), ("86", 86, t86), ("172", 172, t172)):
        flops = bench.rail_slab_product_flops(10 * S, S, 5, key != "dense")
        models[key] = {"slabs": S, "rail_modes": 10 * S, "us_per_call": us, "product_flops": flops,
                       "rail_products": "dense" if key == "dense" else "factored",
                       "product_flop_rate": flops / (us * 1e-6), "product_share_of_peak": None}
    return {"rounds": 3, "load_average": [1.0, 1.0, 1.0], "models": models,
            "dense_over_factored_default": dense / t43,
            "along_the_track": {"x2": t86 / t43, "x4": t172 / t43}}


def _rhs_targets(record):
    return {k: v for k, v in bench.issue_targets({"right_hand_side": record}).items()
            if k.startswith("rhs_")}


def test_rhs_targets_and_section():
    good = _rhs_targets(_record(120.0, 55.0, 110.0, 240.0))
    assert all(t["met"] for t in good.values()) and len(good) == 3
    bad = _rhs_targets(_record(90.0, 55.0, 150.0, 400.0))
    assert not any(t["met"] for t in bad.values()) and len(bad) == 3
    assert _rhs_targets({"dense_over_factored_default": 2.5, "along_the_track": {}}).keys() == \
        {"rhs_factored_over_dense"}
    page = bench.performance_markdown({"right_hand_side": _record(120.0, 55.0, 110.0, 240.0),
                                       "targets": good})
    assert "## Right-hand side" in page and "172 slabs, 1720 modes, factored" in page
    assert "right-hand side, 172 slabs and 1720 modes / 43 slabs" in page
