/* STM32H743 (RM0433): flash and the RAM blocks this firmware uses.
 *
 * - FLASH, 2 MiB (two 1 MiB banks, contiguous): vector table, code, the model blob and
 *   the keyframe map (.rodata).
 * - RAM = AXI SRAM, 512 KiB, D1 domain, the largest block: .data and .bss, that is the
 *   tracker buffers, the CAT arena and the CAT output frame.
 * - DTCM, 128 KiB, zero wait states, CPU only (no DMA): the whole of it is the stack.
 * - SRAM1, 128 KiB, D2 domain next to DMA1: the DCMI frame buffer (section .sram1,
 *   NOLOAD: written by the DMA before it is read).
 * SRAM2 (128 KiB), SRAM3 (32 KiB), SRAM4 (64 KiB at 0x38000000), ITCM (64 KiB at 0) and
 * the backup SRAM are left free.
 */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 2M
  RAM   : ORIGIN = 0x24000000, LENGTH = 512K
  DTCM  : ORIGIN = 0x20000000, LENGTH = 128K
  SRAM1 : ORIGIN = 0x30000000, LENGTH = 128K
  SRAM2 : ORIGIN = 0x30020000, LENGTH = 128K
  SRAM3 : ORIGIN = 0x30040000, LENGTH = 32K
  SRAM4 : ORIGIN = 0x38000000, LENGTH = 64K
}

/* The stack fills DTCM, growing down from its end. */
_stack_start = ORIGIN(DTCM) + LENGTH(DTCM);
_stack_end = ORIGIN(DTCM);

SECTIONS
{
  .sram1 (NOLOAD) : ALIGN(32)
  {
    *(.sram1 .sram1.*);
    . = ALIGN(32);
  } > SRAM1
}
INSERT AFTER .bss;
