"""The actuators' edge (derivations/01, "Allocation", "Anti-windup"): figures per vehicle, scenario and controller.

Flies each case ``vehicle:scenario:controller`` (seed 0, the vehicle's shipped set, the preset's default moments)
and prints Σ position IAE (m·s), ψ IAE (rad·s), the torque chattering index (/s), the share of the flight with a
rotor command at its bound (%, from the commands through the vehicle's force mixer), the STEP's overshoot (m)
and the YAW90's overshoot (°), with the time-optimal ψ IAE of a 90° step beside it: ``θ^1.5/√(U4_max/I_z)`` of an
ideal actuator, and the least through the rotors' lag (:func:`yaw_bound`).

Run: ``python bench/actuator_edge.py [--cases crazyflie-loaded:STEP:afotismc,...] [--gain NAME=VALUE ...]
[--json F]``; ``--tree PATH`` flies the package found at PATH instead (a worktree of another commit).
"""
import argparse
import json
import math
import sys

DEFAULT_CASES = ",".join(
    [f"{v}:{s}:{c}" for v in ("crazyflie-loaded", "crazyflie", "hummingbird") for s in ("STEP", "YAW90")
     for c in ("afotismc", "fotismc")]
    + [f"{v}:S5:{c}" for v in ("crazyflie", "hummingbird") for c in ("smc", "fogsmc", "fotismc", "afotismc")]
    + [f"paper:S1:{c}" for c in ("smc", "fogsmc", "fotismc", "afotismc")])


def rotor_range(params):
    """One rotor's thrust range (N), from the vehicle's rotor fields (also on a tree without the property)."""
    if getattr(params, "omega_max", None) is None:
        return None
    if hasattr(params, "rotor_thrust_range"):
        return params.rotor_thrust_range
    return params.b * params.omega_min ** 2, params.b * params.omega_max ** 2


def at_limit_share(res, params, moments):
    """The share (%) of the steps with a rotor command within 0.1 % of a bound (``None``: an ideal actuator)."""
    import numpy as np

    from afotis_casadi.model.params import rotor_geometry
    rng = rotor_range(params)
    if rng is None:
        return None
    pos, spin = rotor_geometry(params.config, params.l)
    F = np.vstack([np.ones(4), pos[:, 1], -pos[:, 0], params.d / params.b * spin])
    f = np.linalg.solve(F, res.U.T).T
    tol = 1e-3 * rng[1]
    return 100 * float(np.mean(np.any((f <= rng[0] + tol) | (f >= rng[1] - tol), axis=1)))


def fly(case, extra):
    """The figures of one case (a dict), or its divergence."""
    import numpy as np

    from afotis_casadi.control import controllers
    from afotis_casadi.model import scenarios, vehicles
    from afotis_casadi.sim import metrics, simulate
    veh, scen, name = case.split(":")
    params = vehicles.params(veh)
    ctrl = controllers.get(name, vehicle=veh)  # its own set, else its [about] gains' preset's
    ctrl.defaults = {**ctrl.defaults, **extra}
    sc = scenarios.get(scen)
    moments = vehicles.default_moments(veh)
    sim = simulate.Simulator.for_scenario(ctrl, sc, params=params, moments=moments, jit=True)
    try:
        res = sim.run(disturbances=sc.with_seed(0))
    except Exception as exc:  # a divergence is a figure here
        return {"diverged": str(exc)[:80]}
    m = metrics.RunMetrics.of(res)
    row = {"iae_pos": m.iae_position, "iae_psi": m.IAE["psi"], "chatter": m.torque_chattering,
           "at_limit_pct": at_limit_share(res, params, moments)}
    after = res.t > 1.0
    if scen == "STEP":
        row["overshoot_m"] = float(max(np.max(res["x"][after] - 0.5), np.max(res["z"][after] - 1.5), 0))
    if scen == "YAW90":
        row["psi_overshoot_deg"] = float(max(np.degrees(np.max(res["psi"][after]) - math.pi / 2), 0))
        row["psi_iae_time_optimal"] = (math.pi / 2) ** 1.5 / math.sqrt(params.lim.U4_max / params.Iz)
        tau = params.tau_m if getattr(params, "omega_max", None) is not None else 0.0
        row["psi_iae_with_lag"] = yaw_bound(params.Iz, params.lim.U4_max, tau, sc.loop.control_period)
    return row


def yaw_bound(Iz, U, tau, h, theta=math.pi / 2, T=3.0):
    """The least ψ IAE of a ``theta`` yaw step without overshoot when the yaw moment ``|u| ≤ U`` reaches the
    airframe through the rotors' first-order lag ``tau`` (0: none), the command held over each period ``h``:
    ``min Σ h (θ − ψ_k)`` s.t. ``m⁺ = m + (1 − e^{−h/τ})(u − m)``, ``ṙ = m/I_z``, ``ψ ≤ θ``, by IPOPT (CasADi's Opti).
    Without the lag it is the bang-bang bound ``θ^1.5/√(U/I_z)`` to O(h)."""
    import casadi as ca
    n = int(round(T / h))
    opti = ca.Opti()
    psi, r, m, u = opti.variable(n + 1), opti.variable(n + 1), opti.variable(n + 1), opti.variable(n)
    a = -math.expm1(-h / tau) if tau > 0 else 1.0
    opti.subject_to([psi[0] == 0, r[0] == 0, m[0] == 0])
    # exact over a period for a held moment (r, ψ by the trapezoid of the moment's end values)
    opti.subject_to(m[1:] == m[:-1] + a * (u - m[:-1]))
    opti.subject_to(r[1:] == r[:-1] + h / (2 * Iz) * (m[1:] + m[:-1]))
    opti.subject_to(psi[1:] == psi[:-1] + h / 2 * (r[1:] + r[:-1]))
    opti.subject_to(opti.bounded(-U, u, U))
    opti.subject_to(psi <= theta)
    cost = h * ca.sum1(theta - psi[1:])
    opti.minimize(cost)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "max_iter": 3000})
    return float(opti.solve().value(cost))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=DEFAULT_CASES)
    ap.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--tree", help="fly the afotis_casadi package at this path")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    if args.tree:
        sys.path.insert(0, args.tree)
    extra = {k: float(v) for k, v in (g.split("=", 1) for g in args.gain)}
    out = {}
    print(f"{'case':34s} {'ΣIAE pos':>9s} {'IAE ψ':>7s} {'chatter':>8s} {'at limit %':>10s} {'overshoot':>10s} "
          f"{'ψ bound':>8s} {'with lag':>8s}")
    for case in args.cases.split(","):
        row = out[case] = fly(case, extra)
        if "diverged" in row:
            print(f"{case:34s} {row['diverged']}", flush=True)
            continue
        over = row.get("overshoot_m", row.get("psi_overshoot_deg"))
        lim = "-" if row["at_limit_pct"] is None else f"{row['at_limit_pct']:.2f}"
        bounds = f" {row['psi_iae_time_optimal']:8.4f} {row['psi_iae_with_lag']:8.4f}" if "psi_iae_with_lag" in row else ""
        print(f"{case:34s} {row['iae_pos']:9.4f} {row['iae_psi']:7.4f} {row['chatter']:8.3f} {lim:>10s} "
              f"{'' if over is None else f'{over:10.3f}':>10s}{bounds}", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
