"""The plant and its world: names, parameters, vehicles, the symbolic plant, motors, references, disturbances,
the control loop's sampling, delay and noise, and the scenarios (the pipeline's first layer; no module here
imports a later one).
"""
