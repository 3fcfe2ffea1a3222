"""Cross-check on an independent simulator: the *generated C* controller flown on rotorpy (derivations/01).

For each vehicle (Crazyflie 2.x, AscTec Hummingbird at rotorpy's own parameters, rotor dynamics and
aerodynamics on) and each case (hover-to-waypoint steps of 0.3, 1 and 2 m, circles of 1 m at 0.5, 1 and
2 m/s, a figure-eight; see ``CASES``), this flies

* each requested controller as generated C (``afotis codegen``, double, the vehicle's shipped gains and the
  S5 control period), loaded through its public C API (``afotis_ctrl_init`` / ``afotis_ctrl_step``) by ctypes;
* rotorpy's SE3Control on the same case, as the anchor;

both through rotorpy's ``cmd_ctbm`` input (collective thrust + body moments, rotorpy's own allocation and
rotor-speed limits), and prints per run: IAE of x, y, z (m·s), the largest position error, divergence, the
chattering index of each torque (total variation per second in units of the vehicle's torque limit),
the fraction of time each torque is at that limit and, for an adaptive law, the largest k̂ and the fraction
of steps with a k̂ at its projection cap (read from the generated controller's memory).

State mapping (rotorpy → afotis): position and world velocity as they are; the scalar-last quaternion →
ZYX Euler angles ``(φ, θ, ψ)`` (the plant's ``R = Rz(ψ) Ry(θ) Rx(φ)``); body rates ω → Euler-angle rates
``[φ̇, θ̇, ψ̇] = W(φ, θ) ω``, ``W = [[1, sφ tθ, cφ tθ], [0, cφ, −sφ], [0, sφ/cθ, cφ/cθ]]``. The controllers are
generated with ``moments="body"`` (the real vehicles' default): their ``U2, U3, U4`` are the rigid-body moments
of ``plant.body_moments``, sent as rotorpy's ``cmd_moment``. ``--moments euler`` sends derivations/01's Euler-axis
torques as body moments instead (what the Labbadi model assumes, and what the first cross-check did).

Run: ``python bench/peer_rotorpy.py [--vehicles crazyflie,hummingbird] [--controllers afotismc,fotismc]
[--gain-set ga|hand] [--moments body|euler] [--json F] [--gain NAME=VALUE ...]`` (needs ``pip install -e '.[bench]'``).
"""
import argparse
import json
import math
import os
import platform
import sys
import tempfile
import time

import numpy as np

from afotis_casadi import codegen
from afotis_casadi.cli.common import parse_gains
from afotis_casadi.control import controllers
from afotis_casadi.model import scenarios, vehicles

DIVERGED_ERROR = 5.0  # m of position error, or a tilt beyond 80°, ends a run as diverged


def euler_state(state):
    """rotorpy state dict → the 12-vector ``[x, y, z, φ, θ, ψ, ẋ, ẏ, ż, φ̇, θ̇, ψ̇]``."""
    from scipy.spatial.transform import Rotation
    psi, theta, phi = Rotation.from_quat(state["q"]).as_euler("ZYX")
    sp, cp, tt, ct = math.sin(phi), math.cos(phi), math.tan(theta), math.cos(theta)
    W = np.array([[1, sp * tt, cp * tt], [0, cp, -sp], [0, sp / ct, cp / ct]])
    return np.concatenate([state["x"], [phi, theta, psi], state["v"], W @ state["w"]])


def _step(size):
    goal = np.array([size, size / 2, 1.0 + min(size, 1.0) / 2, 0.0])
    return lambda t: (goal, np.zeros(4), np.zeros(4))


def _circle(speed, R=1.0):
    w = speed / R  # circle of R at z = 1 m, starting on (R, 0, 1)

    def ref(t):
        r = np.array([R * math.cos(w * t), R * math.sin(w * t), 1.0, 0.0])
        rd = np.array([-R * w * math.sin(w * t), R * w * math.cos(w * t), 0.0, 0.0])
        rdd = np.array([-R * w * w * math.cos(w * t), -R * w * w * math.sin(w * t), 0.0, 0.0])
        return r, rd, rdd
    return ref


def _figure_eight(w=0.8):
    def ref(t):  # (sin ωt, sin(2ωt)/2, 1)
        r = np.array([math.sin(w * t), 0.5 * math.sin(2 * w * t), 1.0, 0.0])
        rd = np.array([w * math.cos(w * t), w * math.cos(2 * w * t), 0.0, 0.0])
        rdd = np.array([-w * w * math.sin(w * t), -2 * w * w * math.sin(2 * w * t), 0.0, 0.0])
        return r, rd, rdd
    return ref


