/* Stand-in for the firmware's controller.h: the out-of-tree controller's three entry points. */
#ifndef STANDIN_CONTROLLER_H
#define STANDIN_CONTROLLER_H
#include "stabilizer_types.h"
void controllerOutOfTreeInit(void);
bool controllerOutOfTreeTest(void);
void controllerOutOfTree(control_t *control, const setpoint_t *setpoint, const sensorData_t *sensors,
                         const state_t *state, const stabilizerStep_t tick);
#endif
