"""Fractional operators as stateful CasADi graphs (Grünwald–Letnikov, Oustaloup, refined Oustaloup) and their
frequency responses.
"""
