import numpy as np
import pytest

from afotis_casadi.operators import fractional as F
from afotis_casadi.operators import frequency

# derivations/02 measured targets: (method, N, design band, judged band, max dB, max deg[, inner dB, inner deg])
TARGETS = [("oustaloup", 2, (0.02, 50.0), (0.02, 50.0), 1.31, 22.6),
           ("refined", 2, (0.02, 50.0), (0.02, 50.0), 0.49, 4.85),
           ("oustaloup", 5, (0.002, 500.0), (0.02, 50.0), 0.018, 2.77)]


@pytest.mark.parametrize("method, N, band, judge, max_db, max_deg", TARGETS)
def test_spec_targets_within_5_percent(method, N, band, judge, max_db, max_deg):
    op = F.operator(0.5, method, 1e-3, N, band)
    table = frequency.error_table(op, judge, discrete=False)
    assert abs(table["full"]["mag_db"]["max"] / max_db - 1) < 0.05
    assert abs(table["full"]["phase_deg"]["max"] / max_deg - 1) < 0.05


def test_spec_inner_band_target():
    op = F.operator(0.5, "oustaloup", 1e-3, 2, (0.02, 50.0))
    inner = frequency.error_table(op, discrete=False)["inner"]
    assert inner["band"] == [0.2, 5.0]
    assert abs(inner["mag_db"]["max"] / 0.039 - 1) < 0.05 and abs(inner["phase_deg"]["max"] / 2.55 - 1) < 0.05


@pytest.mark.parametrize("method, N, band, judge, max_db, max_deg", TARGETS)
def test_tustin_at_1ms_changes_targets_by_less_than_1e_3_db(method, N, band, judge, max_db, max_deg):
    op = F.operator(0.5, method, 1e-3, N, band, discretisation="tustin")
    cont = frequency.error_table(op, judge, discrete=False)["full"]["mag_db"]["max"]
    disc = frequency.error_table(op, judge, discrete=True)["full"]["mag_db"]["max"]
    assert abs(cont - disc) <= 1e-3


@pytest.mark.parametrize("order, method, disc", [(0.5, "refined", "tustin"), (-0.5, "oustaloup", "zoh"),
                                                 (1.3, "oustaloup", "tustin"), (0.4, "gl", "tustin")])
def test_python_control_response_matches_direct_evaluation(order, method, disc):
    op = F.operator(order, method, 1e-3, memory=200, discretisation=disc)
    w = np.logspace(-2, 2.5, 40)
    r = frequency.error_response(op, w, discrete=True)
    assert np.allclose(r["H"], op.frequency_response(w), rtol=1e-8)


def test_gl_error_is_large_at_low_frequency_with_short_memory():
    # 1 s of memory cannot represent ω ≪ 1 rad/s: the table must show it (derivations/02 item 1 warning)
    short = frequency.error_table(F.operator(0.5, "gl", 1e-3, memory=1000), (0.02, 50.0))
    long = frequency.error_table(F.operator(0.5, "gl", 1e-3, memory=20000), (0.02, 50.0))
    assert short["full"]["mag_db"]["max"] > 3 * long["full"]["mag_db"]["max"]


def test_bode_plot_draws_realisation_and_ideal():
    fig = frequency.bode_plot(F.operator(0.5, "refined", 1e-3), discrete=True)
    ax = fig.axes[0]
    assert len(ax.lines) == 2
    w, ideal = ax.lines[1].get_data()
    assert np.allclose(ideal, 10 * np.log10(w))
