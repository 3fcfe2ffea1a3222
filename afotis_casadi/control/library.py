"""The paper's controllers as declarations (derivations/03–06): conventional SMC, FOGSMC, FOTISMC and AFOTISMC, each a
:class:`~afotis_casadi.control.cascade.CascadeController` of two :class:`~afotis_casadi.design.declaration.Design`."""
from __future__ import annotations

from ..design.adaptation import AdaptiveGain
from ..design.declaration import Design
from ..design.reaching import ReachingLaw
from ..design.sensing import MeasurementFilter
from ..design.surfaces import FractionalGlobalSurface, FractionalTerminalIntegralSurface, LinearSurface
from ..model.names import ATTITUDE, CHANNELS, LOOP_SUFFIX, POSITION  # noqa: F401 (re-exported)
from ..operators.fractional import OperatorSettings
from .cascade import CascadeController


def smc(kind="sign") -> CascadeController:
    """Conventional SMC (derivations/03): ``s = ė + λe``, ``ṡ_des = −k sign(s)`` (or ``sat(s/ε)``).

    Default gains: ``k_pos = 5`` satisfies derivations/03–06's ``k ≥ ρ + η`` for S2, whose ±30 % mass gives a
    z-offset g(m_nom/m_true − 1) ∈ [−2.3, 4.2] m/s² plus 0.5 m/s² of wind (with k_pos = 1.5 a light seed
    climbs away: the law has no linear or integral term). The rest is the best of small scans on S1
    (seed 1) with the worst S2 error over 10 seeds as a check: sign — λ_pos ∈ {1, 2}, k_att ∈ {4, 8, 15},
    λ_att ∈ {15, 25}; sat — λ_pos ∈ {1, 2}, ε_pos ∈ {0.2, 0.5, 1}. The sign law's chattering (±k in the
    virtual control every step) passes through the command filter's ``ω_n²`` term into the torques, so its
    attitude loop needs a large ``k_att``: that is the conventional law's weakness, not a bug.
    """
    if kind == "sign":
        defaults = {"lam_pos": 1.0, "k_pos": 5.0, "lam_att": 25.0, "k_att": 15.0}
    else:
        defaults = {"lam_pos": 2.0, "k_pos": 5.0, "eps_pos": 0.5, "lam_att": 15.0, "k_att": 4.0, "eps_att": 0.05}
    name = "smc" if kind == "sign" else f"smc-{kind}"
    return CascadeController(name=name, position=Design(LinearSurface(), ReachingLaw(kind)),
                             attitude=Design(LinearSurface(), ReachingLaw(kind)), defaults=defaults,
                             description=f"conventional SMC, {kind} switching (derivations/03)",
                             sensing=MeasurementFilter())


def fogsmc(settings: OperatorSettings = OperatorSettings()) -> CascadeController:
    """FOGSMC (derivations/04, Labbadi et al. 2021 reconstructed): global fractional surface, sign switching.

    ``S = ė + λ D^α e − σ(0) e^{−βt}``, ``ṡ_des = −ks S − k sign(S)`` (the reconstruction's ``k1 = ks``, ``k2 = k``), so
    ``u = g⁻¹[ẍd − f − λ d/dt(D^α e) − β σ(0) e^{−βt} − ks S − k sign(S)]``.

    Defaults: the best of a 16-point scan on S1, seed 1 (α_pos {0.1, 0.3} × β_pos {1, 5} × λ_pos {2, 4} ×
    α_att {0.1, 0.5}). Small α is needed because the refined operator has a zero at s = 0: for a constant
    error ``D^α e → 0`` (the true RL operator only decays like ``t^{−α}``), so at α = 0.5 the surface has
    almost no proportional action and position errors linger (S1 seed 1: x IAE 7.5, z 26 at α_pos = 0.5
    vs 0.97 and 1.07 at α_pos = 0.1).
    """
    design = lambda: Design(FractionalGlobalSurface(settings), ReachingLaw("sign", linear=True))
    defaults = {"lam_pos": 4.0, "alpha_pos": 0.1, "beta_pos": 5.0, "k_pos": 1.5, "ks_pos": 1.0,
                "lam_att": 15.0, "alpha_att": 0.1, "beta_att": 5.0, "k_att": 4.0, "ks_att": 5.0}
    return CascadeController("fogsmc", design(), design(), defaults,
                             description=f"fractional global SMC (derivations/04); {settings.describe()}",
                             sensing=MeasurementFilter())