#: case → (start position, duration, reference t ↦ (r, ṙ, r̈) of [x_d, y_d, z_d, ψ_d]). "step" and "circle"
#: are the original two (1 m at 1 m/s); the others are held out from every tuning (derivations/08).
CASES = {"step": (np.array([0.0, 0.0, 1.0]), 8.0, _step(1.0)),
         "step-0.3": (np.array([0.0, 0.0, 1.0]), 6.0, _step(0.3)),
         "step-2": (np.array([0.0, 0.0, 1.0]), 10.0, _step(2.0)),
         "circle": (np.array([1.0, 0.0, 1.0]), 4 * math.pi, _circle(1.0)),
         "circle-0.5": (np.array([1.0, 0.0, 1.0]), 4 * math.pi / 0.5, _circle(0.5)),
         "circle-2": (np.array([1.0, 0.0, 1.0]), 4 * math.pi / 2, _circle(2.0)),
         "figure-eight": (np.array([0.0, 0.0, 1.0]), 4 * math.pi / 0.8, _figure_eight(0.8))}


def case_reference(case, t):
    """``(r, ṙ, r̈)`` of ``[x_d, y_d, z_d, ψ_d]`` of ``case`` at time t."""
    return CASES[case][2](t)


def _khat_slices(compiled, caps):
    """``[(memory slice, caps)]`` of the adaptive gains k̂ in a generated controller's memory."""
    out, at = [], 0
    for name, size in compiled.meta["memory_layout"]:
        chans = {"khat_pos": ("x", "y", "z"), "khat_att": ("phi", "theta", "psi")}.get(name)
        if chans and any(c in caps for c in chans):
            out.append((slice(at, at + size), np.array([caps.get(c, np.inf) for c in chans])))
        at += size
    return out


