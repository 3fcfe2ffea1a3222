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
import typing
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
FIRMWARE = {"pid": 0, "mellinger": 1, "brescianini": 2, "lee": 3}
OOT = 4
ARM = 0.046  # platform_defaults_cf2.h ARM_LENGTH


class Vehicle(typing.NamedTuple):
    """A Crazyflie airframe as the firmware is configured for it and rotorpy flies it.

    ``preset``: the project's vehicle preset; ``kconfig``: the firmware's propeller choice (THRUST_MIN/MAX,
    THRUST2TORQUE; the true mass, CONFIG_MODIFIED_CF_MASS, follows from the preset); ``thrust2torque``: the
    firmware's THRUST2TORQUE for it; ``own_plant``: rotorpy's Crazyflie takes the preset's mass, inertia, thrust
    curve, rotor range and lag (:func:`preset_plant`), else keeps its own."""
    preset: str
    kconfig: tuple
    thrust2torque: float
    own_plant: bool = False


VEHICLES = {
    # rotorpy's Crazyflie (30 g) with the firmware's defaults (2.1+ propellers)
    "crazyflie": Vehicle("crazyflie", ("CONFIG_CRAZYFLIE_21_PLUS",), 0.0069928948992470565),
    # the thrust-limited airframe (the crazyflie-loaded preset): 32.8 g, rotors 0.0128-0.12 N, 0.14 s spin-up;
    # the firmware's legacy-propeller constants (THRUST_MIN 0.0128 N, THRUST_MAX 0.12 N, THRUST2TORQUE 0.00735 m)
    "crazyflie-loaded": Vehicle("crazyflie-loaded", ("CONFIG_CRAZYFLIE_LEGACY_PROPELLERS",), 0.007350862856566459,
                                own_plant=True),
}


def autoconf(vehicle: Vehicle) -> str:
    """The kconfig output the sources read: a CF2.1, battery-compensated thrust, the vehicle's propellers and its
    true mass (in mg) for the firmware's controllers."""
    from afotis_casadi.model import vehicles
    mass_mg = round(vehicles.params(vehicle.preset).m * 1e6)
    lines = ["CONFIG_PLATFORM_CF2 1", "CONFIG_ENABLE_THRUST_BAT_COMPENSATED 1",
             *(f"{k} 1" for k in vehicle.kconfig), f"CONFIG_MODIFIED_CF_MASS {mass_mg}"]
    return "".join(f"#define {ln}\n" for ln in lines)


def preset_plant(preset: str) -> dict:
    """rotorpy's parameter keys for the project's preset: mass, inertia, thrust and torque constants, the rotor
    range (speeds on the thrust curve ``b Ω²``), the motor lag and spins."""
    from afotis_casadi.model import vehicles
    q = vehicles.params(preset)
    lo, hi = q.rotor_thrust_range
    return {"mass": q.m, "Ixx": q.Ix, "Iyy": q.Iy, "Izz": q.Iz, "k_eta": q.b, "k_m": q.d, "tau_m": q.tau_m,
            "rotor_speed_min": math.sqrt(lo / q.b), "rotor_speed_max": math.sqrt(hi / q.b),
            "rotor_directions": np.array([1, -1, 1, -1])}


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


def _quintic(t, T=1.0):
    """s, ṡ, s̈ of the quintic 0 → 1 in T seconds (zero velocity and acceleration at both ends)."""
    u = min(max(t / T, 0.0), 1.0)
    return (10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5, (30 * u ** 2 - 60 * u ** 3 + 30 * u ** 4) / T,
            (60 * u - 180 * u ** 2 + 120 * u ** 3) / T ** 2)


