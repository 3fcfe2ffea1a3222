/* link.ld — bare-metal Cortex-M4F image for the emulated cycle bench (afotis-casadi bench/bench_m4f.py):
   1 MiB flash at 0x08000000, 128 KiB RAM at 0x20000000 (an STM32F405's main SRAM), stack at the top. */
MEMORY
{
  FLASH (rx) : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 128K
}
ENTRY(reset_handler)
_stack_top = ORIGIN(RAM) + LENGTH(RAM);
SECTIONS
{
  .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
  .text : { *(.text*) *(.rodata*) . = ALIGN(4); } > FLASH
  .ARM.exidx : { *(.ARM.exidx*) } > FLASH
  .bench_data : { KEEP(*(.bench_data*)) } > FLASH   /* the bench's recorded inputs, not firmware code */
  _sidata = LOADADDR(.data);
  .data : { _sdata = .; *(.data*) . = ALIGN(4); _edata = .; } > RAM AT > FLASH
  .bss (NOLOAD) : { _sbss = .; *(.bss*) *(COMMON) . = ALIGN(4); _ebss = .; } > RAM
  _end = .;
}
