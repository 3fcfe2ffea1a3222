"""`afotis codegen --target crazyflie`: the out-of-tree controller app, its adapter compiled against a stand-in
for the firmware's structs (tests/crazyflie_standin/, from the documented field names), every unit and sign
conversion checked on known states against an independent computation, and the app's commands against the
controller's Python twin."""
import json
import math
import shutil
import subprocess

import numpy as np
import pytest

from afotis_casadi import codegen
from afotis_casadi.cli import main
from afotis_casadi.control import controllers
from afotis_casadi.model import vehicles

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
STANDIN = __import__("pathlib").Path(__file__).parent / "crazyflie_standin"

#: the common part of the drivers: the first 23 numbers of a line into the firmware's structs
FILL = r"""
#include <stdio.h>
#include <string.h>
#include "controller.h"
/* roll pitch yaw (deg) x y z vx vy vz gx gy gz (deg/s) | xd yd zd yaw_d vxd vyd vzd yawrate_d axd ayd azd */
static void fill(const float *v, state_t *st, sensorData_t *se, setpoint_t *sp) {
    memset(st, 0, sizeof *st); memset(se, 0, sizeof *se); memset(sp, 0, sizeof *sp);
    st->attitude.roll = v[0]; st->attitude.pitch = v[1]; st->attitude.yaw = v[2];
    st->position.x = v[3]; st->position.y = v[4]; st->position.z = v[5];
    st->velocity.x = v[6]; st->velocity.y = v[7]; st->velocity.z = v[8];
    se->gyro.x = v[9]; se->gyro.y = v[10]; se->gyro.z = v[11];
    sp->position.x = v[12]; sp->position.y = v[13]; sp->position.z = v[14]; sp->attitude.yaw = v[15];
    sp->velocity.x = v[16]; sp->velocity.y = v[17]; sp->velocity.z = v[18]; sp->attitudeRate.yaw = v[19];
    sp->acceleration.x = v[20]; sp->acceleration.y = v[21]; sp->acceleration.z = v[22];
}
"""

DRIVER = FILL + r"""
#include "afotis_ctrl.h"
void afotis_cf_state(const state_t *state, const sensorData_t *sensors, afotis_real x[12]);
void afotis_cf_reference(const setpoint_t *sp, afotis_real ref[12]);
/* one line in: roll pitch yaw (deg) x y z vx vy vz gx gy gz (deg/s) | xd yd zd yaw_d vxd vyd vzd yawrate_d axd ayd azd
   | mode tick; out: the mapped state, the mapped reference, the control output */
int main(void) {
    state_t st; sensorData_t se; setpoint_t sp; control_t c;
    float v[23]; int mode; unsigned tick; int i;
    controllerOutOfTreeInit();
    while (1) {
        for (i = 0; i < 23; ++i) if (scanf("%f", v + i) != 1) return 0;
        if (scanf("%d %u", &mode, &tick) != 2) return 0;
        fill(v, &st, &se, &sp);
        memset(&c, 0, sizeof c);
        sp.mode.x = sp.mode.y = sp.mode.z = sp.mode.yaw = mode ? modeAbs : modeDisable;
        {
            afotis_real x[12], r[12];
            afotis_cf_state(&st, &se, x);
            afotis_cf_reference(&sp, r);
            for (i = 0; i < 12; ++i) printf("%.9g ", (double)x[i]);
            for (i = 0; i < 12; ++i) printf("%.9g ", (double)r[i]);
        }
        controllerOutOfTree(&c, &sp, &se, &st, tick);
        printf("%d %.9g %.9g %.9g %.9g\n", (int)c.controlMode, (double)c.thrustSi, (double)c.torqueX,
               (double)c.torqueY, (double)c.torqueZ);
    }
}
"""