def _step_smooth(t):
    """The project's STEP: 0.5 m forward and 0.5 m up along a 1 s quintic, with its velocity and acceleration."""
    q, dq, ddq = _quintic(t)
    return _sp((0.5 * q, 0.0, 1.0 + 0.5 * q), (0.5 * dq, 0.0, 0.5 * dq), (0.5 * ddq, 0.0, 0.5 * ddq))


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
    "step-smooth": ((0, 0, 1), 0.0, 6.0, _step_smooth),
    "yaw90": ((0, 0, 1), 0.0, 4.0, lambda t: _sp(yaw=90.0)),
}
#: the firmware's THRUST_MAX (N per motor) in both propeller configurations flown here
THRUST_MAX = 0.12


def build(firmware: Path | None, app_src: Path, out: Path, standin: Path | None = None,
          vehicle: str = "crazyflie") -> ctypes.CDLL:
    """The host library of the firmware's controllers, the app and the shim (see the module docstring).

    ``standin``: instead of a firmware checkout, the struct stand-in folder (``tests/crazyflie_standin``):
    the app alone, with the shim's copy of the firmware's force-torque mixer and cap (what CI can build).
    """
    out.mkdir(parents=True, exist_ok=True)
    srcs = [str(HERE / "firmware_sil_shim.c")]
    srcs += [str(p) for p in sorted(app_src.glob("*.c")) if not p.name.endswith("cf_app.c")]
    if standin is not None:  # the stand-in builds its log table (no UNIT_TEST_MODE): read as cflib reads it
        inc, defs = [f"-I{standin}", f"-I{app_src}"], ["-DSIL_STANDIN", "-DAFOTIS_CF_TABLES",
                                                          f"-DSIL_THRUST2TORQUE={VEHICLES[vehicle].thrust2torque!r}f"]
    else:
        gen = out / "generated"
        gen.mkdir(parents=True, exist_ok=True)
        (gen / "autoconf.h").write_text(autoconf(VEHICLES[vehicle]))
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
    lib.sil_param_set.argtypes, lib.sil_param_set.restype = [ctypes.c_char_p, ctypes.c_float], ctypes.c_int
    lib.sil_param_get.argtypes, lib.sil_param_get.restype = [ctypes.c_char_p], ctypes.c_float
    lib.sil_log_get.argtypes, lib.sil_log_get.restype = [ctypes.c_char_p], ctypes.c_float
    lib.sil_ctrl_state.argtypes = [F, F, F]
    return lib


def vehicle_params(base=None, vehicle="crazyflie"):
    """rotorpy's Crazyflie (or ``base``, a dict of the same keys), with the :data:`VEHICLES` entry's parameters,
    the firmware's arm and its yaw-torque constant for that airframe."""
    v = VEHICLES[vehicle]
    if base is None:
        from rotorpy.vehicles.crazyflie_params import quad_params as base
        if v.own_plant:
            base = {**base, **preset_plant(v.preset)}
    p = dict(base)
    c = ARM / math.sqrt(2)
    p["rotor_pos"] = {"r1": np.array([c, c, 0.0]), "r2": np.array([c, -c, 0.0]),
                      "r3": np.array([-c, -c, 0.0]), "r4": np.array([-c, c, 0.0])}
    p["k_m"] = v.thrust2torque * p["k_eta"]
    p["thrust2torque"], p["preset"] = v.thrust2torque, v.preset
    return p


#: rotorpy rotors r1..r4 (front-left, front-right, rear-right, rear-left) are the firmware's M4, M1, M2, M3
ROTORPY_FROM_FIRMWARE = [3, 0, 1, 2]


def body_torques(f, thrust2torque=VEHICLES["crazyflie"].thrust2torque):
    """τ = (τx, τy, τz) of firmware motor forces M1..M4 (the inverse of powerDistributionForceTorque)."""
    a = 0.707106781 * ARM
    return np.array([a * (-f[0] - f[1] + f[2] + f[3]), a * (-f[0] + f[1] + f[2] - f[3]),
                     thrust2torque * (-f[0] + f[1] - f[2] + f[3])])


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


