import math

import numpy as np
import pytest

from afotis_casadi.errors import ReferenceError_
from afotis_casadi.model import references

EPS = 1e-9


@pytest.mark.parametrize("name, tol", [("R155", 1e-9), ("LAND", 1e-12),
                                       # The reconstruction writes L80's landing as e^{−0.2t + 8.944}: the rounded
                                       # constant leaves a 6e-4 m step in z at t = 40
                                       ("L80", 1e-3)])
def test_position_continuous_at_breakpoints(name, tol):
    ref = references.builtin(name)
    assert ref.breaks
    for tb in ref.breaks:
        before, _, _ = ref.evaluate([tb - EPS])
        after, _, _ = ref.evaluate([tb])
        assert np.allclose(before[0, :3], after[0, :3], atol=tol + 1e-7), (name, tb)


def test_l80_gap_is_the_rounded_constant():
    ref = references.l80()
    before, _, _ = ref.evaluate([40 - 1e-12])
    after, _, _ = ref.evaluate([40.0])
    assert math.isclose(after[0, 2] - before[0, 2], math.exp(0.944) - (1 + math.pi / 2), abs_tol=1e-9)


@pytest.mark.parametrize("name", ["R155", "L80", "LAND"])
def test_derivatives_match_finite_differences(name):
    ref = references.builtin(name)
    rng = np.random.default_rng(0)
    t = rng.uniform(0, ref.duration, 300)
    # stay away from breakpoints
    t = np.array([tt for tt in t if min(abs(tt - b) for b in ref.breaks) > 1e-3])
    dt = 1e-5
    r_p, rd_p, _ = ref.evaluate(t + dt)
    r_m, rd_m, _ = ref.evaluate(t - dt)
    _, rd, rdd = ref.evaluate(t)
    assert np.allclose((r_p - r_m) / (2 * dt), rd, atol=1e-6)
    assert np.allclose((rd_p - rd_m) / (2 * dt), rdd, atol=1e-6)


def test_r155_psi_jumps_are_the_tabulated_ones():
    ref = references.r155()
    r, _, _ = ref.evaluate([79.99, 80.0, 89.99, 90.0])
    assert np.allclose(r[:, 3], [0.5, 1.0, 1.0, 0.0])


def test_r155_starts_on_ground_below_start():
    ref = references.r155()
    assert np.allclose(ref.x0, [0.5, 0, 0] + [0] * 9)
    r, _, _ = ref.evaluate([0.0])
    assert np.allclose(r[0], [0.5, 0, 1, 0.5])


def test_land_profile():
    ref = references.land()
    r, rd, _ = ref.evaluate([0, 4.9, 5 + 4 * math.log(2), 40])
    assert np.allclose(r[:, 2], [2, 2, 0.02 + 0.99, 0.02 + 1.98 * math.exp(-0.25 * 35)])
    assert np.allclose(ref.x0[:3], [0, 0, 2])


def test_waypoints_interpolate_and_hold():
    ref = references.waypoints([dict(t=1, x=0, y=0, z=1), dict(t=3, x=2, y=-2, z=2, psi=1.0)])
    r, rd, rdd = ref.evaluate([0, 1, 2, 3, 10])
    assert np.allclose(r[:, 0], [0, 0, 1, 2, 2])
    assert np.allclose(r[:, 1], [0, 0, -1, -2, -2])
    assert np.allclose(r[:, 3], [0, 0, 0.5, 1, 1])
    assert np.allclose(rd[2], [1, -1, 0.5, 0.5])
    assert np.allclose(rdd, 0)
    assert ref.duration == 3.0


@pytest.mark.parametrize("points, needle", [
    ([dict(t=0, x=0, y=0, z=1), dict(t=0, x=1, y=0, z=1)], "waypoint times must increase: waypoint 1 has t = 0"),
    ([dict(t=0, x=0, y=0, z=1), dict(t=1, x=1, y=0)], "missing key 'z'"),
    ([dict(t=0, x=0, y=0, z=1), dict(t=1, x=1, y=0, z=1, w=2)], "unknown key 'w'"),
    ([dict(t=0, x=0, y=0, z=1), dict(t=1, x=float("nan"), y=0, z=1)], "x must be a finite number"),
    ([dict(t=0, x=0, y=0, z=1)], "at least 2"),
])
def test_bad_waypoints(points, needle):
    with pytest.raises(ReferenceError_) as exc:
        references.waypoints(points)
    assert needle in str(exc.value)


def test_waypoint_toml(tmp_path):
    f = tmp_path / "path.toml"
    f.write_text("[[waypoint]]\nt = 0\nx = 0\ny = 0\nz = 1\n\n[[waypoint]]\nt = 4\nx = 4\ny = 0\nz = 1\n")
    ref = references.from_toml(f)
    r, _, _ = ref.evaluate([2.0])
    assert np.allclose(r[0], [2, 0, 1, 0])
    f.write_text("[[waypoint]\nt = 0\n")
    with pytest.raises(ReferenceError_, match="malformed TOML"):
        references.from_toml(f)


def test_unknown_builtin():
    with pytest.raises(ReferenceError_, match="unknown reference 'R999'"):
        references.builtin("R999")


def test_agile_defaults_are_agile_and_fast_variant_scales_step_and_speed():
    """agile() at step 1, speed 1 is AGILE bit for bit; AGILE_FAST's step goes to (1.6, 0.8, 1.8) and its
    circle runs at 1.6 m/s with 1.6² m/s² of centripetal acceleration on the same 1 m circle."""
    t = np.linspace(0, 28, 2801)
    base, fast = references.builtin("AGILE"), references.builtin("AGILE_FAST")
    for a, b in zip(base.evaluate(t), references.agile().evaluate(t)):
        assert np.array_equal(a, b)
    r, rd, rdd = fast.evaluate([5.0, 12.0, 20.0])
    assert np.allclose(r[0], [1.6, 0.8, 1.8, 0.0])
    assert np.allclose(np.linalg.norm(rd[1:, :2], axis=1), 1.6)
    assert np.allclose(np.linalg.norm(rdd[1:, :2], axis=1), 1.6 ** 2)
    assert np.allclose(np.linalg.norm(r[1:, :2], axis=1), 1.0)
    # the circle ends where the hover after it starts: no jump at 10 + 4π
    tc = 10 + 4 * math.pi
    before, _, _ = fast.evaluate([tc - 1e-9])
    after, _, _ = fast.evaluate([tc])
    assert np.allclose(before[0, :3], after[0, :3], atol=1e-7)