#: a flight of setpoints through controllerOutOfTree. One line in: roll pitch yaw (deg) x y z vx vy vz gx gy gz
#: (deg/s) | xd yd zd yaw_d (deg) vxd vyd vzd yawrate_d (deg/s) axd ayd azd qx qy qz qw | mode x y z yaw quat,
#: velocity_body, timestamp, tick. Out: thrust, torques, the adapter's step count
MODES_DRIVER = FILL + r"""
extern unsigned afotis_cf_steps;
int main(void) {
    state_t st; sensorData_t se; setpoint_t sp; control_t c;
    float v[27]; int m[6]; unsigned stamp, tick; int i;
    controllerOutOfTreeInit();
    while (1) {
        for (i = 0; i < 27; ++i) if (scanf("%f", v + i) != 1) return 0;
        for (i = 0; i < 6; ++i) if (scanf("%d", m + i) != 1) return 0;
        if (scanf("%u %u", &stamp, &tick) != 2) return 0;
        fill(v, &st, &se, &sp);
        memset(&c, 0, sizeof c);
        sp.attitudeQuaternion.x = v[23]; sp.attitudeQuaternion.y = v[24]; sp.attitudeQuaternion.z = v[25];
        sp.attitudeQuaternion.w = v[26];
        sp.mode.x = (stab_mode_t)m[0]; sp.mode.y = (stab_mode_t)m[1]; sp.mode.z = (stab_mode_t)m[2];
        sp.mode.yaw = (stab_mode_t)m[3]; sp.mode.quat = (stab_mode_t)m[4]; sp.velocity_body = m[5] != 0;
        sp.timestamp = stamp;
        controllerOutOfTree(&c, &sp, &se, &st, tick);
        printf("%.9g %.9g %.9g %.9g %u\n", (double)c.thrustSi, (double)c.torqueX, (double)c.torqueY,
               (double)c.torqueZ, afotis_cf_steps);
    }
}
"""


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    root = tmp_path_factory.mktemp("cf")
    out = root / "app"
    assert main(["codegen", "--controller", "afotismc", "--target", "crazyflie", "--out", str(out)]) == 0
    src = out / "src"
    (root / "driver.c").write_text(DRIVER)
    exe = root / "driver"
    (root / "modes.c").write_text(MODES_DRIVER)
    for drv, exe_ in (("driver.c", exe), ("modes.c", root / "modes")):
        p = subprocess.run(["gcc", "-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion", "-I",
                            str(STANDIN), "-I", str(src), "-o", str(exe_), str(root / drv),
                            str(src / "afotis_cf_controller.c"), str(src / "afotis_ctrl.c"),
                            str(src / "afotis_ctrl_casadi.c"), "-lm"], capture_output=True, text=True)
        assert p.returncode == 0, p.stderr
    return out, exe


def _run(exe, rows):
    text = "\n".join(" ".join(repr(float(v)) for v in r[:23]) + f" {int(r[23])} {int(r[24])}" for r in rows) + "\n"
    out = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True).stdout
    return np.array([[float(w) for w in line.split()] for line in out.splitlines()])


def _euler_rates(phi, theta, psi, omega, dt=1e-6):
    """ZYX Euler-angle rates of a body turning at body rates ω (rad/s), by integrating the rotation (scipy)
    and differencing the angles: independent of the adapter's W⁻¹ formula."""
    from scipy.spatial.transform import Rotation
    R = Rotation.from_euler("ZYX", [psi, theta, phi])
    a = np.array(R.as_euler("ZYX"))[::-1]
    b = np.array((R * Rotation.from_rotvec(np.asarray(omega) * dt)).as_euler("ZYX"))[::-1]
    return (b - a) / dt


def test_app_folder_is_a_crazyflie_oot_build(app):
    out, _ = app
    assert (out / "Kbuild").read_text().strip() == "obj-y += src/"
    assert "CONFIG_CONTROLLER_OOT=y" in (out / "app-config").read_text()
    assert "include $(CRAZYFLIE_BASE)/tools/make/oot.mk" in (out / "Makefile").read_text()
    objs = (out / "src" / "Kbuild").read_text().split()
    assert "ccflags-y += -ffp-contract=off" in (out / "src" / "Kbuild").read_text()  # bit-identical in GNU C
    assert {"afotis_cf_controller.o", "afotis_ctrl.o", "afotis_ctrl_casadi.o", "afotis_cf_app.o"} <= set(objs)
    meta = json.loads((out / "controller.json").read_text())
    assert meta["real"] == "float" and meta["moments"] == "body" and meta["target"]["divider"] == 2
    assert "make cload" in (out / "README.md").read_text() and not (out / "src" / "main.c").exists()


