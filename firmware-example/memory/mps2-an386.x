/* Arm MPS2 FPGA image AN386 (Cortex-M4F) as QEMU's `mps2-an386` models it:
   4 MiB ZBT SSRAM1 at 0x0 holds the code, 4 MiB ZBT SSRAM2/3 at 0x20000000 is data RAM. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
