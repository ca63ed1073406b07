/* QEMU mps3-an547 (Cortex-M55): the vector table must be at 0 (ITCM, 512 KiB), which holds
   the code; the model blob (435 KiB) goes to the 2 MiB SRAM at 0x01000000 (section .blobs,
   loaded there by QEMU from the image); data, bss and the stack to the 4 MiB SRAM at
   0x21000000. */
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
