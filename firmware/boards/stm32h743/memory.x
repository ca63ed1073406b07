/* STM32H743 (RM0433): flash and the RAM blocks this firmware uses.
 *
 * - FLASH, 2 MiB (two 1 MiB banks, contiguous): vector table, code, the model blob and
 *   the keyframe map (.rodata).
 * - RAM = DTCM, 128 KiB, zero wait states and never cached: .data, .bss, .uninit (the
 *   small statics, among them the RTT control block and buffer, which the debug probe
 *   reads behind the data cache) and the stack above them.
 * - AXI SRAM, 512 KiB, D1 domain, the largest block: the application's buffers (section
 *   .app_ram: tracker buffers, CAT arena, CAT output; NOLOAD, zeroed by the application).
 * - SRAM1, 128 KiB, D2 domain next to DMA1 (which cannot reach DTCM): the DCMI frame
 *   buffer (section .sram1, NOLOAD: written by the DMA before it is read).
 * SRAM2 (128 KiB), SRAM3 (32 KiB), SRAM4 (64 KiB), ITCM (64 KiB) and the backup SRAM are
 * left free.
 */
MEMORY
{
  FLASH    : ORIGIN = 0x08000000, LENGTH = 2M
  RAM      : ORIGIN = 0x20000000, LENGTH = 128K
  AXI_SRAM : ORIGIN = 0x24000000, LENGTH = 512K
  SRAM1    : ORIGIN = 0x30000000, LENGTH = 128K
  SRAM2    : ORIGIN = 0x30020000, LENGTH = 128K
  SRAM3    : ORIGIN = 0x30040000, LENGTH = 32K
  SRAM4    : ORIGIN = 0x38000000, LENGTH = 64K
}

SECTIONS
{
  .app_ram (NOLOAD) : ALIGN(8)
  {
    *(.app_ram .app_ram.*);
    . = ALIGN(8);
  } > AXI_SRAM

  .sram1 (NOLOAD) : ALIGN(32)
  {
    *(.sram1 .sram1.*);
    . = ALIGN(32);
  } > SRAM1
}
INSERT AFTER .bss;

/* The stack at the bottom of RAM, the statics above it (flip-link's layout): an overflow
   runs down out of the RAM, into the MPU guard region below ORIGIN(RAM) (firmware/src/fault.rs),
   instead of into .bss. 120 KiB of DTCM; the small statics take the other 8 KiB. */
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
