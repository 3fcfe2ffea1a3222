/* A minimal stand-in for the Crazyflie firmware's src/modules/interface/param.h, written from its documented
 * macros (PARAM_GROUP_START / PARAM_ADD / PARAM_ADD_WITH_CALLBACK / PARAM_GROUP_STOP and the param_s table they
 * build), for the unit test of the --target crazyflie adapter's parameter group. Not the firmware's file. */
#ifndef STANDIN_PARAM_H
#define STANDIN_PARAM_H
#include <stdint.h>

struct param_s {
  uint8_t type;
  uint8_t extended_type;
  char *name;
  void *address;
  void (*callback)(void);
  void *(*getter)(void);
};

#define PARAM_1BYTE 0x00
#define PARAM_4BYTES 0x02
#define PARAM_TYPE_INT (0x00 << 2)
#define PARAM_TYPE_FLOAT (0x01 << 2)
#define PARAM_SIGNED (0x00 << 3)
#define PARAM_UNSIGNED (0x01 << 3)
#define PARAM_GROUP (0x01 << 7)
#define PARAM_START 1
#define PARAM_STOP 0
#define PARAM_UINT8 (PARAM_1BYTE | PARAM_TYPE_INT | PARAM_UNSIGNED)
#define PARAM_FLOAT (PARAM_4BYTES | PARAM_TYPE_FLOAT | PARAM_SIGNED)

#define PARAM_ADD_FULL(TYPE, NAME, ADDRESS, CALLBACK, DEFAULT_GETTER) \
  { .type = (TYPE) & 0xFF, .extended_type = 0, .name = #NAME, .address = (void *)(ADDRESS), \
    .callback = (void (*)(void))CALLBACK, .getter = (void *(*)(void))DEFAULT_GETTER, },
#define PARAM_ADD(TYPE, NAME, ADDRESS) PARAM_ADD_FULL(TYPE, NAME, ADDRESS, 0, 0)
#define PARAM_ADD_WITH_CALLBACK(TYPE, NAME, ADDRESS, CALLBACK) PARAM_ADD_FULL(TYPE, NAME, ADDRESS, CALLBACK, 0)
#define PARAM_ADD_GROUP(TYPE, NAME, ADDRESS) \
  { .type = TYPE, .name = #NAME, .address = (void *)(ADDRESS), .callback = 0, .getter = 0, },
#ifndef UNIT_TEST_MODE
#define PARAM_GROUP_START(NAME) \
  static struct param_s __params_##NAME[] __attribute__((section(".param." #NAME), used)) = { \
  PARAM_ADD_GROUP(PARAM_GROUP | PARAM_START, NAME, 0x0)
#else
#define PARAM_GROUP_START(NAME) \
  static const struct param_s __params_##NAME[] = { PARAM_ADD_GROUP(PARAM_GROUP | PARAM_START, NAME, 0x0)
#endif
#define PARAM_GROUP_STOP(NAME) PARAM_ADD_GROUP(PARAM_GROUP | PARAM_STOP, stop_##NAME, 0x0) };
#endif