# Surface and reaching-law defaults shared by FOTISMC and AFOTISMC (same surface, derivations/05 and 06).
_FTIS_DEFAULTS = {"lam1_pos": 2.0, "lam2_pos": 1.0, "alpha_pos": 0.5, "gamma_pos": 0.5, "eps_pos": 0.05,
                  "ks_pos": 1.0, "lam1_att": 15.0, "lam2_att": 10.0, "alpha_att": 0.5, "gamma_att": 0.5,
                  "eps_att": 0.05, "ks_att": 5.0}


def fotismc(settings: OperatorSettings = OperatorSettings()) -> CascadeController:
    """FOTISMC (derivations/05): fractional terminal integral surface with a known switching gain.

    ``s = ė + λ1 e + λ2 D^{α−1}[sig^γ(e)]``, ``ṡ_des = −ks s − k sat(s/ε)``, ``k ≥ ρ + η``.
    """
    design = lambda: Design(FractionalTerminalIntegralSurface(settings), ReachingLaw("sat", linear=True))
    defaults = {**_FTIS_DEFAULTS, "k_pos": 1.5, "k_att": 1.0}
    return CascadeController("fotismc", design(), design(), defaults,
                             description=f"fractional terminal integral SMC, known bound (derivations/05); "
                                         f"{settings.describe()}", sensing=MeasurementFilter())


def afotismc(settings: OperatorSettings = OperatorSettings(), dead_zone=0.05, leakage=0.0,
             k0=0.0, k_max="limits") -> CascadeController:
    """AFOTISMC (derivations/06): the FOTISMC surface with an adaptive switching gain ``k̂``.

    ``k̂̇ = γa |s|`` (dead zone, leakage optional), ``k̂(0) = k0``; 12 tunable gains
    ``{λ1, λ2, α, γ, ks, γa} × {position, attitude}`` (ε is a fixed setting).

    Defaults: dead zone = ε = 0.05 (no adaptation inside the boundary layer), no leakage (k̂ is
    non-decreasing), γa = 1.0 / 0.5 (position / attitude) — the best of a 16-point scan on S1, seed 1, over
    dead zone {0, 0.05} × leakage {0, 0.1} × γa_pos {0.2, 1} × γa_att {0.5, 5}. Without the dead zone, or
    with γa_att = 5, k̂ winds up while the torques saturate (to k̂ > 100, where k̂h/ε > 2 makes the
    discrete boundary layer unstable).

    Bounded adaptation (beyond the reconstruction, derivations/06): ``k̂`` is projected onto ``[0, k̂_max]`` with
    ``k_max="limits"`` (default): per channel the largest acceleration the actuators can give it (``g tan θmax``,
    ``U1_max/m − g``, ``U_j,max/I_j``) — a larger switching gain only saturates the actuator. Unprojected, with a GA
    set of the paper's vehicle, k̂_ψ reached 12.1 on S1 (S2: 13.8) against the yaw bound 0.05/0.0084 = 5.95 rad/s².
    """
    design = lambda: Design(FractionalTerminalIntegralSurface(settings), ReachingLaw("sat", linear=True, adaptive=True),
                            AdaptiveGain(dead_zone, leakage, k0, k_max=k_max))
    defaults = {**_FTIS_DEFAULTS, "gamma_a_pos": 1.0, "gamma_a_att": 0.5}
    return CascadeController("afotismc", design(), design(), defaults,
                             description=f"adaptive fractional terminal integral SMC (derivations/06); "
                                         f"{settings.describe()}", sensing=MeasurementFilter())
