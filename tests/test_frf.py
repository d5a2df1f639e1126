"""The loaded track's frequency response (`fstdyn frf`, fstdyn.frf): the modal form against a
direct solve, resolved peaks, a closed form for a slab on linear springs, and the nonlinear
model in the time domain under a small harmonic force."""
from __future__ import annotations

import math

import numpy as np
import pytest

import fstdyn
from fstdyn.generated.spec import ModelSpec, RailSpec, SlabSpec, TrainSpec
from fstdyn.generator import beams
from fstdyn.runtime.case.run import parameter_values
from fstdyn.runtime.cli import main
from fstdyn.runtime.core import frf, linear, metrics
from fstdyn.runtime.core.model import Model


@pytest.fixture(scope="module")
def loaded():
    """Case 4 (QZS) on the reduced model, the train standing over the observed slab."""
    case = fstdyn.Case.table4("case4").reduced()
    model = Model.load(case.config.spec)
    op = linear.operating_point(model, parameter_values(case.config))
    return model, op, frf.state_space(model, op), frf.state_space(model, op, reference=True)


def test_modal_form_matches_a_direct_solve(loaded):
    _, _, fst, ref = loaded
    for ss in (fst, ref):
        for f in (2.0, 9.9, 47.0, 180.0):
            H, D = ss.response([f])[0], ss.direct(f)
            assert np.max(np.abs(H - D)) <= 1e-8 * np.max(np.abs(D))


def test_the_grid_resolves_the_peaks(loaded):
    """Four times the points everywhere changes no band level by more than 0.01 dB."""
    _, _, fst, ref = loaded
    bands = metrics.third_octave_bands(1, 200)
    levels = []
    for per_band, per_mode in ((60, 41), (240, 161)):
        f = frf.frequency_grid([fst, ref], per_band=per_band, per_mode=per_mode)
        levels.append(frf.band_mean_square(f, np.abs(fst.response(f)) ** 2, bands))
    assert np.max(np.abs(frf.db(levels[1] / levels[0]))) < 0.01


def test_static_limit_and_insertion_loss(loaded):
    """At low frequency every newton on the rail reaches the invert on both tracks (IL -> 0);
    far above the slab resonance the floating slab isolates (IL > 20 dB)."""
    _, _, fst, ref = loaded
    o = fst.outputs.index("invert_all")
    i = fst.inputs.index("force")
    f = np.array([0.05, 100.0])
    H, Hr = fst.response(f)[:, o, i], ref.response(f)[:, o, i]
    assert abs(H[0]) == pytest.approx(1.0, abs=0.02) and abs(Hr[0]) == pytest.approx(1.0, abs=0.02)
    assert 20 * math.log10(abs(Hr[1]) / abs(H[1])) > 20


def slab_alone_response(vals, spec, K_iso, f):
    """A free-free slab on its isolators (stiffness K_iso, dampers C_v) under a force at its
    mid-point, assembled from the beam shapes of generator/beams.py: (mid displacement / N,
    force into the invert / N) at frequencies f."""
    sl = spec.slab
    M_s = vals["rho_s"] * vals["w_s"] * vals["t_s"] * sl.length
    I_s = vals["w_s"] * vals["t_s"] ** 3 / 12
    Sg = beams.slab_shapes(sl.n_bending, sl.length, np.asarray(sl.isolator_positions))
    X = beams.slab_shapes(sl.n_bending, sl.length, np.array([sl.length / 2]))[0]
    n = Sg.shape[1]
    K_n = np.diag(np.asarray(beams.slab_modal_stiffness(sl.n_bending, vals["E_s"], I_s,
                                                         sl.length), float).ravel()[:n])
    w = 2 * np.pi * np.atleast_1d(f)[:, None, None]
    k = K_iso + 1j * w * vals["Cv"]                               # per isolator, (nf, 1, 1)
    S = K_n + k * (Sg.T @ Sg) - w ** 2 * M_s * np.eye(n)
    u = np.linalg.solve(S, np.broadcast_to(X[:, None], S.shape[:2] + (1,)))[..., 0]
    return u @ X, k[:, 0, 0] * (u @ Sg.T).sum(axis=1)


