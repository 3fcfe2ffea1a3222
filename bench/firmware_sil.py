"""Firmware-in-the-loop: the generated Crazyflie app and the firmware's own controllers, through real structs.

Run: ``python bench/firmware_sil.py --firmware PATH [--controllers afotismc,fotismc] [--cases all] [--json F]``
(``PATH``: a bitcraze/crazyflie-firmware checkout — not on PyPI, so not in CI; needs rotorpy, the ``bench``
extra, and gcc).

What it builds: one host library per generated controller from the checkout's own sources —
``controller_pid.c`` (+ its position and attitude PIDs, ``pid.c``, ``filter.c``, ``num.c``),
``controller_mellinger.c``, ``controller_brescianini.c``, ``controller_lee.c`` and
``power_distribution_quadrotor.c``, compiled with ``-DUNIT_TEST_MODE`` as the firmware's own Python bindings
compile them — plus the generated app's adapter and controller (``afotis codegen --target crazyflie``, float,
its shipped gains, preflight on), compiled against the checkout's real ``stabilizer_types.h`` /
``controller.h``, and ``bench/firmware_sil_shim.c``.

How it flies: rotorpy's Crazyflie (its inertia, 72 ms motor lag, rotor drag) with the firmware's geometry (arm
0.046 m, yaw torque 0.0069929 m per N — ``platform_defaults_cf2.h``), at the stabilizer's 1 kHz tick. Each tick
the shim fills ``state_t`` as the Kalman estimator externalises it (degrees, legacy inverted pitch, the
quaternion, world velocity) and ``sensorData_t`` (gyro in deg/s), runs the controller with the tick, and
passes its ``control_t`` through the firmware's ``powerDistribution()`` and ``powerDistributionCap()``; the
PWM ratios are per-motor forces by the firmware's battery-compensated linear thrust model
(``force = ratio · THRUST_MAX``), and rotor speeds ``√(f/k_η)`` are rotorpy's motor commands. The setpoint
comes as the commander delivers it: updated every 10 ticks (100 Hz) with a millisecond timestamp, held in
between.

Cases (``CASES``): hover (from 0.17 m off); a position step (1, 0.5, 0.5) m; a 1 m circle at 1 m/s with velocity and
acceleration feed-forward; yaw through ±180° (170° → 190°, the state wrapping at 180°); a full-state
setpoint holding yaw 90° in its quaternion (``mode.quat`` absolute, ``mode.yaw`` off, as cflib's
``send_full_state_setpoint``); velocity setpoints (x/y velocity, z absolute, as cflib's MotionCommander);
and the supervisor's level-out (x/y disabled, roll/pitch 0, yaw rate 0, z kept) entered at 0.5 m/s. Columns: Σ position IAE
(m·s), largest position error, how far z fell below its start, how far yaw turned (yaw case) or its final
error (full-state case), and the torque chattering index — total variation per second of the body torques
the four motor forces make, in units of the vehicle's torque limits (the same basis for every controller,
whatever its output mode).
"""
from __future__ import annotations

import argparse
import ctypes
import json
import math
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
FIRMWARE_SOURCES = [
    "src/modules/src/controller/controller_pid.c", "src/modules/src/controller/position_controller_pid.c",
    "src/modules/src/controller/attitude_pid_controller.c", "src/modules/src/controller/controller_mellinger.c",
    "src/modules/src/controller/controller_brescianini.c", "src/modules/src/controller/controller_lee.c",
    "src/utils/src/pid.c", "src/utils/src/filter.c", "src/utils/src/num.c",
    "src/modules/src/power_distribution_quadrotor.c"]
FIRMWARE_INCLUDES = ["src/modules/interface", "src/modules/interface/controller", "src/hal/interface",
                     "src/utils/interface", "src/config", "src/drivers/interface", "src/platform/interface",
                     "src/utils/interface/lighthouse"]
