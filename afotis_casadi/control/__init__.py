"""Controllers: the cascade of a position and an attitude design, the paper's controllers, and the registry
(shipped tuned gains, users' designs).
"""
