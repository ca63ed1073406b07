/* QEMU mps2-an500 (Cortex-M7): 4 MiB ZBT SSRAM1 at 0 holds the image, 4 MiB SSRAM2/3 at 0x20000000 the data. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}

/* The application's buffers (zeroed by the application when it takes them). */
SECTIONS
{
  .app_ram (NOLOAD) : ALIGN(8)
  {
    *(.app_ram .app_ram.*);
    . = ALIGN(8);
  } > RAM
}
INSERT AFTER .bss;

/* The stack at the bottom of RAM, the statics above it (flip-link's layout): an overflow
   runs down out of the RAM, into the MPU guard region below ORIGIN(RAM) (firmware/src/fault.rs),
   instead of into .bss. 120 KiB, as on the STM32H743, so that the QEMU runs check that budget. */
SECTIONS
{
  .stack (NOLOAD) : ALIGN(8)
  {
    _stack_end = .;
    . += 120K;
    _stack_start = .;
  } > RAM
}
INSERT BEFORE .data;
ASSERT(_stack_end == ORIGIN(RAM), "the stack must start at the start of RAM (its MPU guard lies below it)");