#: the kconfig output the sources read (a CF2.1 with the firmware's defaults)
AUTOCONF = "#define CONFIG_PLATFORM_CF2 1\n#define CONFIG_ENABLE_THRUST_BAT_COMPENSATED 1\n"
FIRMWARE = {"pid": 0, "mellinger": 1, "brescianini": 2, "lee": 3}
OOT = 4
ARM, THRUST2TORQUE = 0.046, 0.0069928948992470565  # platform_defaults_cf2.h (CF2.1, 2.1+ propellers)
TICK = 1e-3
DIVERGED = 5.0  # m of position error, or a tilt beyond 80°, ends a run

ABS, VEL, OFF = 1, 2, 0


def _yaw_quat(yaw_deg):
    h = math.radians(yaw_deg) / 2
    return [0.0, 0.0, math.sin(h), math.cos(h)]


def _sp(pos=(0, 0, 1), vel=(0, 0, 0), acc=(0, 0, 0), yaw=0.0, yaw_rate=0.0, quat=None,
        modes=(ABS, ABS, ABS, OFF, OFF, ABS, OFF, 0), rp=(0.0, 0.0)):
    return (list(pos) + list(vel) + list(acc) + [rp[0], rp[1], yaw, 0.0, 0.0, yaw_rate] +
            (quat or [0.0, 0.0, 0.0, 1.0])), list(modes)


def _circle(t, R=1.0, speed=1.0):
    w = speed / R
    return _sp((R * math.cos(w * t), R * math.sin(w * t), 1.0), (-R * w * math.sin(w * t), R * w * math.cos(w * t), 0),
               (-R * w * w * math.cos(w * t), -R * w * w * math.sin(w * t), 0))


def _yaw180(t):
    yaw = 170.0 + 20.0 * min(t / 2.0, 1.0)
    return _sp(yaw=yaw, yaw_rate=10.0 if t < 2.0 else 0.0)


def _velocity(t):
    vx = 0.5 if t < 2.0 else 0.0
    return _sp(pos=(0, 0, 1), vel=(vx, 0, 0), modes=(VEL, VEL, ABS, OFF, OFF, VEL, OFF, 0))


def _level_out(t):
    if t < 1.0:
        return _sp()
    return _sp(pos=(0, 0, 1), modes=(OFF, OFF, ABS, ABS, ABS, VEL, OFF, 0))


#: name → (start position, start yaw (deg), duration (s), setpoint(t) → (floats, modes)[, start velocity])
CASES = {
    "hover": ((0.1, -0.1, 0.9), 0.0, 5.0, lambda t: _sp()),
    "step": ((0, 0, 1), 0.0, 6.0, lambda t: _sp(pos=(1.0, 0.5, 1.5))),
    "circle": ((1, 0, 1), 0.0, 2 * math.pi + 2.0, _circle),
    "yaw180": ((0, 0, 1), 170.0, 5.0, _yaw180),
    "fullstate": ((0, 0, 1), 0.0, 5.0, lambda t: _sp(yaw=0.0, quat=_yaw_quat(90.0),
                                                      modes=(ABS, ABS, ABS, OFF, OFF, OFF, ABS, 0))),
    "velocity": ((0, 0, 1), 0.0, 4.0, _velocity),
    "levelout": ((0, 0, 1), 0.0, 5.0, _level_out, (0.5, 0.0, 0.0)),  # moving when the stream stops
}


