/* QEMU mps2-an386 (Cortex-M4): code in ZBT SSRAM1 at 0x0, data in SSRAM2 at 0x20000000.
 * RAM is deliberately limited to 256 KiB, the issue's hard budget for all static state
 * plus stack: the link fails if .data + .bss outgrow it. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 256K
}
