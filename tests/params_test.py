import math

import numpy as np
import pytest

from afotis_casadi.errors import ParameterError
from afotis_casadi.model.params import NOMINAL, PARAM_NAMES, QuadParams


def test_nominal_table_matches_spec():
    assert (NOMINAL.m, NOMINAL.Ix, NOMINAL.Iz, NOMINAL.b, NOMINAL.d) == (0.74, 0.004, 0.0084, 2.9842e-5, 3.232e-7)
    assert math.isclose(NOMINAL.U1_max, 2 * 0.74 * 9.81)


def test_vector_round_trip():
    p = NOMINAL.replace(m=1.1, K3=0.01)
    assert QuadParams.from_vector(p.vector()) == p
    assert p.vector()[PARAM_NAMES.index("m")] == 1.1


def test_toml_missing_keys_keep_nominal(tmp_path):
    f = tmp_path / "q.toml"
    f.write_text("m = 1.2\n[limits]\nU2_max = 0.3\n")
    p = QuadParams.from_toml(f)
    assert p.m == 1.2 and p.Ix == NOMINAL.Ix and p.limits.U2_max == 0.3
    assert math.isclose(p.U1_max, 2 * 1.2 * 9.81)  # default U1_max follows the mass


@pytest.mark.parametrize("text, needle", [
    ("m = -0.5", "m must be > 0, got -0.5"),
    ("Ix = 0.0", "Ix must be > 0, got 0.0"),
    ("Iz = nan", "Iz must be finite, got nan"),
    ("K1 = -1.0", "K1 must be >= 0"),
    ("mass = 1.0", "unknown parameter 'mass'"),
    ("m = 'heavy'", "m must be a number"),
    ("[limits]\nU9_max = 1.0", "unknown limit 'U9_max'"),
    ("[limits]\ntilt_max = 2.0", "tilt_max must be < pi/2"),
    ("[limits]\nU2_max = -1.0", "U2_max must be > 0"),
    ("m = = 1", "malformed TOML"),
])
def test_bad_toml_names_field_and_value(tmp_path, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text + "\n")
    with pytest.raises(ParameterError, match=None) as exc:
        QuadParams.from_toml(f)
    assert needle in str(exc.value)
    assert "\n" not in str(exc.value).strip() or "malformed" in needle


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ParameterError, match="cannot read parameter file"):
        QuadParams.from_toml(tmp_path / "nope.toml")


def test_u_max_vector():
    assert np.allclose(NOMINAL.u_max(), [2 * 0.74 * 9.81, 0.5, 0.5, 0.05])
