"""README.md and docs/: links that resolve, nothing outside the repository, a short front page,
and the performance page's renderer (runtime/bench.py) on a synthetic bench report."""
from __future__ import annotations

import re
import unicodedata
from pathlib import Path

import pytest

from fstdyn.runtime import bench

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)


def _text(page: Path) -> str:
    """The page without its fenced code blocks (their brackets are code, not links)."""
    return FENCE.sub("", page.read_text(encoding="utf-8"))


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"`|\*\*|\*", "", heading.strip()).lower()
    kept = "".join(c for c in text if c in " -_" or unicodedata.category(c)[0] in "LN")
    return kept.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for line in _text(page).splitlines():
        m = re.match(r"#{1,6}\s+(.*)", line)
        if not m:
            continue
        s = slug(m.group(1))
        n = seen.get(s, 0)
        seen[s] = n + 1
        out.add(s if n == 0 else f"{s}-{n}")
    return out


def links(page: Path) -> list[str]:
    return LINK.findall(_text(page))


def test_slug_follows_github():
    assert slug("Where the paper disagrees with itself") == "where-the-paper-disagrees-with-itself"
    assert slug("`fstdyn simulate` and `fstdyn compare`") == "fstdyn-simulate-and-fstdyn-compare"
    assert slug("The QZS isolator (Eqs. 1–8 and 14)") == "the-qzs-isolator-eqs-18-and-14"
    assert slug("`fstdyn --version`") == "fstdyn---version"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_relative_link_resolves(page):
    bad = []
    for target in links(page):
        if re.match(r"[a-z]+:", target):              # http:, https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            bad.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(f"{target}: no such heading")
        elif not dest.is_relative_to(ROOT):
            bad.append(f"{target}: outside the repository")
    assert not bad, f"{page.name}: " + "; ".join(bad)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_nothing_points_outside_the_repository(page):
    text = page.read_text(encoding="utf-8")
    for pattern in (r"DESIGN\.md", r"/work\b", r"shared/", r"\bissues?\s+#?\d+"):
        assert not re.search(pattern, text, re.I), f"{page.name}: {pattern}"


def test_readme_is_a_front_page():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 220
    first_screen = "\n".join(text.splitlines()[:45])
    assert "make run" in first_screen and "make test" in first_screen
    images = [t for t in LINK.findall(text) if t.endswith(".png")]
    assert images, "the README shows a figure"
    for img in images:
        assert (ROOT / img).stat().st_size < 200_000, img


def test_docs_pages_exist_and_are_linked_from_the_readme():
    readme = links(ROOT / "README.md")
    for name in ("user-guide.md", "model.md", "validation.md", "performance.md", "integrators.md"):
        assert (ROOT / "docs" / name).is_file(), name
        assert any(t.split("#")[0] == f"docs/{name}" for t in readme), name


# ------------------------------------------------------------------ the performance page
def _acc(force, slab, val):
    return {"max_wheel_force_rel": force, "max_slab_rel": slab, "VAL_max_dB": val}