def _check_against_closed_form(case, closed_form):
    model = Model.load(case.config.spec)
    vals = parameter_values(case.config)
    op = linear.operating_point(model, vals, load_factor=0.0)
    ss = frf.state_space(model, op, inputs=("slab",))
    bands = metrics.third_octave_bands(1, 200)
    f = frf.frequency_grid([ss])
    H = ss.response(f)[:, :, 0]
    K0 = vals["Kv"] * (1 + vals["alpha"] * (1 - 1 / vals["l_hat"]))
    z, F = closed_form(vals, case.config.spec, K0, f)
    # band levels: the closed form's mean over a uniform grid of 4001 points per band
    fine = np.concatenate([np.linspace(a, b, 4001) for a, b in zip(bands.lower, bands.upper)])
    fine_z, fine_F = closed_form(vals, case.config.spec, K0, fine)
    for got, want, dense in ((H[:, ss.outputs.index("slab")], z, fine_z),
                             (H[:, ss.outputs.index("invert_observed")], F, fine_F)):
        assert np.max(np.abs(20 * np.log10(np.abs(got) / np.abs(want)))) < 0.1
        want_ms = np.array([np.mean(np.abs(r) ** 2) for r in np.split(dense, len(bands))])
        got_ms = frf.band_mean_square(f, np.abs(got) ** 2, bands)
        assert np.max(np.abs(frf.db(got_ms / want_ms))) < 0.1


@pytest.mark.parametrize("name", ["case1", "case4"])
def test_slab_on_linear_springs_matches_its_closed_form(name):
    """The rail all but cut from the slabs (1e-6 N/m fasteners, no damping), the empty track:
    the observed slab is a free-free beam on its isolators at K(0) (within 0.1 dB)."""
    # zeta_r: the cut-off rail's own modes damped, else a grid point on one of their poles
    # shows the 1e-6 coupling as a spike (the shipped rail has no modal damping)
    case = fstdyn.Case.table4(name).reduced().with_parameters(K_f=1e-6, C_f=0.0, zeta_r=0.01)
    _check_against_closed_form(case, slab_alone_response)


def rigid_slab_response(vals, spec, K_iso, f):
    """One rigid slab on n linear springs and dampers: 1 / (n K - M w^2 + i w n C_v)."""
    n = len(spec.slab.isolator_positions)
    M_s = vals["rho_s"] * vals["w_s"] * vals["t_s"] * spec.slab.length
    w = 2 * np.pi * np.atleast_1d(f)
    z = 1.0 / (n * K_iso - M_s * w ** 2 + 1j * w * n * vals["Cv"])
    return z, (n * K_iso + 1j * w * n * vals["Cv"]) * z


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:rail.n_modes = .* resolves:UserWarning")
def test_rigid_slab_on_linear_springs_matches_the_single_mass_closed_form():
    """A track of rigid slabs (no bending modes) under no car, the rail cut from them: the
    observed slab is one mass on linear springs, within 0.1 dB of the closed form."""
    spec = {"rail": {"n_modes": 20}, "slab": {"n_slabs": 3, "n_bending": 0},
            "train": {"n_cars": 0, "n_moving_loads": 1}}
    case = fstdyn.Case.table4("case1").with_model(tables=spec).with_parameters(K_f=1e-6, C_f=0.0, zeta_r=0.01)
    _check_against_closed_form(case, rigid_slab_response)


@pytest.mark.parametrize("band_hz", [pytest.param(b, marks=pytest.mark.slow) if b != 10.0 else b
                                     for b in (5.0, 8.0, 10.0, 12.5, 16.0, 25.0, 40.0, 63.0)])
