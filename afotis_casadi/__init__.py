"""afotis-casadi: fractional-order sliding-mode control of quadrotors on CasADi graphs."""
__version__ = "0.1.0"
