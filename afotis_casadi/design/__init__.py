"""The pieces a law is declared from — gains, a channel's symbols, surfaces, reaching laws, adaptive gains,
measurement filters — the derivation engine that turns a :class:`~afotis_casadi.design.declaration.Design`
into a law, and the text/LaTeX rendering of its graphs.
"""