def test_units_and_signs_of_the_state_and_setpoint(app):
    """Degrees → rad, the legacy pitch sign, gyro deg/s → Euler-angle rates (against an integrated rotation),
    position/velocity/acceleration passed in SI, yaw setpoint and its rate in rad."""
    _, exe = app
    rng = np.random.default_rng(3)
    rows = []
    for _ in range(20):
        att = rng.uniform(-30, 30, 3) * [1, 1, 6]  # roll, legacy pitch, yaw (deg)
        rows.append(np.r_[att, rng.normal(size=6), rng.uniform(-200, 200, 3), rng.normal(size=11), 0, 0])
    res = _run(exe, rows)
    for row, r in zip(rows, res):
        phi, theta, psi = math.radians(row[0]), -math.radians(row[1]), math.radians(row[2])
        assert np.allclose(r[3:6], [phi, theta, psi], atol=1e-6)
        assert np.allclose(r[0:3], row[3:6], atol=1e-6) and np.allclose(r[6:9], row[6:9], atol=1e-6)
        rates = _euler_rates(phi, theta, psi, np.radians(row[9:12]))
        assert np.allclose(r[9:12], rates, atol=2e-4 * (1 + np.abs(rates))), (r[9:12], rates)
        ref = r[12:24]
        assert np.allclose(ref[[0, 1, 2]], row[12:15], atol=1e-6) and math.isclose(ref[3], math.radians(row[15]), abs_tol=1e-6)
        assert np.allclose(ref[4:7], row[16:19], atol=1e-6) and math.isclose(ref[7], math.radians(row[19]), abs_tol=1e-6)
        assert np.allclose(ref[8:11], row[20:23], atol=1e-6) and ref[11] == 0.0
        assert r[24] == 1 and np.all(r[25:] == 0)  # mode off: force-torque mode, zero command