def fly(lib, which, case, params, plant=None, hook=None):
    """One case; ``plant``: a class like rotorpy's ``Multirotor`` (default) or :class:`RigidBody`; ``hook(k)``, if
    given, runs before each tick's controller call (``param_check``'s parameter writes and reads)."""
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
    pos = np.zeros((n, 3))
    acc = np.zeros(3)
    stamp, diverged, forces_at = 0, None, 0
    for k in range(n):
        t = k * TICK
        if k % 10 == 0:  # the commander's 100 Hz stream, held between updates
            vals, modes = setpoint(t)
            p_buf[:] = [float(v) for v in vals]
            m_buf[:] = modes
            stamp = k
        s_buf[:] = [*state["x"], *state["v"], *state["q"], *state["w"], *acc]
        if hook is not None:
            hook(k)
        lib.sil_step(which, s_buf, p_buf, m_buf, stamp, k, f_buf, raw)
        forces = np.maximum(np.array(f_buf[:]), 0.0)
        f_lo = params["k_eta"] * params["rotor_speed_min"] ** 2
        forces_at += bool(np.any(forces >= (1 - 1e-3) * THRUST_MAX) or np.any(forces <= f_lo * (1 + 1e-3)))
        tau[k] = body_torques(forces, params["thrust2torque"])
        cmd = np.sqrt(forces / params["k_eta"])[ROTORPY_FROM_FIRMWARE]
        v_before = state["v"].copy()
        state = quad.step(state, {"cmd_motor_speeds": cmd}, TICK)
        acc = (state["v"] - v_before) / TICK
        live = np.array(setpoint(t)[0][:3])
        pos[k] = state["x"]
        pos_err[k] = state["x"] - (live if m_buf[0] == ABS else np.array([state["x"][0], state["x"][1], live[2]]))
        z[k] = state["x"][2]
        yaw[k] = Rotation.from_quat(state["q"]).as_euler("ZYX", degrees=True)[0]
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (state["q"][0] ** 2 + state["q"][1] ** 2)))))
        if not np.all(np.isfinite(state["x"])) or np.linalg.norm(pos_err[k]) > DIVERGED or tilt > 80:
            diverged = f"t = {t + TICK:.2f} s"
            pos_err, z, yaw, tau, pos = pos_err[:k + 1], z[:k + 1], yaw[:k + 1], tau[:k + 1], pos[:k + 1]
            break
    return summarise(case, start, yaw0, pos_err, z, yaw, tau, diverged, params.get("preset", "crazyflie"),
                     forces_at / max(len(z), 1), pos)


def summarise(case, start, yaw0, pos_err, z, yaw, tau, diverged, preset="crazyflie", at_limit=None, pos=None):
    from afotis_casadi.model import vehicles
    lim = vehicles.params(preset).lim
    tau_max = np.array([lim.U2_max, lim.U3_max, lim.U4_max])
    T = max(len(z), 2) * TICK
    unwrapped = np.degrees(np.unwrap(np.radians(yaw)))
    rec = {"IAE_pos": float(np.sum(np.abs(pos_err)) * TICK), "max_error": float(np.max(np.linalg.norm(pos_err, axis=1))),
           "final_error": float(np.linalg.norm(pos_err[-1])), "sink": float(start[2] - np.min(z)), "diverged": diverged,
           "chattering": float(np.max(np.sum(np.abs(np.diff(tau, axis=0)), axis=0) / (T * tau_max)))}
    if at_limit is not None:
        rec["at_limit"] = float(at_limit)  # share of ticks with a motor at THRUST_MAX or at its idle thrust
    if case == "step-smooth" and pos is not None:  # past the end point along the step
        d = np.array([0.5, 0.0, 0.5]) / math.sqrt(0.5)
        rec["overshoot"] = float(max(0.0, np.max((pos - np.array([0.5, 0.0, 1.5])) @ d)))
    if case == "yaw90":
        err = np.radians(np.abs(unwrapped - 90.0))
        rec["IAE_yaw"] = float(np.sum(err) * TICK)
        rec["yaw_overshoot"] = float(max(0.0, np.max(unwrapped) - 90.0))
    if case == "yaw180":
        rec["yaw_turned"] = float(np.max(np.abs(unwrapped - yaw0)))
    if case == "fullstate":
        rec["yaw_error_end"] = float(abs((yaw[-1] - 90.0 + 180) % 360 - 180))
    return rec


