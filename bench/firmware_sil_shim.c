/* firmware_sil_shim.c — bench/firmware_sil.py's bridge into a Crazyflie firmware checkout, compiled as a host
 * library with the firmware's own controller, PID, filter and power-distribution sources and the generated
 * out-of-tree app. One call fills state_t / sensorData_t / setpoint_t the way the Kalman estimator and the
 * commander fill them, runs the selected controller at the stabilizer tick, and passes its control_t through
 * the firmware's powerDistribution() and powerDistributionCap(); the PWM ratios become per-motor forces with
 * the firmware's linear thrust model (CONFIG_ENABLE_THRUST_BAT_COMPENSATED: force = ratio * THRUST_MAX). */
#include <math.h>
#include <string.h>

#ifndef SIL_STANDIN
#include "math3d.h"
#include "controller_brescianini.h"
#include "controller_lee.h"
#include "controller_mellinger.h"
#include "controller_pid.h"
#include "platform_defaults.h"
#include "power_distribution.h"
#include "stabilizer_types.h"
#else
/* CI: the struct stand-in (tests/crazyflie_standin/) and, for the firmware's power distribution, its
 * force-torque mixer and cap as written in power_distribution_quadrotor.c (CF2.1 constants of
 * platform_defaults_cf2.h); only the generated app can run */
#include <stdint.h>
#include "stabilizer_types.h"
#define ARM_LENGTH 0.046f
#define THRUST_MAX 0.12f
#define THRUST2TORQUE SIL_THRUST2TORQUE  /* the vehicle's (bench/firmware_sil.py VEHICLES) */
typedef union { int32_t list[4]; } motors_thrust_uncapped_t;
typedef union { uint16_t list[4]; } motors_thrust_pwm_t;
static void powerDistribution(const control_t *control, motors_thrust_uncapped_t *out)
{
    const float arm = 0.707106781f * ARM_LENGTH;
    const float roll = 0.25f / arm * control->torqueX, pitch = 0.25f / arm * control->torqueY;
    const float thrust = 0.25f * control->thrustSi, yaw = 0.25f * control->torqueZ / THRUST2TORQUE;
    float f[4];
    int i;
    f[0] = thrust - roll - pitch - yaw;
    f[1] = thrust - roll + pitch + yaw;
    f[2] = thrust + roll + pitch - yaw;
    f[3] = thrust + roll - pitch + yaw;
    for (i = 0; i < 4; ++i) out->list[i] = (int32_t)((f[i] < 0.0f ? 0.0f : f[i]) / THRUST_MAX * UINT16_MAX);
}
static void powerDistributionCap(const motors_thrust_uncapped_t *in, motors_thrust_pwm_t *pwm)
{
    int32_t top = 0, reduction = 0;
    int i;
    for (i = 0; i < 4; ++i) if (in->list[i] > top) top = in->list[i];
    if (top > UINT16_MAX) reduction = top - UINT16_MAX;
    for (i = 0; i < 4; ++i) {
        int32_t t = in->list[i] - reduction;
        pwm->list[i] = (uint16_t)(t < 0 ? 0 : t);
    }
}
#endif

void controllerOutOfTreeInit(void);
void controllerOutOfTree(control_t *control, const setpoint_t *setpoint, const sensorData_t *sensors,
                         const state_t *state, const stabilizerStep_t stabilizerStep);

#include "param.h"
#include "afotis_ctrl.h"
const struct param_s *afotis_cf_param_table(void);
const afotis_ctrl_t *afotis_cf_controller(void);

enum { SIL_PID, SIL_MELLINGER, SIL_BRESCIANINI, SIL_LEE, SIL_OOT };

/* The app's float parameter `name` of its group set to `value` as the firmware's param task does it
 * (param_logic.c: paramSet writes the value at the entry's address, then paramNotifyChanged calls the entry's
 * callback). Returns 0, or -1 when the group has no such float parameter. */
int sil_param_set(const char *name, float value)
{
    const struct param_s *q = afotis_cf_param_table();
    for (++q; !(q->type & PARAM_GROUP); ++q) {
        if (strcmp(q->name, name) == 0 && q->type == (PARAM_FLOAT & 0xFF)) {
            *(float *)q->address = value;
            if (q->callback) q->callback();
            return 0;
        }
    }
    return -1;
}

