"""Integral sliding-mode control: ``s = ė + λ e + κ ∫e dt``, ``ṡ_des = −ks s − k sat(s/ε)``.

A design written only against afotis-casadi's public API (not registered in the package). The integral is
``ctx.fractional(-1, e)``: the exact integrator, whose state the toolkit keeps as controller memory. Fly it
with ``afotis simulate --controller examples/designs/integral_smc.py:make``.
"""
from afotis_casadi import POSITIVE, CascadeController, Design, GainSpec, ReachingLaw, Surface


class IntegralSurface(Surface):
    """``s = ė + λ e + κ ∫e``."""
    name = "integral"
    gains = (GainSpec("lam", **POSITIVE, doc="λ, proportional slope"),
             GainSpec("kappa", **POSITIVE, doc="κ, integral weight"))

    def expression(self, ctx, k, mem):
        integral = ctx.fractional(-1, ctx.e, name="int_e")
        return ctx.edot + k["lam"] * ctx.e + k["kappa"] * integral, {}

    def latex(self):
        return r"s = \dot e + \lambda e + \kappa \int e\,dt"


def make():
    design = lambda: Design(IntegralSurface(), ReachingLaw("sat", linear=True))
    defaults = {"lam_pos": 2.0, "kappa_pos": 0.5, "k_pos": 1.5, "eps_pos": 0.05, "ks_pos": 1.0,
                "lam_att": 15.0, "kappa_att": 5.0, "k_att": 1.0, "eps_att": 0.05, "ks_att": 5.0}
    return CascadeController("integral-smc", design(), design(), defaults,
                             description="integral SMC, s = ė + λe + κ∫e (examples/designs)")
