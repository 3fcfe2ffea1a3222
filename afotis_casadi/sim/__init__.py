"""Closed-loop simulation: the step and its compiled rollout, results, metrics, batch evaluation and Monte Carlo.
"""