def build(firmware: Path | None, app_src: Path, out: Path, standin: Path | None = None) -> ctypes.CDLL:
    """The host library of the firmware's controllers, the app and the shim (see the module docstring).

    ``standin``: instead of a firmware checkout, the struct stand-in folder (``tests/crazyflie_standin``):
    the app alone, with the shim's copy of the firmware's force-torque mixer and cap (what CI can build).
    """
    out.mkdir(parents=True, exist_ok=True)
    srcs = [str(HERE / "firmware_sil_shim.c")]
    srcs += [str(p) for p in sorted(app_src.glob("*.c")) if not p.name.endswith("cf_app.c")]
    if standin is not None:
        inc, defs = [f"-I{standin}", f"-I{app_src}"], ["-DSIL_STANDIN"]
    else:
        gen = out / "generated"
        gen.mkdir(parents=True, exist_ok=True)
        (gen / "autoconf.h").write_text(AUTOCONF)
        inc = [f"-I{firmware / d}" for d in FIRMWARE_INCLUDES] + [f"-I{gen}", f"-I{app_src}"]
        srcs = [str(firmware / s) for s in FIRMWARE_SOURCES] + srcs
        defs = ["-DUNIT_TEST_MODE", "-DCRAZYFLIE_FW"]
    so = out / "fw_sil.so"
    cmd = ["gcc", "-O2", "-shared", "-fPIC", "-fno-strict-aliasing", "-ffp-contract=off",
           "-Wno-address-of-packed-member", *defs, *inc, *srcs, "-o", str(so), "-lm"]
    p = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if p.returncode != 0:
        raise SystemExit(f"building against {firmware or standin} failed:\n{p.stderr[-3000:]}")
    lib = ctypes.CDLL(str(so))
    F = ctypes.POINTER(ctypes.c_float)
    lib.sil_step.argtypes = [ctypes.c_int, F, F, ctypes.POINTER(ctypes.c_int), ctypes.c_uint, ctypes.c_uint, F, F]
    lib.sil_step.restype = ctypes.c_int
    lib.sil_init.argtypes = [ctypes.c_int]
    return lib


def vehicle_params(base=None):
    """rotorpy's Crazyflie (or ``base``, a dict of the same keys) with the firmware's arm and yaw-torque
    constant."""
    if base is None:
        from rotorpy.vehicles.crazyflie_params import quad_params as base
    p = dict(base)
    c = ARM / math.sqrt(2)
    p["rotor_pos"] = {"r1": np.array([c, c, 0.0]), "r2": np.array([c, -c, 0.0]),
                      "r3": np.array([-c, -c, 0.0]), "r4": np.array([-c, c, 0.0])}
    p["k_m"] = THRUST2TORQUE * p["k_eta"]
    return p


#: rotorpy rotors r1..r4 (front-left, front-right, rear-right, rear-left) are the firmware's M4, M1, M2, M3
ROTORPY_FROM_FIRMWARE = [3, 0, 1, 2]


def body_torques(f):
    """τ = (τx, τy, τz) of firmware motor forces M1..M4 (the inverse of powerDistributionForceTorque)."""
    a = 0.707106781 * ARM
    return np.array([a * (-f[0] - f[1] + f[2] + f[3]), a * (-f[0] + f[1] + f[2] - f[3]),
                     THRUST2TORQUE * (-f[0] + f[1] - f[2] + f[3])])


class RigidBody:
    """A plain quadrotor for CI (no rotorpy there): rigid body with the vehicle's mass and inertia, rotor
    speeds with a first-order lag ``tau_m`` towards the command, thrust ``k_η ω²`` and yaw moment
    ``k_m ω²`` per rotor at ``rotor_pos`` — rotorpy's model without its rotor drag — integrated by
    semi-implicit Euler at the tick. Same ``step(state, {"cmd_motor_speeds": …}, dt)`` as rotorpy's."""

    def __init__(self, params, initial_state=None, control_abstraction="cmd_motor_speeds"):
        self.p = params
        self.I = np.diag([params["Ixx"], params["Iyy"], params["Izz"]])
        self.r = np.array([params["rotor_pos"][k] for k in ("r1", "r2", "r3", "r4")])
        self.dirs = np.asarray(params["rotor_directions"], float)

    def step(self, state, control, dt):
        from scipy.spatial.transform import Rotation
        p = self.p
        w_cmd = np.clip(control["cmd_motor_speeds"], p["rotor_speed_min"], p["rotor_speed_max"])
        omega = state["rotor_speeds"] + dt / p["tau_m"] * (w_cmd - state["rotor_speeds"])
        f = p["k_eta"] * omega ** 2
        tau = np.cross(self.r, np.c_[np.zeros((4, 2)), f]).sum(axis=0)
        tau[2] += np.sum(self.dirs * p["k_m"] * omega ** 2)
        R = Rotation.from_quat(state["q"])
        acc = R.apply([0.0, 0.0, f.sum()]) / p["mass"] - np.array([0.0, 0.0, 9.81])
        w = state["w"]
        w_new = w + dt * np.linalg.solve(self.I, tau - np.cross(w, self.I @ w))
        v_new = state["v"] + dt * acc
        q_new = (R * Rotation.from_rotvec(w_new * dt)).as_quat()
        return {**state, "x": state["x"] + dt * v_new, "v": v_new, "q": q_new, "w": w_new, "rotor_speeds": omega}


