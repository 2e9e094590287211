/* QEMU mps2-an500 (Cortex-M7) for the bare-metal C caller: the same map as firmware/memory.x.
 *   FLASH  0x00000000 4 MiB  vector table, code, read-only data (blob, inputs)
 *   RAM    0x20000000 4 MiB  .data, .bss, the stack (from the top, growing down)
 *   PSRAM  0x60000000 16 MiB the kernel arena (NOLOAD; the program never relies on its content) */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
  PSRAM : ORIGIN = 0x60000000, LENGTH = 16M
}

ENTRY(reset_handler)

SECTIONS
{
  .vectors : { KEEP(*(.vectors)) } > FLASH
  .text : { *(.text .text.*) } > FLASH
  .rodata : ALIGN(16) { *(.rodata .rodata.*) } > FLASH
  .ARM.exidx : { *(.ARM.exidx .ARM.exidx.*) } > FLASH
  .data : ALIGN(8)
  {
    __data_start = .;
    *(.data .data.*)
    . = ALIGN(8);
    __data_end = .;
  } > RAM AT > FLASH
  __data_load = LOADADDR(.data);
  .bss (NOLOAD) : ALIGN(8)
  {
    __bss_start = .;
    *(.bss .bss.* COMMON)
    . = ALIGN(8);
    __bss_end = .;
  } > RAM
  .psram (NOLOAD) : ALIGN(16)
  {
    __psram_start = .;
  } > PSRAM
  __psram_end = ORIGIN(PSRAM) + LENGTH(PSRAM);
  __stack_top = ORIGIN(RAM) + LENGTH(RAM);
}
