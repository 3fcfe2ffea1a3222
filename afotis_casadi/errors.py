"""Exceptions raised by afotis-casadi.

Every error a user can provoke with bad input derives from :class:`AfotisError`, so the CLI can print it as
one line and exit non-zero instead of showing a traceback.
"""


class AfotisError(Exception):
    """Base class of all user-facing errors."""


class ParameterError(AfotisError, ValueError):
    """A parameter, limit, gain or option has an invalid value (the message names it)."""


class ReferenceError_(AfotisError, ValueError):
    """A reference trajectory (built-in name or waypoint file) is invalid."""


class SimulationDiverged(AfotisError, RuntimeError):
    """The closed loop left the valid region; ``t``, ``state`` and ``value`` say when and where."""

    def __init__(self, t, state, value):
        self.t, self.state, self.value = float(t), state, float(value)
        super().__init__(f"simulation diverged at t = {self.t:.3f} s: state {state} = {self.value:.6g}")


class TuningFailed(AfotisError, RuntimeError):
    """A tuner's solver failed (e.g. IPOPT's status is an error): nothing it found is a tuned result."""


class CodegenError(AfotisError):
    """Code generation or its compilation failed."""
