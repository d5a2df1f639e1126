"""The loaded track's linearisation (`fstdyn modes`, fstdyn.modes): exact single-slab closed
forms, the physics of the load sweep, and the command."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import fstdyn
from fstdyn.runtime.cli import main
from fstdyn.runtime.core import linear
from fstdyn.runtime.core.model import Model
from fstdyn.runtime.case.run import parameter_values
from fstdyn.generator import beams


@pytest.fixture(scope="module")
def reduced():
    return fstdyn.Case.table4("case1").reduced()


def _decoupled(case):
    """The rail all but cut from the slabs (1e-6 N/m fasteners, no damping): each slab a rigid
    body on its isolators, whose bounce frequency and damping have closed forms."""
    return case.with_parameters(K_f=1e-6, C_f=0.0)


def slab_alone(vals: dict, spec, K_iso: float):
    """(M, C, K) of one free-free slab on its isolators of stiffness K_iso (N/m), assembled
    here from the beam shapes (generator/beams.py), not from the generated model."""
    sl = spec.slab
    M_s = vals["rho_s"] * vals["w_s"] * vals["t_s"] * sl.length
    I_s = vals["w_s"] * vals["t_s"] ** 3 / 12
    Sg = beams.slab_shapes(sl.n_bending, sl.length, np.asarray(sl.isolator_positions))
    K_n = np.asarray(beams.slab_modal_stiffness(sl.n_bending, vals["E_s"], I_s, sl.length), float)
    n = Sg.shape[1]
    return (M_s * np.eye(n), vals["Cv"] * Sg.T @ Sg,
            np.diag(K_n.ravel()[:n]) + K_iso * Sg.T @ Sg)


@pytest.mark.parametrize("name", ["case1", "case4"])
def test_empty_slab_on_its_isolators_matches_the_slab_alone(reduced, name):
    """The rail all but cut from the slabs: each slab is a free-free beam on its isolators at
    K(0), whose modes follow from a 5 x 5 eigenproblem assembled independently."""
    case = _decoupled(fstdyn.Case.table4(name).reduced())
    model = Model.load(case.config.spec)
    vals = parameter_values(case.config)
    op = linear.operating_point(model, vals, load_factor=0.0)
    m = linear.modes(linear.linearise(model, op))
    Kv, a, lh = vals["Kv"], vals["alpha"], vals["l_hat"]
    K0 = Kv * (1 + a * (1 - 1 / lh))                    # Eq. 5 at x = 0, closed form
    M, C, K = slab_alone(vals, case.config.spec, K0)
    n = M.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-K / M[0, 0], -C / M[0, 0]]])
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    f_ref, z_ref = np.sort(np.abs(lam)) / (2 * np.pi), (-lam.real / np.abs(lam))[np.argsort(np.abs(lam))]
    # the identical slabs share these frequencies: every mode in which the observed slab moves
    # is one of the slab-alone modes
    moving = np.flatnonzero(m.share("observed") > 1e-6)
    for i in moving:
        k = int(np.argmin(np.abs(f_ref - m.f_hz[i])))
        assert m.f_hz[i] == pytest.approx(f_ref[k], rel=1e-8)
        assert m.zeta[i] == pytest.approx(z_ref[k], rel=1e-6)
    # its lowest, the bounce, is close to (not at: the isolators couple bounce and bending)
    # the single-mass Eq. 5 frequency
    f5 = math.sqrt(5 * K0 / M[0, 0]) / (2 * math.pi)
    assert linear.single_mass_frequency(model, op) == pytest.approx(f5, rel=1e-12)
    assert f_ref[0] == pytest.approx(f5, rel=1e-3) and f_ref[0] < f5
    assert np.allclose(m.energy.sum(axis=0), 1.0)


def test_load_sweep_steel_spring_is_load_independent_and_qzs_stiffens(reduced):
    steel_r = fstdyn.modes_vs_load([reduced], load_factors=[0.0, 0.5, 1.5])["case1"]
    qzs_r = fstdyn.modes_vs_load([fstdyn.Case.table4("case4").reduced()],
                                 load_factors=[0.5, 1.5])["case4"]
    steel = [r.fundamental["f [Hz]"] for r in steel_r]
    qzs = [r.fundamental["f [Hz]"] for r in qzs_r]
    # a linear isolator: once the wheels are on the rail, the load does not change the modes
    assert abs(steel[2] - steel[1]) < 1e-3 * steel[1]
    # the wheelsets' mass on the slab lowers the loaded frequency below the empty track's
    assert steel[1] < steel[0]
    # the QZS isolator stiffens under load: its slab mode and its Eq. 5 frequency rise with it
    assert qzs[0] < qzs[1] and qzs_r[0].eq5_hz < qzs_r[1].eq5_hz
    assert steel_r[1].eq5_hz == pytest.approx(math.sqrt(5e7 / 12000) / (2 * math.pi), rel=1e-9)


def test_modes_command_prints_the_paper_value_and_writes_the_sweep(tmp_path, capsys, reduced):
    spec = tmp_path / "reduced.toml"
    spec.write_text("[model.rail]\nn_modes = 130\n[model.slab]\nn_slabs = 13\n"
                    "[model.train]\nn_cars = 1\n")
    rc = main(["modes", "case1", "--spec", str(spec), "--loads", "0,1", "--no-plots",
               "--quiet", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0
    assert "the paper prints 10.0 Hz" in out and "Eq. 5" in out
    folder = next((tmp_path / "modes_case1").glob("*/frequency_vs_load.csv")).parent
    rows = (folder / "frequency_vs_load.csv").read_text().splitlines()
    assert len(rows) == 3 and (folder / "provenance.json").is_file()
    # --reduced is that model: the same tables, and the model named in the stage line
    rc = main(["modes", "case1", "--reduced", "--loads", "0,1", "--no-plots",
               "--out", str(tmp_path / "r")])
    reduced_out = capsys.readouterr()
    assert rc == 0 and reduced_out.out.split("results in")[0] == out.split("results in")[0]
    assert "1 car(s), 13 slabs, 130 rail modes" in reduced_out.err


def test_modes_command_refuses_a_bad_load_in_one_line(capsys):
    assert main(["modes", "case1", "--load", "-1", "--loads", "none", "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--load = -1" in err


def test_modes_at_two_operating_points_are_two_folders_and_a_bad_x_front_is_one_line(
        tmp_path, capsys):
    import json
    folders = []
    for load in ("0.5", "1"):
        assert main(["modes", "case4", "--reduced", "--load", load, "--loads", "none",
                     "--no-plots", "--quiet", "--out", str(tmp_path)]) == 0
        folders.append(capsys.readouterr().out.split("results in ")[-1].strip().rstrip("/"))
    assert folders[0] != folders[1]
    prov = json.loads((Path(folders[0]) / "provenance.json").read_text())
    assert prov["operating_points"]["case4"]["load_factor"] == 0.5
    for x in ("nan", "1e6", "-5"):
        assert main(["modes", "case4", "--reduced", "--x-front", x, "--loads", "none",
                     "--quiet"]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "--x-front = " in err and "18.2-78.0 m" in err
