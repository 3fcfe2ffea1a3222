/* bench.c — the emulated bench: BENCH_N steps of the generated controller over recorded states/references
   (bench_data.c), writing the commands to bench_U. The emulator counts the instructions executed while
   bench_in_step is 1. */
#include <stdint.h>
#include "afotis_ctrl.h"
#include "bench_data.h"

volatile uint32_t bench_in_step;
afotis_real bench_U[BENCH_N][4];
int32_t bench_status[BENCH_N];
static afotis_ctrl_t ctrl;

int main(void)
{
    uint32_t k;
    afotis_ctrl_init(&ctrl);
    for (k = 0; k < BENCH_N; ++k) {
        bench_in_step = 1u;
        bench_status[k] = afotis_ctrl_step(&ctrl, bench_states[k], bench_refs[k], bench_U[k]);
        bench_in_step = 0u;
    }
    return 0;
}