def test_time_domain_nonlinear_model_agrees_at_small_amplitude(loaded, band_hz):
    """The nonlinear model (QZS case 4, reduced, the train standing over the slab) under a
    1 kN harmonic force on the rail at the band's centre frequency: started at the linear
    steady state, run 1.5 s to settle (any error of the linear prediction shows as a transient
    that the fit over the last whole periods sees), the response amplitudes of the rail and of
    the observed slab's force into the invert within 1 dB of the frequency response."""
    model, op, fst, _ = loaded
    f = float(10 ** (round(10 * math.log10(band_hz)) / 10))
    F0 = 1e3
    st = fst.lin.states
    b = np.zeros(model.n_x)
    b[st] = fst.B[:, fst.inputs.index("force")]
    x0 = op.x.copy()
    x0[st] += frf.steady_state(fst, f, F0)
    t, out = frf.harmonic_run(model, op, b, F0, f, 1.5, x0=x0)
    H = fst.response([f])[0][:, fst.inputs.index("force")]
    mid = model.layout.slab_points.index(3.0)
    periods = max(2, int(0.5 * f))
    for name, y in (("rail", out["Z_r"][:, mid]), ("invert_observed", out["F_iso_total"][:, 0])):
        amp = frf.harmonic_amplitude(t, y, f, periods)
        assert abs(20 * math.log10(amp / (abs(H[fst.outputs.index(name)]) * F0))) < 1.0, name


def test_frf_command_writes_spectra_bands_and_provenance(tmp_path, capsys):
    spec = tmp_path / "reduced.toml"
    spec.write_text("[model.rail]\nn_modes = 130\n[model.slab]\nn_slabs = 13\n"
                    "[model.train]\nn_cars = 1\n")
    rc = main(["frf", "case1", "--spec", str(spec), "--f-min", "5", "--f-max", "80",
               "--no-plots", "--quiet", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "reference track: slabs held to the invert" in out
    folder = next((tmp_path / "frf_case1").glob("*/bands.csv")).parent
    rows = (folder / "bands.csv").read_text().splitlines()
    assert len(rows) == 1 + 13 and "insertion loss invert_all/force [dB]" in rows[0]
    assert (folder / "spectra.csv").is_file() and (folder / "provenance.json").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("name, theta", [("case4", (15e6, 0.8, 0.6)), ("case1", (10e6, 0.0, 0.6))])
def test_transmitted_force_objective_gradient_matches_central_differences(name, theta):
    """The frequency-domain design objective (force into the invert, 5-80 Hz, at the loaded
    operating point): its exact gradient against central differences of whole evaluations
    (static solve, linearisation, response) on the same grid, relative error <= 1e-4."""
    from fstdyn.runtime.optimize.frequency import TransmittedForce
    case = fstdyn.Case.table4(name).reduced()
    obj = TransmittedForce(Model.load(case.config.spec), parameter_values(case.config))
    th = np.array(theta)
    e = obj.evaluate(th, gradient=True)
    for j, h in enumerate((1e2, 1e-5, 1e-5)):
        up, down = th.copy(), th.copy()
        up[j] += h
        down[j] -= h
        fd = (obj.evaluate(up).value_dB - obj.evaluate(down).value_dB) / (2 * h)
        assert abs(e.gradient[j] - fd) <= 1e-4 * max(abs(fd), 1e-3 / np.array([1e7, 1, 1])[j]), j


def test_insertion_loss_is_per_band_and_a_wrong_name_is_one_line_naming_the_choices():
    r = fstdyn.frf(fstdyn.Case.table4("case4").reduced(), f_min_hz=5, f_max_hz=40)
    il = r.insertion_loss("invert_all", "force")
    assert il.shape == r.bands.centre.shape and np.all(np.isfinite(il))
    with pytest.raises(fstdyn.InputError, match=r"output = 'invert_al'.*'invert_all'"):
        r.insertion_loss("invert_al")
    with pytest.raises(fstdyn.InputError, match=r"input = 'forse'.*'force', 'roughness'"):
        r.insertion_loss_spectrum("invert_all", "forse")
