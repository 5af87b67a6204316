/* TI Stellaris LM3S6965 evaluation board as QEMU's `lm3s6965evb` models it (run with -cpu cortex-m0):
   256 KiB flash at 0x0, 64 KiB SRAM at 0x20000000. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 256K
  RAM   : ORIGIN = 0x20000000, LENGTH = 64K
}