/* the parameter's value as a read through the param interface sees it (NaN when there is none) */
float sil_param_get(const char *name)
{
    const struct param_s *q = afotis_cf_param_table();
    for (++q; !(q->type & PARAM_GROUP); ++q)
        if (strcmp(q->name, name) == 0) return *(const float *)q->address;
    return NAN;
}

#if defined(AFOTIS_CF_TABLES) && !defined(UNIT_TEST_MODE)
#include "log.h"
const struct log_s *afotis_cf_log_table(void);
/* a log variable of the app's group by name, as cflib reads it: at the address its LOG_ADD entry gives */
float sil_log_get(const char *name)
{
    const struct log_s *q = afotis_cf_log_table();
    for (++q; !(q->type & LOG_GROUP); ++q) {
        if (strcmp(q->name, name) == 0)
            return q->type == LOG_FLOAT ? *(const float *)q->address : (float)*(const uint32_t *)q->address;
    }
    return NAN;
}
#else
/* a log variable by name (the firmware's UNIT_TEST_MODE builds no log table: read where the LOG_ADD entries
 * point, the controller's log and counters) */
extern uint32_t afotis_cf_gain_rejects;
float sil_log_get(const char *name)
{
    int i;
    if (strcmp(name, "gain_rej") == 0) return (float)afotis_cf_gain_rejects;
    if (strcmp(name, "rejected") == 0) return (float)afotis_cf_controller()->rejected;
    for (i = 0; i < AFOTIS_N_LOG; ++i)
        if (strcmp(afotis_ctrl_log_names[i], name) == 0) return afotis_ctrl_log(afotis_cf_controller())[i];
    return NAN;
}
#endif

/* the app's controller: the gains in force, its log (the log group's variables) and its memory, copied out */
void sil_ctrl_state(float *gains, float *log, float *mem)
{
    const afotis_ctrl_t *ct = afotis_cf_controller();
    memcpy(gains, afotis_ctrl_gains(ct), sizeof(float) * AFOTIS_N_GAINS);
    memcpy(log, afotis_ctrl_log(ct), sizeof(float) * AFOTIS_N_LOG);
    memcpy(mem, afotis_ctrl_memory(ct), sizeof(float) * AFOTIS_N_MEM);
}

static const float RAD2DEG = 57.29577951308232f;
/* the stabilizer's control_t lives across ticks: a controller that runs at a divided rate leaves it as it was */
static control_t c;

void sil_init(int which)
{
    memset(&c, 0, sizeof c);
    switch (which) {
#ifndef SIL_STANDIN
    case SIL_PID: controllerPidInit(); break;
    case SIL_MELLINGER: controllerMellingerFirmwareInit(); break;
    case SIL_BRESCIANINI: controllerBrescianiniInit(); break;
    case SIL_LEE: controllerLeeFirmwareInit(); break;
#endif
    default: controllerOutOfTreeInit(); break;
    }
}

/* s: x y z | vx vy vz (world) | qx qy qz qw | wx wy wz (body, rad/s) | ax ay az (world, m/s², gravity excluded)
 * p: x y z | vx vy vz | ax ay az | roll pitch yaw (deg) | roll/pitch/yaw rates (deg/s) | qx qy qz qw
 * m: modes of x y z roll pitch yaw quat (stab_mode_t), velocity_body
 * out: the four motor forces (N, firmware motor order M1..M4), the control mode and the raw control_t words */
