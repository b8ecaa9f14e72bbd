/* QEMU's mps2-an500 (hw/arm/mps2.c): ZBT SSRAM1 at 0 (4 MiB, the code), ZBT SSRAM 2&3 at
   0x20000000 (4 MiB, data and stack), PSRAM at 0x60000000 (16 MiB). */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
