"""Model spec validation: clear messages naming the field and its value."""
from __future__ import annotations

from dataclasses import replace

import pytest

from fstdyn.generated.spec import ModelSpec, RunSpec, SpecError, from_dict, validate, validate_run


def test_default_spec_is_the_default_run():
    s = ModelSpec()
    assert validate(s) == []
    assert s.rail_length == pytest.approx(258.0)
    assert s.n_fasteners == 430 and s.modes_needed() == 430
    assert s.train_span() == pytest.approx(86.6)
    validate_run(s, RunSpec())


@pytest.mark.parametrize("d, match", [
    ({"rail": {"n_modes": 0}}, r"rail.n_modes = 0"),
    ({"slab": {"length": -6.0}}, r"slab.length = -6.0"),
    ({"slab": {"isolator_positions": [0.5, 6.5]}}, r"isolator_positions\[1\] = 6.5 m: outside the slab"),
    ({"train": {"wheelbase": 20.0}}, r"wheelbase = 20.0 m"),
    ({"train": {"n_cars": 0}}, r"nothing loads the track"),
    ({"contact": "rigid"}, r"contact = 'rigid'"),
    ({"rail": {"modes": 3}}, r"unknown field 'rail.modes'"),
    ({"tunnel": {}}, r"unknown spec section 'tunnel'"),
])
def test_bad_specs_are_refused_with_the_field_named(d, match):
    with pytest.raises(SpecError, match=match):
        validate(from_dict(d))


def test_too_few_rail_modes_warns_with_the_number_needed():
    notes = validate(replace(ModelSpec(), rail=replace(ModelSpec().rail, n_modes=200)))
    assert any("430 modes are needed" in n for n in notes)


def test_wheels_leaving_the_rail_are_refused():
    with pytest.raises(SpecError, match="wheels leave the modelled rail"):
        validate_run(ModelSpec(), RunSpec(duration=8.0))
    with pytest.raises(SpecError, match="wheels leave the modelled rail"):
        validate_run(ModelSpec(), RunSpec(x_front0=50.0))