def fly(lib, which, case, params, plant=None):
    """One case; ``plant``: a class like rotorpy's ``Multirotor`` (default) or :class:`RigidBody`."""
    from scipy.spatial.transform import Rotation
    if plant is None:
        from rotorpy.vehicles.multirotor import Multirotor as plant
    start, yaw0, T, setpoint, *v0 = CASES[case]
    omega_h = math.sqrt(params["mass"] * 9.81 / (4 * params["k_eta"]))
    state = {"x": np.array(start, float), "v": np.array(v0[0] if v0 else (0.0, 0.0, 0.0), float),
             "q": Rotation.from_euler("z", yaw0, degrees=True).as_quat(), "w": np.zeros(3),
             "wind": np.zeros(3), "rotor_speeds": np.full(4, omega_h)}
    quad = plant(params, initial_state=state, control_abstraction="cmd_motor_speeds")
    lib.sil_init(which)
    n = round(T / TICK)
    s_buf, p_buf, m_buf = (ctypes.c_float * 16)(), (ctypes.c_float * 19)(), (ctypes.c_int * 8)()
    f_buf, raw = (ctypes.c_float * 4)(), (ctypes.c_float * 4)()
    pos_err, z, yaw, tau = np.zeros((n, 3)), np.zeros(n), np.zeros(n), np.zeros((n, 3))
    acc = np.zeros(3)
    stamp, diverged = 0, None
    for k in range(n):
        t = k * TICK
        if k % 10 == 0:  # the commander's 100 Hz stream, held between updates
            vals, modes = setpoint(t)
            p_buf[:] = [float(v) for v in vals]
            m_buf[:] = modes
            stamp = k
        s_buf[:] = [*state["x"], *state["v"], *state["q"], *state["w"], *acc]
        lib.sil_step(which, s_buf, p_buf, m_buf, stamp, k, f_buf, raw)
        forces = np.maximum(np.array(f_buf[:]), 0.0)
        tau[k] = body_torques(forces)
        cmd = np.sqrt(forces / params["k_eta"])[ROTORPY_FROM_FIRMWARE]
        v_before = state["v"].copy()
        state = quad.step(state, {"cmd_motor_speeds": cmd}, TICK)
        acc = (state["v"] - v_before) / TICK
        live = np.array(setpoint(t)[0][:3])
        pos_err[k] = state["x"] - (live if m_buf[0] == ABS else np.array([state["x"][0], state["x"][1], live[2]]))
        z[k] = state["x"][2]
        yaw[k] = Rotation.from_quat(state["q"]).as_euler("ZYX", degrees=True)[0]
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (state["q"][0] ** 2 + state["q"][1] ** 2)))))
        if not np.all(np.isfinite(state["x"])) or np.linalg.norm(pos_err[k]) > DIVERGED or tilt > 80:
            diverged = f"t = {t + TICK:.2f} s"
            pos_err, z, yaw, tau = pos_err[:k + 1], z[:k + 1], yaw[:k + 1], tau[:k + 1]
            break
    return summarise(case, start, yaw0, pos_err, z, yaw, tau, diverged)


