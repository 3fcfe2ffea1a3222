/* A minimal stand-in for the Crazyflie firmware's src/modules/interface/stabilizer_types.h, written from its
 * documented field names and units (only what the generated adapter reads or writes), for the unit test of
 * the --target crazyflie adapter. Not the firmware's file. */
#ifndef STANDIN_STABILIZER_TYPES_H
#define STANDIN_STABILIZER_TYPES_H
#include <stdbool.h>
#include <stdint.h>

typedef union { struct { float x, y, z; }; float axis[3]; } Axis3f;
typedef struct { uint32_t timestamp; float roll, pitch, yaw; } attitude_t;            /* deg */
struct vec3_s { uint32_t timestamp; float x, y, z; };
typedef struct vec3_s point_t, velocity_t, acc_t, jerk_t;
typedef struct { union { struct { float q0, q1, q2, q3; }; struct { float x, y, z, w; }; }; } quaternion_t;
typedef struct { float pressure, temperature, asl; } baro_t;
typedef struct { Axis3f acc, gyro, mag; baro_t baro; uint64_t interruptTimestamp; } sensorData_t; /* gyro deg/s */
typedef struct { attitude_t attitude; quaternion_t attitudeQuaternion; point_t position; velocity_t velocity;
                 acc_t acc; } state_t;  /* attitude deg, legacy CF2 (pitch inverted) */
typedef enum { controlModeLegacy = 0, controlModeForceTorque = 1, controlModeForce = 2 } control_mode_t;
typedef struct {
  union {
    struct { int16_t roll, pitch, yaw; float thrust; };
    struct { float thrustSi; union { float torque[3]; struct { float torqueX, torqueY, torqueZ; }; }; };
    float normalizedForces[4];
  };
  control_mode_t controlMode;
} control_t;
typedef enum { modeDisable = 0, modeAbs, modeVelocity } stab_mode_t;
typedef struct { stab_mode_t x, y, z, roll, pitch, yaw, quat; } setpoint_mode_t;
typedef struct {
  uint32_t timestamp;
  attitude_t attitude, attitudeRate;  /* deg, deg/s */
  quaternion_t attitudeQuaternion;
  float thrust;
  point_t position; velocity_t velocity; acc_t acceleration; jerk_t jerk;
  bool velocity_body;
  setpoint_mode_t mode;
} setpoint_t;
typedef uint32_t stabilizerStep_t;
#endif