def test_commands_match_the_twin_hold_between_periods_and_reset_when_disabled(app):
    """Flying (modeAbs): the app's thrust and body torques are the float controller's twin's commands for the
    mapped state; on odd ticks (h = 2 ms, 1 kHz loop) the last command is held; a disabled setpoint gives
    zero and resets the memory, so the next flight's first command equals a fresh controller's."""
    _, exe = app
    twin = codegen.CasadiController(controllers.get("afotismc", vehicle="crazyflie"),
                                    params=vehicles.params("crazyflie"), h=0.002, moments="body")
    base = np.r_[5.0, -3.0, 10.0, 0.1, -0.2, 0.9, 0.05, 0.0, -0.1, 20.0, -10.0, 5.0,
                 0.2, 0.0, 1.0, 15.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    rows = [np.r_[base, 1, 0], np.r_[base, 1, 1], np.r_[base, 1, 2], np.r_[base, 0, 3], np.r_[base, 1, 4]]
    res = _run(exe, rows)
    x, ref = res[0, 0:12], res[0, 12:24]
    want = [twin.step(x, ref)[0], None, twin.step(x, ref)[0]]
    U = res[:, 25:29]
    assert np.allclose(U[0], want[0], rtol=2e-4, atol=1e-7) and np.all(res[:, 24] == 1)
    assert np.array_equal(U[1], U[0])  # tick 1: held
    assert np.allclose(U[2], want[2], rtol=2e-4, atol=1e-7)
    assert np.all(U[3] == 0)  # disabled
    twin.init()
    assert np.allclose(U[4], twin.step(x, ref)[0], rtol=2e-4, atol=1e-7)  # after the reset: a fresh first step


@pytest.mark.parametrize("args, needle", [
    (["--target", "px4"], "unknown --target 'px4' (known: host, crazyflie)"),
    (["--target", "crazyflie", "--real", "double"], "--target crazyflie needs --real float"),
    (["--target", "crazyflie", "--h", "0.0015"], "whole number of milliseconds, got 0.0015"),
    (["--target", "crazyflie", "--build"], "--build builds the host target"),
])
def test_crazyflie_target_bad_input(tmp_path, capsys, args, needle):
    code = main(["codegen", "--controller", "smc", *args, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="needs arm-none-eabi-gcc")
def test_adapter_cross_compiles_for_the_m4f(app, tmp_path):
    out, _ = app
    for src in ("afotis_cf_controller.c", "afotis_ctrl.c", "afotis_ctrl_casadi.c"):
        p = subprocess.run(["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard",
                            "-O2", "-fno-math-errno", "-std=gnu11", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion",
                            "-I", str(STANDIN), "-I", str(out / "src"), "-c", str(out / "src" / src),
                            "-o", str(tmp_path / (src + ".o"))], capture_output=True, text=True)
        assert p.returncode == 0, p.stderr


ABS, VEL, OFF = 1, 2, 0


def _fly_modes(app, rows):
    """Rows of dicts (state, setpoint, modes, stamp, tick) through the app: [(U, steps)]."""
    out, _ = app
    exe = out.parent / "modes"
    lines = []
    for r in rows:
        st = np.r_[0.0, 0.0, r.get("yaw", 0.0), r.get("pos", [0.2, 0.0, 1.0]), r.get("vel", [0, 0, 0]), 0, 0, 0]
        sp = np.r_[r.get("sp", [0.2, 0.0, 1.0]), r.get("sp_yaw", 0.0), r.get("sp_vel", [0, 0, 0]), r.get("sp_rate", 0.0),
                   r.get("sp_acc", [0, 0, 0]), r.get("quat", [0, 0, 0, 1])]
        m = r.get("modes", [ABS, ABS, ABS, ABS, OFF]) + [int(r.get("body", 0))]
        lines.append(" ".join(repr(float(v)) for v in np.r_[st, sp]) + " " + " ".join(map(str, m))
                     + f" {r.get('stamp', 0)} {r['tick']}")
    res = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True,
                         check=True).stdout
    rows_out = [line.split() for line in res.splitlines()]
    return [(np.array([float(v) for v in w[:4]]), int(w[4])) for w in rows_out]


def _twin():
    return codegen.CasadiController(controllers.get("afotismc", vehicle="crazyflie"),
                                    params=vehicles.params("crazyflie"), h=0.002, moments="body")


def _x(pos=(0.2, 0.0, 1.0), psi_deg=0.0, vel=(0, 0, 0)):
    x = np.zeros(12)
    x[0:3], x[5], x[6:9] = pos, math.radians(psi_deg), vel
    return x


def _ref(pos=(0.2, 0.0, 1.0), psi_deg=0.0, vel=(0, 0, 0), acc=(0, 0, 0), psi_rate=0.0):
    return np.r_[pos, math.radians(psi_deg), vel, psi_rate, acc, 0.0]


def _close(a, b):
    return np.allclose(a, b, rtol=2e-4, atol=1e-7)


def test_yaw_across_180_is_the_short_way_round(app):
    """Vehicle at −178°, setpoint 180°: the controller sees a 2° error (ψ_d = −180°), not 358°; then the
    vehicle crosses ±180° (179° → −179°) and ψ stays continuous (181°)."""
    twin = _twin()
    (U,), = [u for u, _ in _fly_modes(app, [{"yaw": -178.0, "sp_yaw": 180.0, "tick": 0}])],
    assert _close(U, twin.step(_x(psi_deg=-178.0), _ref(psi_deg=-180.0))[0])
    twin.init()
    wrong = twin.step(_x(psi_deg=-178.0), _ref(psi_deg=180.0))[0]
    assert abs(wrong[3]) > 5 * abs(U[3])  # what passing ψ_d through would command
    twin.init()
    res = _fly_modes(app, [{"yaw": 179.0, "sp_yaw": -179.0, "tick": 0}, {"yaw": -179.0, "sp_yaw": -179.0, "tick": 2}])
    assert _close(res[0][0], twin.step(_x(psi_deg=179.0), _ref(psi_deg=181.0))[0])
    assert _close(res[1][0], twin.step(_x(psi_deg=181.0), _ref(psi_deg=181.0))[0])


def test_full_state_setpoint_takes_yaw_from_the_quaternion(app):
    """cflib's send_full_state_setpoint: yaw 90° only in the quaternion (mode.quat absolute, mode.yaw off)."""
    q = [0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)]
    res = _fly_modes(app, [{"quat": q, "modes": [ABS, ABS, ABS, OFF, ABS], "tick": 0}])
    assert _close(res[0][0], _twin().step(_x(), _ref(psi_deg=90.0))[0])


