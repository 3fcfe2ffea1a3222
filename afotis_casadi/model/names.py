"""The names every layer shares: channels, loops, plant states and inputs (plain Python, no CasADi).

The loops of the cascade (derivations/01 of the paper's reconstruction, derivations/01) control the position
channels ``x, y, z`` and the attitude channels ``φ, θ, ψ``; their gains carry the suffix ``_pos`` or
``_att``. The plant's state is ``[x, y, z, φ, θ, ψ, ẋ, ẏ, ż, φ̇, θ̇, ψ̇]`` (Euler-angle rates) and its
inputs ``U1`` (thrust) and ``U2…U4`` (roll, pitch and yaw torques). Metrics, reports and figures read only
these names, so they import no symbolic layer.
"""

POSITION = ("x", "y", "z")
ATTITUDE = ("phi", "theta", "psi")
CHANNELS = POSITION + ATTITUDE
LOOP_SUFFIX = {"position": "pos", "attitude": "att"}

STATE_NAMES = ("x", "y", "z", "phi", "theta", "psi", "dx", "dy", "dz", "dphi", "dtheta", "dpsi")
INPUT_NAMES = ("U1", "U2", "U3", "U4")
DIST_NAMES = ("dx", "dy", "dz", "dphi", "dtheta", "dpsi")
