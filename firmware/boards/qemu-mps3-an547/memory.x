/* QEMU mps3-an547 (Cortex-M55): the image starts in the 512 KiB ITCM at 0 (where the vector
   table must be), which holds the code; the model blob and the keyframe map (section .blobs,
   loaded by QEMU from the image) go to the 2 MiB SRAM at 0x01000000; the data, the
   application's buffers and the stack (the Helium kernels use about 125 KiB of it) to the
   4 MiB SRAM at 0x21000000. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 512K
  BLOBS : ORIGIN = 0x01000000, LENGTH = 2M
  RAM   : ORIGIN = 0x21000000, LENGTH = 4M
}

SECTIONS
{
  .blobs : ALIGN(4)
  {
    KEEP(*(.blobs .blobs.*));
  } > BLOBS
} INSERT AFTER .rodata;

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
   instead of into .bss. 256 KiB: the Helium kernels use about 125 KiB. */
SECTIONS
{
  .stack (NOLOAD) : ALIGN(8)
  {
    _stack_end = .;
    . += 256K;
    _stack_start = .;
  } > RAM
}
INSERT BEFORE .data;
ASSERT(_stack_end == ORIGIN(RAM), "the stack must start at the start of RAM (its MPU guard lies below it)");