def summarise(case, start, yaw0, pos_err, z, yaw, tau, diverged):
    from afotis_casadi.model import vehicles
    lim = vehicles.params("crazyflie").lim
    tau_max = np.array([lim.U2_max, lim.U3_max, lim.U4_max])
    T = max(len(z), 2) * TICK
    unwrapped = np.degrees(np.unwrap(np.radians(yaw)))
    rec = {"IAE_pos": float(np.sum(np.abs(pos_err)) * TICK), "max_error": float(np.max(np.linalg.norm(pos_err, axis=1))),
           "final_error": float(np.linalg.norm(pos_err[-1])), "sink": float(start[2] - np.min(z)), "diverged": diverged,
           "chattering": float(np.max(np.sum(np.abs(np.diff(tau, axis=0)), axis=0) / (T * tau_max)))}
    if case == "yaw180":
        rec["yaw_turned"] = float(np.max(np.abs(unwrapped - yaw0)))
    if case == "fullstate":
        rec["yaw_error_end"] = float(abs((yaw[-1] - 90.0 + 180) % 360 - 180))
    return rec


def generate_app(name, out):
    import contextlib
    import io

    from afotis_casadi.cli import main
    with contextlib.redirect_stdout(io.StringIO()) as said:
        code = main(["codegen", "--controller", name, "--target", "crazyflie", "--out", str(out), "--quiet"])
    print("  " + "\n  ".join(ln for ln in said.getvalue().splitlines() if ln.startswith("preflight")), file=sys.stderr)
    if code != 0:
        raise SystemExit(f"afotis codegen --controller {name} --target crazyflie failed (exit {code})")
    return out / "src"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--firmware", required=True, type=Path, help="a bitcraze/crazyflie-firmware checkout")
    ap.add_argument("--controllers", default="afotismc,fotismc", help="generated controllers to fly")
    ap.add_argument("--firmware-controllers", default="pid,mellinger,brescianini,lee")
    ap.add_argument("--cases", default="all", help=f"comma list of {', '.join(CASES)} or all")
    ap.add_argument("--json", type=Path, help="also write the table as JSON")
    a = ap.parse_args(argv)
    fw = a.firmware.expanduser().resolve()
    if not (fw / "src/modules/interface/stabilizer_types.h").is_file():
        raise SystemExit(f"--firmware {a.firmware}: no src/modules/interface/stabilizer_types.h (not a "
                         "crazyflie-firmware checkout)")
    cases = list(CASES) if a.cases == "all" else a.cases.split(",")
    bad = [c for c in cases if c not in CASES]
    if bad:
        raise SystemExit(f"--cases: unknown {bad} (known: {', '.join(CASES)})")
    fws = [c for c in a.firmware_controllers.split(",") if c]
    if any(c not in FIRMWARE for c in fws):
        raise SystemExit(f"--firmware-controllers: known {', '.join(FIRMWARE)}")
    commit = subprocess.run(["git", "-C", str(fw), "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, check=False).stdout.strip() or "unknown"
    params = vehicle_params()
    print(f"firmware {fw} ({commit}); {platform.machine()}, Python {platform.python_version()}; rotorpy "
          f"Crazyflie, arm {ARM} m, k_m/k_η {THRUST2TORQUE} m, 1 kHz ticks, setpoints at 100 Hz held")
    print(f"{'case':<10} {'controller':<12} {'ΣIAE m·s':>9} {'max err m':>9} {'sink m':>7} {'yaw °':>7} "
          f"{'CI /s':>7}  diverged")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        libs = {}
        for name in a.controllers.split(","):
            t0 = time.perf_counter()
            libs[name] = build(fw, generate_app(name, Path(tmp) / name), Path(tmp) / f"{name}-build")
            print(f"  built {name} app + firmware controllers in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        first = next(iter(libs.values()))
        runs = [(c, OOT, libs[c]) for c in libs] + [(c, FIRMWARE[c], first) for c in fws]
        for case in cases:
            for label, which, lib in runs:
                rec = fly(lib, which, case, params)
                rows.append({"case": case, "controller": label, **rec})
                yaw = rec.get("yaw_turned", rec.get("yaw_error_end"))
                print(f"{case:<10} {label:<12} {rec['IAE_pos']:9.3f} {rec['max_error']:9.3f} {rec['sink']:7.3f} "
                      f"{'' if yaw is None else f'{yaw:7.1f}':>7} {rec['chattering']:7.2f}  {rec['diverged'] or ''}")
    if a.json:
        a.json.write_text(json.dumps({"firmware_commit": commit, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
