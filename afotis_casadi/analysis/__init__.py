"""Looking at a law and its flights: derivation reports, Lyapunov checks, figures.
"""
