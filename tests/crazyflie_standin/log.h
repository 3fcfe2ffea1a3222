/* A minimal stand-in for the Crazyflie firmware's src/modules/interface/log.h, written from its documented
 * macros (LOG_GROUP_START / LOG_ADD / LOG_GROUP_STOP and the log_s table they build; empty under
 * UNIT_TEST_MODE, as in the firmware), for the unit test of the --target crazyflie adapter's log group. Not the
 * firmware's file. */
#ifndef STANDIN_LOG_H
#define STANDIN_LOG_H
#include <stdint.h>

struct log_s {
  uint8_t type;
  char *name;
  void *address;
};

#define LOG_UINT8 1
#define LOG_UINT32 3
#define LOG_FLOAT 7
#define LOG_GROUP 0x80
#define LOG_START 1
#define LOG_STOP 0

#ifndef UNIT_TEST_MODE
#define LOG_ADD(TYPE, NAME, ADDRESS) { .type = TYPE, .name = #NAME, .address = (void *)(ADDRESS), },
#define LOG_ADD_GROUP(TYPE, NAME, ADDRESS) { .type = TYPE, .name = #NAME, .address = (void *)(ADDRESS), },
#define LOG_GROUP_START(NAME) \
  static const struct log_s __logs_##NAME[] __attribute__((section(".log." #NAME), used)) = { \
  LOG_ADD_GROUP(LOG_GROUP | LOG_START, NAME, 0x0)
#define LOG_GROUP_STOP(NAME) LOG_ADD_GROUP(LOG_GROUP | LOG_STOP, stop_##NAME, 0x0) };
#else
#define LOG_ADD(TYPE, NAME, ADDRESS)
#define LOG_GROUP_START(NAME)
#define LOG_GROUP_STOP(NAME)
#endif
#endif
