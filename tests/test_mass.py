import numpy as np
import pytest
from pydantic import ValidationError

from fieldsize.mass import MassModel
from fieldsize.types import Measurements


def test_seed_002_worked_example():
    # Seed 002: the average fruit, 101 mm long and 81 mm wide, weighs 278 g with M = 0.42 L W^2.
    model = MassModel(k=0.42, length="height")
    assert model.mass_g(np.array([101.0]), np.array([81.0]))[0] == pytest.approx(278.3, abs=0.1)


def test_length_axis_and_nan_sizes():
    m = Measurements(np.zeros((2, 3)), height_mm=[50.0, np.nan], width_mm=[100.0, 60.0])
    tall = MassModel(k=1.0, length="height").apply(m)
    wide = MassModel(k=1.0, length="width").apply(m)
    assert tall.mass_g[0] == pytest.approx(5.0 * 10.0**2)
    assert wide.mass_g[0] == pytest.approx(10.0 * 5.0**2)
    assert np.isnan(tall.mass_g[1])


def test_bad_coefficients_are_rejected():
    with pytest.raises(ValidationError):
        MassModel(k=0)
    with pytest.raises(ValidationError):
        MassModel(k=0.4, length="depth")
