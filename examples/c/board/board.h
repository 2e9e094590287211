/* Board services of the bare-metal C caller (startup.c): semihosting text, file, exit. */
#ifndef BOARD_H
#define BOARD_H

#include <stdint.h>

void board_print(const char *text);
void board_print_u32(uint32_t v);
/* Writes `len` bytes to the host file `path`; 1 on success. */
int board_write_file(const char *path, const void *data, uint32_t len);
void board_exit(int status) __attribute__((noreturn));

#endif
