"""The paper's campaign: its claims and verdicts, the report and its figures, the re-tuning of the shipped sets.
"""