int sil_step(int which, const float *s, const float *p, const int *m, unsigned stamp, unsigned tick, float f[4],
             float raw[4])
{
    static state_t st;
    static sensorData_t se;
    static setpoint_t sp;
    motors_thrust_uncapped_t unc;
    motors_thrust_pwm_t pwm;
    float qx = s[6], qy = s[7], qz = s[8], qw = s[9];
    float roll = atan2f(2.0f * (qw * qx + qy * qz), 1.0f - 2.0f * (qx * qx + qy * qy));
    float sp_ = 2.0f * (qw * qy - qz * qx);
    float pitch = asinf(sp_ > 1.0f ? 1.0f : (sp_ < -1.0f ? -1.0f : sp_));
    float yaw = atan2f(2.0f * (qw * qz + qx * qy), 1.0f - 2.0f * (qy * qy + qz * qz));
    /* the body z axis in the world, for the accelerometer's specific force */
    float bzx = 2.0f * (qx * qz + qw * qy), bzy = 2.0f * (qy * qz - qw * qx), bzz = 1.0f - 2.0f * (qx * qx + qy * qy);
    int i;

    memset(&st, 0, sizeof st);
    memset(&se, 0, sizeof se);
    memset(&sp, 0, sizeof sp);
    /* as kalmanCoreExternalizeState: degrees, legacy (inverted) pitch, acc in G without gravity */
    st.position.x = s[0]; st.position.y = s[1]; st.position.z = s[2];
    st.velocity.x = s[3]; st.velocity.y = s[4]; st.velocity.z = s[5];
    st.attitude.roll = roll * RAD2DEG; st.attitude.pitch = -pitch * RAD2DEG; st.attitude.yaw = yaw * RAD2DEG;
    st.attitudeQuaternion.x = qx; st.attitudeQuaternion.y = qy; st.attitudeQuaternion.z = qz;
    st.attitudeQuaternion.w = qw;
    st.acc.x = s[13] / 9.81f; st.acc.y = s[14] / 9.81f; st.acc.z = s[15] / 9.81f;
    st.position.timestamp = tick; st.attitude.timestamp = tick;
    (void)which;
    /* gyro in deg/s (body); accelerometer: specific force along the body z axis, in G */
    se.gyro.x = s[10] * RAD2DEG; se.gyro.y = s[11] * RAD2DEG; se.gyro.z = s[12] * RAD2DEG;
    se.acc.x = 0.0f; se.acc.y = 0.0f;
    se.acc.z = (s[13] * bzx + s[14] * bzy + (s[15] + 9.81f) * bzz) / 9.81f;

    sp.timestamp = stamp;
    sp.position.x = p[0]; sp.position.y = p[1]; sp.position.z = p[2];
    sp.velocity.x = p[3]; sp.velocity.y = p[4]; sp.velocity.z = p[5];
    sp.acceleration.x = p[6]; sp.acceleration.y = p[7]; sp.acceleration.z = p[8];
    sp.attitude.roll = p[9]; sp.attitude.pitch = p[10]; sp.attitude.yaw = p[11];
    sp.attitudeRate.roll = p[12]; sp.attitudeRate.pitch = p[13]; sp.attitudeRate.yaw = p[14];
    sp.attitudeQuaternion.x = p[15]; sp.attitudeQuaternion.y = p[16]; sp.attitudeQuaternion.z = p[17];
    sp.attitudeQuaternion.w = p[18];
    sp.mode.x = (stab_mode_t)m[0]; sp.mode.y = (stab_mode_t)m[1]; sp.mode.z = (stab_mode_t)m[2];
    sp.mode.roll = (stab_mode_t)m[3]; sp.mode.pitch = (stab_mode_t)m[4]; sp.mode.yaw = (stab_mode_t)m[5];
    sp.mode.quat = (stab_mode_t)m[6]; sp.velocity_body = m[7] != 0;

    switch (which) {
#ifndef SIL_STANDIN
    case SIL_PID: controllerPid(&c, &sp, &se, &st, tick); break;
    case SIL_MELLINGER: controllerMellingerFirmware(&c, &sp, &se, &st, tick); break;
    case SIL_BRESCIANINI: controllerBrescianini(&c, &sp, &se, &st, tick); break;
    case SIL_LEE: controllerLeeFirmware(&c, &sp, &se, &st, tick); break;
#endif
    default: controllerOutOfTree(&c, &sp, &se, &st, tick); break;
    }
    if (c.controlMode == controlModeLegacy) {
        raw[0] = c.thrust; raw[1] = c.roll; raw[2] = c.pitch; raw[3] = c.yaw;
    } else {
        raw[0] = c.thrustSi; raw[1] = c.torqueX; raw[2] = c.torqueY; raw[3] = c.torqueZ;
    }
    powerDistribution(&c, &unc);
    powerDistributionCap(&unc, &pwm);
    for (i = 0; i < 4; ++i) f[i] = (float)pwm.list[i] / 65535.0f * THRUST_MAX;
    return (int)c.controlMode;
}
