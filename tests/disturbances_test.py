import numpy as np
import pytest

from afotis_casadi.errors import ParameterError
from afotis_casadi.model import disturbances as D
from afotis_casadi.model.params import NOMINAL


@pytest.mark.parametrize("w20", [5.0, 15.0])
def test_dryden_rms_matches_sigma_and_is_independent_of_h(w20):
    sigma, _ = D.dryden_scales(w20, 2.0)
    rms = {}
    for h in (0.01, 0.002):
        t = np.arange(0, 20000, h)
        v = D.dryden(t, np.random.default_rng(7), w20)
        rms[h] = np.sqrt(np.mean(v ** 2, axis=0))
        assert np.all(np.abs(rms[h] / sigma - 1) < 0.10), (h, rms[h], sigma)
    assert np.all(np.abs(rms[0.01] / rms[0.002] - 1) < 0.10)


def test_dryden_scales_low_altitude_formulas():
    sigma, L = D.dryden_scales(10.0, 100 * D.FT)  # h = 100 ft
    k = 0.177 + 0.000823 * 100
    assert np.isclose(sigma[2], 1.0) and np.isclose(sigma[0], 1.0 / k ** 0.4)
    assert np.isclose(L[2], 100 * D.FT) and np.isclose(L[0], 100 / k ** 1.2 * D.FT)
    # below the 10 ft validity floor the scales are those of 10 ft
    assert np.allclose(D.dryden_scales(10.0, 0.5)[1], D.dryden_scales(10.0, 10 * D.FT)[1])


def test_wind_like_windows():
    t = np.linspace(0, 155, 15501)
    always = D.wind_like(t)
    gusty = D.wind_like(t, D.R155_WINDOWS)
    inside_x = ((t >= 10) & (t <= 30)) | ((t >= 90) & (t <= 110))
    assert np.all(gusty[~inside_x, 0] == 0)
    assert np.allclose(gusty[inside_x, 0], always[inside_x, 0])
    assert np.allclose(gusty[:, 2:], always[:, 2:])  # z and attitude always on
    assert np.abs(always[:, 0]).max() <= 0.8 + 0.4 + 0.08 + 0.056


def test_drag_variation_is_piecewise_constant_and_bounded():
    t = np.arange(0, 30, 0.001)
    s = D.drag_variation(t, np.random.default_rng(1))
    assert np.all((s >= 0.5) & (s <= 1.5))
    assert np.all(s[:, [3, 4]] == 1)
    for k in range(6):
        block = s[(t >= 5 * k) & (t < 5 * (k + 1))]
        assert np.all(block == block[0])
    assert not np.allclose(s[0], s[-1])


def test_seeded_and_streams_independent():
    t = np.arange(0, 20, 0.01)
    a = D.Disturbances(drag_variation=True, parametric=0.3, seed=5).realise(t, NOMINAL)
    b = D.Disturbances(drag_variation=True, parametric=0.3, seed=5, dryden_w20=5.0).realise(t, NOMINAL)
    c = D.Disturbances(drag_variation=True, parametric=0.3, seed=6).realise(t, NOMINAL)
    assert np.array_equal(a[2], b[2]) and a[3] == b[3]  # switching Dryden on changes no other draw
    assert not np.array_equal(a[2], c[2]) and a[3] != c[3]


def test_parametric_within_thirty_percent():
    for seed in range(20):
        p = D.parametric(NOMINAL, np.random.default_rng(seed), 0.3)
        for name in ("m", "Ix", "Iy", "Iz"):
            assert 0.7 - 1e-12 <= getattr(p, name) / getattr(NOMINAL, name) <= 1.3 + 1e-12
        assert p.K1 == NOMINAL.K1 and p.l == NOMINAL.l


@pytest.mark.parametrize("kw, needle", [(dict(seed=-1), "seed"), (dict(parametric=1.5), "parametric"),
                                        (dict(dryden_cw=-1.0), "c_w")])
def test_bad_disturbance_settings(kw, needle):
    with pytest.raises(ParameterError, match=needle):
        D.Disturbances(**kw)