def fly(vehicle_name, quad_params, case, dt, controller=None, caps=None):
    """One run on rotorpy; ``controller`` is a :class:`codegen.CompiledController` or None (SE3Control).
    ``caps`` (``CascadeController.khat_caps``) makes the run also return ``{"max", "at_cap"}`` of its k̂:
    the largest value and the fraction of steps with a k̂ at its projection cap (else ``None``)."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.vehicles.multirotor import Multirotor
    start, T, _ = CASES[case]
    omega_h = math.sqrt(quad_params["mass"] * 9.81 / (4 * quad_params["k_eta"]))
    state = {"x": start.copy(), "v": np.zeros(3), "q": np.array([0, 0, 0, 1.0]), "w": np.zeros(3),
             "wind": np.zeros(3), "rotor_speeds": np.full(4, omega_h)}
    vehicle = Multirotor(quad_params, initial_state=state, control_abstraction="cmd_ctbm")
    se3 = SE3Control(quad_params) if controller is None else None
    if controller is not None:
        controller.init()
    n = int(round(T / dt))
    err, U = np.zeros((n, 3)), np.zeros((n, 4))
    diverged = None
    watch = _khat_slices(controller, caps) if controller is not None and caps else []
    kmax, at_cap = 0.0, 0
    for k in range(n):
        t = k * dt
        r, rd, rdd = case_reference(case, t)
        if controller is None:
            flat = {"x": r[:3], "x_dot": rd[:3], "x_ddot": rdd[:3], "x_dddot": np.zeros(3), "x_ddddot": np.zeros(3),
                    "yaw": r[3], "yaw_dot": rd[3], "yaw_ddot": rdd[3]}
            u = se3.update(t, state, flat)
            U[k] = [u["cmd_thrust"], *u["cmd_moment"]]
        else:
            U[k], _ = controller.step(euler_state(state), np.concatenate([r, rd, rdd]))
            if watch:
                mem = controller.memory
                kmax = max(kmax, *(float(mem[sl].max()) for sl, _ in watch))
                at_cap += any(np.any(mem[sl] >= (1 - 1e-6) * cap) for sl, cap in watch)
        err[k] = state["x"] - r[:3]
        state = vehicle.step(state, {"cmd_thrust": U[k, 0], "cmd_moment": U[k, 1:]}, dt)
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (state["q"][0] ** 2 + state["q"][1] ** 2)))))
        if not np.all(np.isfinite(state["x"])) or np.linalg.norm(state["x"] - r[:3]) > DIVERGED_ERROR or tilt > 80:
            diverged = f"t = {t + dt:.2f} s"
            err, U = err[:k + 1], U[:k + 1]
            break
    khat = {"max": kmax, "at_cap": at_cap / U.shape[0]} if watch else None
    return err, U, diverged, khat


def summarise(err, U, dt, u_max, diverged, khat=None):
    T = U.shape[0] * dt
    tv = np.sum(np.abs(np.diff(U, axis=0)), axis=0)
    return {"IAE": dict(zip("xyz", (np.sum(np.abs(err), axis=0) * dt).tolist())),
            "IAE_pos": float(np.sum(np.abs(err)) * dt),
            "max_error": float(np.max(np.linalg.norm(err, axis=1))),
            "diverged": diverged,
            "chattering": dict(zip(("U2", "U3", "U4"), (tv[1:] / (T * u_max[1:])).tolist())),
            "saturation": dict(zip(("U2", "U3", "U4"),
                                   (np.abs(U[:, 1:]) >= (1 - 1e-6) * u_max[1:]).mean(axis=0).tolist())),
            "khat": khat}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vehicles", default="crazyflie,hummingbird")
    ap.add_argument("--controllers", default="afotismc,fotismc")
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of {', '.join(CASES)}")
    ap.add_argument("--gain-set", default="ga", choices=["ga", "hand"])
    ap.add_argument("--moments", default="body", choices=["body", "euler"],
                    help="generate the controllers with rigid-body moments (default) or Euler-axis torques")
    ap.add_argument("--real", default="double", choices=["double", "float"],
                    help="the generated C's real type (float: what an M4F flies)")
    ap.add_argument("--json", help="also write the table as JSON to this file")
    ap.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE",
                    help="a gain override applied to every controller flown (repeatable)")
    args = ap.parse_args(argv)
    overrides = parse_gains(args.gain)
    try:
        import rotorpy.vehicles.crazyflie_params as cf
        import rotorpy.vehicles.hummingbird_params as hb
    except ImportError:
        sys.exit("rotorpy is not installed: pip install -e '.[bench]'")
    rotorpy_params = {"crazyflie": cf.quad_params, "hummingbird": hb.quad_params}
    dt = scenarios.get("S5").loop.control_period
    rows = []
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}; "
          f"control and rotorpy step {dt * 1e3:g} ms; {args.moments} moments")
    with tempfile.TemporaryDirectory(prefix="afotis-peer-") as tmp:
        for vname in args.vehicles.split(","):
            params = vehicles.params(vname)
            u_max = params.u_max()
            qp = rotorpy_params[vname]
            flyers = [("se3", None, "rotorpy SE3Control", None)]
            for cname in args.controllers.split(","):
                ctrl = controllers.get(cname, tuned=args.gain_set, vehicle=vname)
                gains = ctrl.gains({k: v for k, v in overrides.items() if k in ctrl.gain_names})
                folder = codegen.generate(ctrl, os.path.join(tmp, f"{vname}-{cname}"), gains=gains, params=params, h=dt,
                                          moments=args.moments, real=args.real)
                flyers.append((cname, codegen.CompiledController(folder), ctrl.provenance.get("source"),
                               ctrl.khat_caps(params)))
            for case in args.cases.split(","):
                for name, compiled, source, caps in flyers:
                    t0 = time.perf_counter()
                    err, U, div, khat = fly(vname, qp, case, dt, compiled, caps)
                    row = {"vehicle": vname, "case": case, "controller": name, "gains": source,
                           **summarise(err, U, dt, u_max, div, khat), "wall_s": time.perf_counter() - t0}
                    rows.append(row)
                    print(f"{vname:<11} {case:<12} {name:<9} IAE x {row['IAE']['x']:7.3f} y {row['IAE']['y']:7.3f} "
                          f"z {row['IAE']['z']:7.3f} | max err {row['max_error']:6.3f} m | chatter/s "
                          + " ".join(f"{row['chattering'][u]:7.3f}" for u in ("U2", "U3", "U4"))
                          + " | at limit " + " ".join(f"{row['saturation'][u] * 100:5.1f}%" for u in ("U2", "U3", "U4"))
                          + (f" | k̂ max {khat['max']:.3g}, at cap {100 * khat['at_cap']:.2f}%" if khat else "")
                          + f" | {'DIVERGED ' + div if div else 'ok'}", flush=True)
    print("\nverdict (per vehicle × case: position IAE vs SE3, chattering ≤ 1 /s on every torque, no divergence, "
          "k̂ never at its cap):")
    ok_all = True
    for vname in args.vehicles.split(","):
        for case in args.cases.split(","):
            se3 = next(r for r in rows if r["vehicle"] == vname and r["case"] == case and r["controller"] == "se3")
            for r in rows:
                if r["vehicle"] != vname or r["case"] != case or r["controller"] == "se3":
                    continue
                ok = (r["diverged"] is None and r["IAE_pos"] <= se3["IAE_pos"]
                      and max(r["chattering"].values()) <= 1.0 and not (r["khat"] and r["khat"]["at_cap"] > 0))
                ok_all &= ok
                print(f"  {vname:<11} {case:<12} {r['controller']:<9} IAE {r['IAE_pos']:7.3f} vs SE3 {se3['IAE_pos']:7.3f}, "
                      f"max chatter {max(r['chattering'].values()):6.3f} /s, "
                      f"{'diverged' if r['diverged'] else 'flies'} -> {'PASS' if ok else 'FAIL'}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0 if ok_all else 1


if __name__ == "__main__":
    raise SystemExit(main())
