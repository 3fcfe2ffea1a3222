/* startup.c — reset handler of the emulated bench image: enable the FPU (CP10/CP11 full access in CPACR),
   copy .data, clear .bss, run main, then stop on a breakpoint the emulator sees. */
#include <stdint.h>

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _stack_top;
int main(void);
void reset_handler(void);

__attribute__((section(".isr_vector"), used))
static const void *const vectors[2] = {(const void *)&_stack_top, (const void *)reset_handler};

void reset_handler(void)
{
    uint32_t *src = &_sidata, *dst = &_sdata;
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20; /* CPACR: CP10, CP11 full access */
    __asm volatile("dsb\n\tisb");
    while (dst < &_edata) *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss; ++dst) *dst = 0;
    main();
    for (;;) __asm volatile("bkpt #0");
}