def test_level_out_and_velocity_setpoints_keep_the_vehicle_up(app):
    """The supervisor's level-out (x, y disabled, z kept) holds the position where it began, at rest, with
    hover-like thrust, never zero; velocity setpoints integrate from where they began; z disabled is off."""
    twin = _twin()
    start = {"pos": [0.3, -0.1, 0.8], "sp": [0.3, -0.1, 0.8]}
    rows = [{**start, "tick": 0},
            {**start, "sp": [0.0, 0.0, 0.8], "modes": [OFF, OFF, ABS, VEL, OFF], "tick": 2},
            {**start, "sp": [0.0, 0.0, 0.8], "modes": [OFF, OFF, ABS, VEL, OFF], "tick": 4},
            {**start, "sp": [0.0, 0.0, 0.8], "sp_vel": [0.5, 0.0, 0.0], "modes": [VEL, VEL, ABS, VEL, OFF], "tick": 6},
            {**start, "sp": [0.0, 0.0, 0.8], "sp_vel": [0.5, 0.0, 0.0], "modes": [VEL, VEL, ABS, VEL, OFF], "tick": 8},
            {**start, "modes": [ABS, ABS, OFF, ABS, OFF], "tick": 10}]
    res = _fly_modes(app, rows)
    x = _x(pos=start["pos"])
    want = [twin.step(x, _ref(pos=start["pos"]))[0], twin.step(x, _ref(pos=start["pos"]))[0],
            twin.step(x, _ref(pos=start["pos"]))[0],
            twin.step(x, _ref(pos=[0.3 + 0.5 * 0.002, -0.1, 0.8], vel=[0.5, 0, 0]))[0],
            twin.step(x, _ref(pos=[0.3 + 1.0 * 0.002, -0.1, 0.8], vel=[0.5, 0, 0]))[0]]
    for (U, _), w in zip(res, want):
        assert _close(U, w) and U[0] > 0.5 * 0.03 * 9.81, (res, want)
    assert np.all(res[5][0] == 0)  # stopped


def test_setpoint_extrapolated_between_commander_updates_and_steps_a_period_apart(app):
    """A 100 Hz stream holds a setpoint for 10 ticks: the adapter moves it along its velocity and acceleration
    (r + v dt + a dt²/2 from the tick it arrived). Steps are a whole period apart from the first, whatever
    tick that was (the first two used to be 1 ms apart)."""
    twin = _twin()
    sp = {"sp": [0.2, 0.0, 1.0], "sp_vel": [1.0, 0.0, 0.0], "sp_acc": [2.0, 0.0, 0.0], "stamp": 7}
    res = _fly_modes(app, [{**sp, "tick": 1}, {**sp, "tick": 2}, {**sp, "tick": 3}, {**sp, "tick": 5}])
    assert [s for _, s in res] == [1, 1, 2, 3]
    assert np.array_equal(res[1][0], res[0][0])  # tick 2: one tick after the first step, held
    x = _x()
    for (U, _), dt in zip([res[0], res[2], res[3]], (0.0, 0.002, 0.004)):
        r = _ref(pos=[0.2 + dt + dt * dt, 0.0, 1.0], vel=[1.0 + 2.0 * dt, 0, 0], acc=[2.0, 0, 0])
        assert _close(U, twin.step(x, r)[0]), dt


