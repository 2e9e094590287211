/* QEMU mps2-an500 (ARM AN500, Cortex-M7) memory map, from QEMU's hw/arm/mps2.c:
 *   0x00000000 .. 0x003fffff  ZBT SSRAM1, 4 MiB: code and read-only data (the "flash";
 *                             QEMU loads the ELF here and boots from its vector table)
 *   0x20000000 .. 0x203fffff  ZBT SSRAM2&3, 4 MiB: .data, .bss and the stack
 *   0x60000000 .. 0x60ffffff  PSRAM, 16 MiB: the kernel arena (section .psram)
 * On QEMU all three are plain RAM; on the FPGA board they differ in speed and bus. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
  PSRAM : ORIGIN = 0x60000000, LENGTH = 16M
}

/* Statics placed with #[link_section = ".psram"]. Not loaded and not zeroed by cortex-m-rt
 * (it zeroes .bss only): main() zeroes __spsram..__epsram before touching any of them. */
SECTIONS
{
  .psram (NOLOAD) : ALIGN(16)
  {
    __spsram = .;
    *(.psram .psram.*);
    . = ALIGN(16);
    __epsram = .;
  } > PSRAM
}
INSERT AFTER .got;
