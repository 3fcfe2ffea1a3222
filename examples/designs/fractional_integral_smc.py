"""Adaptive fractional integral SMC: ``s = ė + λ1 e + λ2 I^β[tanh(e/δ)]`` with an adaptive switching gain.

A design written only against afotis-casadi's public API (not registered in the package). ``I^β`` of the
design's own signal ``tanh(e/δ)`` is ``ctx.fractional(-β, ·)``: a fractional integral realised as the
toolkit's operators are (exact integrator, then an Oustaloup section; derivations/02), with β a tunable
gain — so the order needs ``integer_part=-1``. The saturated error bounds what the integral accumulates
during large transients. Fly it with
``afotis simulate --controller examples/designs/fractional_integral_smc.py:make``.
"""
import casadi as ca

from afotis_casadi import POSITIVE, UNIT_OPEN, AdaptiveGain, CascadeController, Design, GainSpec, ReachingLaw, Surface

DELTA = {"pos": 0.5, "att": 0.2}  # width δ of the saturated error (m, rad)


class FractionalIntegralSurface(Surface):
    """``s = ė + λ1 e + λ2 I^β[tanh(e/δ)]``."""
    name = "fractional-integral"
    gains = (GainSpec("lam1", **POSITIVE, doc="λ1"), GainSpec("lam2", **POSITIVE, doc="λ2"),
             GainSpec("beta", **UNIT_OPEN, doc="order β of the fractional integral"))

    def __init__(self, delta):
        self.delta = delta

    def expression(self, ctx, k, mem):
        y = ctx.fractional(-k["beta"], ca.tanh(ctx.e / self.delta), name="Ibeta_tanh_e", integer_part=-1)
        return ctx.edot + k["lam1"] * ctx.e + k["lam2"] * y, {}

    def latex(self):
        return r"s = \dot e + \lambda_1 e + \lambda_2 I^{\beta}\left[\tanh(e/\delta)\right]"


def make():
    design = lambda loop: Design(FractionalIntegralSurface(DELTA[loop]), ReachingLaw("sat", linear=True, adaptive=True),
                                 AdaptiveGain(dead_zone=0.05, k_max="limits"))
    defaults = {"lam1_pos": 2.0, "lam2_pos": 1.0, "beta_pos": 0.5, "eps_pos": 0.05, "ks_pos": 1.0, "gamma_a_pos": 1.0,
                "lam1_att": 15.0, "lam2_att": 10.0, "beta_att": 0.5, "eps_att": 0.05, "ks_att": 5.0,
                "gamma_a_att": 0.5}
    return CascadeController("fractional-integral-asmc", design("pos"), design("att"), defaults,
                             description="adaptive fractional integral SMC, s = ė + λ1 e + λ2 I^β[tanh(e/δ)] "
                                         "(examples/designs)")