def _firmware_sil():
    import importlib.util
    path = STANDIN.parent.parent / "bench" / "firmware_sil.py"
    spec = importlib.util.spec_from_file_location("firmware_sil", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_firmware_sil_cases_fly_through_the_stand_in(app, tmp_path):
    """bench/firmware_sil.py's cases as CI can run them: the app's adapter and controller through the struct
    stand-in, the firmware's force-torque mixer and cap (the shim's copy), the 100 Hz held setpoint stream and
    1 kHz ticks, on a plain rigid body with the Crazyflie preset's mass, inertia, rotor constants and 72 ms
    motor lag. The issue's bounds: yaw through ±180° turns < 30° and loses < 0.2 m; full-state yaw within 5°;
    level-out and velocity setpoints keep z within 0.3 m; step and circle at most 2 /s of torque chattering."""
    fs = _firmware_sil()
    out, _ = app
    lib = fs.build(None, out / "src", tmp_path / "build", standin=STANDIN)
    params = fs.vehicle_params(fs.preset_plant("crazyflie"))
    runs = {case: fs.fly(lib, fs.OOT, case, params, plant=fs.RigidBody) for case in fs.CASES}
    assert all(r["diverged"] is None for r in runs.values()), runs
    assert runs["hover"]["final_error"] < 0.02 and runs["hover"]["max_error"] < 0.2  # from 0.17 m off
    assert runs["yaw180"]["yaw_turned"] < 30 and runs["yaw180"]["sink"] < 0.2
    assert runs["fullstate"]["yaw_error_end"] < 5
    assert runs["levelout"]["sink"] < 0.3 and runs["velocity"]["sink"] < 0.3
    assert runs["step"]["chattering"] <= 2 and runs["circle"]["chattering"] <= 2
    assert runs["circle"]["IAE_pos"] < 0.5  # the firmware's Mellinger takes 0.52 m·s on rotorpy (README)


def test_gains_as_firmware_parameters_and_internals_as_log_variables(app, tmp_path):
    """The app's parameter group through the parameter interface (the SIL shim writes as the firmware's param task
    does: the value, then the entry's callback): a gain written mid-flight is flown from the controller's next
    step (within one control period), an out-of-domain value is refused and reads back as the gain in force, and
    the logged k̂ (read through the log group's table, as cflib does) equals the controller's memory."""
    fs = _firmware_sil()
    out, _ = app
    meta = json.loads((out / "controller.json").read_text())
    assert [g["name"] for g in meta["runtime_gains"]] == list(codegen.default_tunable(controllers.get("afotismc")))
    lib = fs.build(None, out / "src", tmp_path / "build", standin=STANDIN)
    params = fs.vehicle_params(fs.preset_plant("crazyflie"))
    seen = fs.param_check(lib, meta, params, plant=fs.RigidBody)
    divider = meta["target"]["divider"]
    assert seen["applied_tick"] is not None and 0 <= seen["applied_tick"] - seen["set_tick"] < divider
    assert seen["read_after_refusal"] == pytest.approx(seen["value"], rel=1e-6)  # the value in force, not NaN
    assert seen["gain_rejects"] == 1
    assert seen["khat_log_vs_memory"] == 0.0
    assert seen["flight"]["diverged"] is None
    # param_check put the generated value back; a value written persists across a re-initialisation (a take-off)
    import ctypes
    first = meta["runtime_gains"][0]
    assert lib.sil_param_get(first["name"].encode()) == pytest.approx(first["value"], rel=1e-6)
    assert lib.sil_param_set(first["name"].encode(), 2.0 * first["value"]) == 0
    lib.sil_init(fs.OOT)
    gains = (ctypes.c_float * len(meta["runtime_gains"]))()
    log = (ctypes.c_float * len(meta["log"]))()
    mem = (ctypes.c_float * len(meta["initial_memory"]))()
    lib.sil_ctrl_state(gains, log, mem)
    assert gains[0] == pytest.approx(2.0 * first["value"], rel=1e-6)
    assert lib.sil_param_set(first["name"].encode(), first["value"]) == 0