def param_check(lib, meta, params, plant=None, case="step", gain="lam1_pos", factor=1.5, at=1.0):
    """The app's parameter and log groups in flight: ``case`` flown with ``gain`` written through the parameter
    interface (:func:`fly`'s hook; the shim writes as the param task does) at ``at`` s to ``factor`` × its value,
    then at ``at + 1`` s an out-of-domain value (NaN). ``meta``: the app's ``controller.json``.

    Returns what was seen: the tick of the write and the tick of the first controller step that flew the new
    value (each tick's gains in force after the controller ran), what a read of the parameter gave after the
    refused write, the refused-gain count, and the largest difference between the logged k̂ (the log group, by
    name) and the controller memory's k̂ over the flight."""
    names = [g["name"] for g in meta["runtime_gains"]]
    n_mem, log_names = len(meta["initial_memory"]), meta["log"]
    offsets, o = {}, 0
    for block, size in meta["memory_layout"]:
        if block.startswith("khat_"):
            ch = ("x", "y", "z") if block == "khat_pos" else ("phi", "theta", "psi")
            offsets.update({f"khat_{c}": o + i for i, c in enumerate(ch[:size])})
        o += size
    gains, log, mem = (ctypes.c_float * len(names))(), (ctypes.c_float * len(log_names))(), (ctypes.c_float * n_mem)()
    k_set, k_bad = round(at / TICK), round((at + 1.0) / TICK)
    seen = {"set_tick": k_set, "applied_tick": None, "khat_log_vs_memory": 0.0}
    old = [None]

    def hook(k):
        if k > 0:  # the previous tick's controller call is done: what it left
            lib.sil_ctrl_state(gains, log, mem)
            if seen["applied_tick"] is None and k - 1 >= k_set and gains[names.index(gain)] != old[0]:
                seen["applied_tick"] = k - 1
            for n, i in offsets.items():
                seen["khat_log_vs_memory"] = max(seen["khat_log_vs_memory"],
                                                 abs(lib.sil_log_get(n.encode()) - mem[i]))
        if k == k_set:
            old[0] = lib.sil_param_get(gain.encode())
            seen["value"] = old[0] * factor
            assert lib.sil_param_set(gain.encode(), seen["value"]) == 0
        if k == k_bad:
            lib.sil_param_set(gain.encode(), float("nan"))
        if k == k_bad + 20:
            seen["read_after_refusal"] = lib.sil_param_get(gain.encode())
            seen["gain_rejects"] = lib.sil_log_get(b"gain_rej")

    seen["flight"] = fly(lib, OOT, case, params, plant=plant, hook=hook)
    # parameters persist across take-offs, as in the firmware: put the generated value back for the next flights
    assert lib.sil_param_set(gain.encode(), old[0]) == 0
    return seen