def synthetic_report() -> dict:
    """A bench report shaped as runtime/bench.py writes it, with made-up, distinctive numbers."""
    row = {"rail_modes": 96, "half_wavelength_m": 0.75, "zhai_dt": 3.5e-5, "duration_s": 1.0,
           "reference": {"method": "zhai", "dt": 3.5e-5 / 8},
           "zhai": {"wall_per_simulated_s": 4.321, "accuracy_vs_reference": _acc(1e-4, 1e-5, 0.01)},
           "idas": {"wall_per_simulated_s": 1.234, "accuracy_vs_reference": _acc(0.0042, 0.0007, 0.37)}}
    twice = {**row, "duration_s": 6.5, "reference": {"method": "zhai", "dt": 1.75e-5},
             "zhai": {**row["zhai"], "wall_per_simulated_s_repeats": [4.2, 4.321, 4.4],
                      "stats": {"nsteps": 185714, "nfevals": 185714}},
             "idas": {**row["idas"], "wall_per_simulated_s_repeats": [1.2, 1.234, 1.3],
                      "stats": {"nsteps": 31415, "nfevals": 62830}},
             "ratio_explicit_over_idas": 4.321 / 1.234}
    report = {
        "machine": {"python": "3.11.7", "machine": "x86_64", "cpu_count": 7},
        "date": "2031-02-03",
        "default_run_case4": {
            "model": {"rail_modes": 48, "n_states": 321}, "duration_s": 6.5,
            "reference": {"method": "zhai", "dt": 1.25e-5},
            "integrators": {
                "zhai": {"options": {"dt": 1e-4}, "wall_per_simulated_s": 0.777,
                         "stats": {"nsteps": 65000, "nfevals": 65000},
                         "accuracy_vs_reference": _acc(0.0013, 0.00002, 0.0061)},
                "idas": {"options": {"rtol": 1e-4}, "wall_per_simulated_s": 1.5612, "setup_s": 0.4,
                         "stats": {"nsteps": 43699, "nfevals": 71116},
                         "accuracy_vs_reference": _acc(0.00029, 0.00005, 0.017)}},
            "ratios_explicit_over_implicit": {"idas": 0.777 / 1.5612}},
        "newton_matrix_age": {"h_s": 1.49e-4, "order": 4, "by_age": [
            {"age_ms": 0.0, "radius": 1e-14, "radius_contact_rows_and_columns_fresh": 9e-15},
            {"age_ms": 5.0, "radius": 0.1213, "radius_contact_rows_and_columns_fresh": 2e-6}]},
        "twice_the_rail_modes_full_run": twice,
        "rail_modes_scan": [row],
        "peak_memory_MB": 1234.0, "bench_wall_s": 567.0,
    }
    report["targets"] = bench.targets(report)
    return report


def _row(md: str, first_cell: str) -> list[str]:
    for line in md.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and cells[0].startswith(first_cell):
            return cells
    raise AssertionError(f"no table row starting with {first_cell!r}")


def test_performance_page_holds_the_reports_numbers():
    md = bench.performance_markdown(synthetic_report(), "bench.json")
    assert md.startswith(bench.GENERATED)
    assert "2031-02-03" in md and "7-core" in md and "`bench.json`" in md
    zhai = _row(md, "Zhai, explicit, dt = 1e-4 s")
    assert zhai[1] == "0.78 s" and zhai[4] == "65,000" and zhai[6] == "0.13 %"
    idas = _row(md, "IDAS, BDF + modified Newton, sparse LU, rtol 1e-4")
    assert idas[1:7] == ["1.56 s", "0.50", "0.4 s", "43,699", "71,116", "0.029 %"]
    assert idas[8] == "0.017 dB"
    assert _row(md, "5 ms")[1:] == ["0.121", "2e-06"]
    assert _row(md.split("## Twice")[1], "IDAS")[2] == "1.20, 1.23, 1.30"
    scan = _row(md.split("## Rail-mode scan")[1], "96")
    assert scan[1:6] == ["0.750 m", "3.5e-5 s", "4.32 s", "1.23 s", "0.42 % / 0.07 % / 0.37 dB"]
    assert "1234 MB" in md and "567 s" in md
    target = _row(md, "twice the rail modes, whole run")
    assert target[1] == f"{4.321 / 1.234:.3f}" and target[3] == "yes"


def test_performance_page_of_a_partial_report():
    """Sections the report lacks are left out; missing numbers are shown as —."""
    report = synthetic_report()
    for key in ("newton_matrix_age", "twice_the_rail_modes_full_run", "rail_modes_scan",
                "targets", "peak_memory_MB", "bench_wall_s"):
        del report[key]
    del report["default_run_case4"]["integrators"]["idas"]["stats"]
    md = bench.performance_markdown(report)
    assert "## Twice" not in md and "## Rail-mode scan" not in md and "## Targets" not in md
    assert _row(md, "IDAS")[4:6] == ["—", "—"]


def test_bench_renders_an_existing_report_without_running(tmp_path):
    import json
    src, out = tmp_path / "bench.json", tmp_path / "docs" / "performance.md"
    src.write_text(json.dumps(synthetic_report()))
    assert bench.main(["--from", str(src), "--markdown", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == bench.performance_markdown(synthetic_report(), str(src))
    with pytest.raises(SystemExit):
        bench.main(["--from", str(src)])              # --from alone has nothing to write


def test_shipped_performance_page_is_rendered():
    text = (ROOT / "docs" / "performance.md").read_text(encoding="utf-8")
    assert text.startswith(bench.GENERATED)
