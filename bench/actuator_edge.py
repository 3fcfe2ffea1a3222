"""WIP (issue 43): figures per vehicle:scenario:controller with the afotis_casadi at argv[1]; argv[2] the cases (actuator_edge_cases.txt), argv[3] a JSON path. Seed 0, shipped sets, the vehicle's default moments."""
import sys, json, time, math
sys.path.insert(0, sys.argv[1])
import numpy as np
from afotis_casadi.control import controllers
from afotis_casadi.model import scenarios, vehicles
from afotis_casadi.sim import simulate, metrics

out = {}
for case in sys.argv[2].split(","):
    veh, scen, name = case.split(":")
    params = vehicles.params(veh)
    gv = vehicles.gain_source(veh) if hasattr(vehicles, "gain_source") else veh
    if veh == "crazyflie-loaded" and not hasattr(vehicles, "gain_source"):
        gv = "crazyflie"
    ctrl = controllers.get(name, vehicle=gv)
    sc = scenarios.get(scen)
    moments = vehicles.default_moments(gv)
    sim = simulate.Simulator.for_scenario(ctrl, sc, params=params, moments=moments, jit=True)
    try:
        res = sim.run(disturbances=sc.with_seed(0))
    except Exception as exc:
        out[case] = {"diverged": str(exc)[:90]}
        print(case, out[case], flush=True)
        continue
    m = metrics.RunMetrics.of(res)
    row = {"iae_pos": m.iae_position, "chatter": m.torque_chattering, "iae_psi": m.IAE["psi"]}
    rng = getattr(params, "rotor_thrust_range", None) if hasattr(params, "rotor_thrust_range") else (
        None if params.omega_max is None else (params.b * params.omega_min ** 2, params.b * params.omega_max ** 2))
    if rng is not None:
        U = res.U
        if moments == "euler":
            from afotis_casadi.model import plant
            import casadi as ca
        from afotis_casadi.model.params import rotor_geometry
        pos, spin = rotor_geometry(params.config, params.l)
        F = np.vstack([np.ones(4), pos[:, 1], -pos[:, 0], params.d / params.b * spin])
        f = np.linalg.solve(F, U.T).T
        lo, hi = rng
        tol = 1e-3 * hi
        row["at_limit_pct"] = 100 * float(np.mean(np.any((f <= lo + tol) | (f >= hi - tol), axis=1)))
    t = res.t
    if scen == "STEP":
        after = t > 1.0
        row["overshoot"] = float(max(np.max(res["x"][after] - 0.5), np.max(res["z"][after] - 1.5), 0))
    if scen == "YAW90":
        after = t > 1.0
        row["psi_overshoot_deg"] = float(max(np.degrees(np.max(res["psi"][after]) - math.pi / 2), 0))
    out[case] = row
    print(case, {k: round(v, 4) for k, v in row.items()}, flush=True)
json.dump(out, open(sys.argv[3], "w"), indent=1)