def generate_app(name, out, vehicle="crazyflie", extra=()):
    """``afotis codegen --target crazyflie`` for ``vehicle`` (``extra``: more of its arguments, e.g. ``--gains``)."""
    import contextlib
    import io

    from afotis_casadi.cli import main
    with contextlib.redirect_stdout(io.StringIO()) as said:
        code = main(["codegen", "--controller", name, "--target", "crazyflie", "--vehicle", vehicle, "--out", str(out),
                     "--quiet", *extra])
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
    ap.add_argument("--vehicle", default="crazyflie", choices=list(VEHICLES),
                    help="the airframe: rotorpy's Crazyflie with the firmware's defaults, or the thrust-limited one "
                         "(crazyflie-loaded: rotorpy set to it, the firmware's legacy-propeller constants); the "
                         "firmware's controllers get its true mass (CONFIG_MODIFIED_CF_MASS)")
    ap.add_argument("--gains", action="append", default=[], metavar="CONTROLLER=FILE",
                    help="gains JSON for a generated controller (afotis codegen --gains), repeatable")
    a = ap.parse_args(argv)
    gain_files = dict(g.split("=", 1) for g in a.gains)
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
    params = vehicle_params(vehicle=a.vehicle)
    print(f"firmware {fw} ({commit}); {platform.machine()}, Python {platform.python_version()}; rotorpy "
          f"Crazyflie as {a.vehicle} ({params['mass'] * 1e3:.1f} g, rotors {params['k_eta'] * params['rotor_speed_min'] ** 2:.4f}"
          f"-{params['k_eta'] * params['rotor_speed_max'] ** 2:.3f} N, τ {params['tau_m']} s), arm {ARM} m, "
          f"k_m/k_η {params['thrust2torque']} m, {autoconf(VEHICLES[a.vehicle]).count(chr(10))} kconfig lines "
          f"({', '.join(VEHICLES[a.vehicle].kconfig)}), 1 kHz ticks, setpoints at 100 Hz held")
    print(f"{'case':<12} {'controller':<12} {'ΣIAE m·s':>9} {'max err m':>9} {'sink m':>7} {'yaw °':>7} "
          f"{'CI /s':>7} {'limit %':>7} {'over m':>7} {'IAE ψ':>7}  diverged")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        libs = {}
        for name in a.controllers.split(","):
            t0 = time.perf_counter()
            extra = ("--gains", gain_files[name]) if name in gain_files else ()
            libs[name] = build(fw, generate_app(name, Path(tmp) / name, a.vehicle, extra), Path(tmp) / f"{name}-build",
                               vehicle=a.vehicle)
            print(f"  built {name} app + firmware controllers in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        first = next(iter(libs.values()))
        runs = [(c, OOT, libs[c]) for c in libs] + [(c, FIRMWARE[c], first) for c in fws]
        for case in cases:
            for label, which, lib in runs:
                rec = fly(lib, which, case, params)
                rows.append({"case": case, "controller": label, **rec})
                yaw = rec.get("yaw_turned", rec.get("yaw_error_end", rec.get("yaw_overshoot")))
                opt = lambda key, fmt, rec=rec: f"{rec[key]:{fmt}}" if key in rec else ""
                print(f"{case:<12} {label:<12} {rec['IAE_pos']:9.3f} {rec['max_error']:9.3f} {rec['sink']:7.3f} "
                      f"{'' if yaw is None else f'{yaw:7.1f}':>7} {rec['chattering']:7.2f} "
                      f"{100 * rec['at_limit']:7.2f} {opt('overshoot', '7.3f'):>7} {opt('IAE_yaw', '7.3f'):>7}  "
                      f"{rec['diverged'] or ''}")
        for name in libs:  # the parameter and log groups, through the firmware's parameter interface (last:
            # a parameter written persists, as in the firmware, though param_check puts it back)
            meta = json.loads((Path(tmp) / name / "controller.json").read_text())
            seen = param_check(libs[name], meta, params)
            print(f"  {name}: params — {seen['value']:.4g} written to lam1_pos at tick {seen['set_tick']}, flown from "
                  f"tick {seen['applied_tick']}; NaN refused (reads back {seen['read_after_refusal']:.4g}, "
                  f"gain_rej {seen['gain_rejects']:g}); |logged k̂ − memory k̂| ≤ {seen['khat_log_vs_memory']:g}",
                  file=sys.stderr)
            rows.append({"case": "params", "controller": name, **{k: v for k, v in seen.items() if k != "flight"}})
    if a.json:
        a.json.write_text(json.dumps({"firmware_commit": commit, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
