/*
 * Start-up and semihosting for the bare-metal C caller on QEMU mps2-an500 (Cortex-M7):
 * the vector table, a reset handler that enables the FPU and sets up .data / .bss before
 * main, and the few semihosting calls the example needs (text out, a file write, exit).
 */
#include "board.h"

#include <stdint.h>

extern uint32_t __data_start, __data_end, __data_load, __bss_start, __bss_end, __stack_top;
int main(void);

static void fault_handler(void) {
    board_print("HARDFAULT\n");
    board_exit(1);
}

void reset_handler(void) {
    /* CPACR: full access to CP10 and CP11 before any floating-point instruction. */
    *(volatile uint32_t *)0xE000ED88 |= 0xFu << 20;
    __asm volatile("dsb\n\tisb" ::: "memory");
    for (uint32_t *s = &__data_load, *d = &__data_start; d < &__data_end;) {
        *d++ = *s++;
    }
    for (uint32_t *d = &__bss_start; d < &__bss_end;) {
        *d++ = 0;
    }
    board_exit(main());
}

/* Initial stack pointer, reset, NMI, HardFault, then unused entries up to SysTick. */
__attribute__((section(".vectors"), used)) static const void *const vectors[16] = {
    &__stack_top, (const void *)reset_handler, (const void *)fault_handler,
    (const void *)fault_handler,
};

/* ARM semihosting: operation in r0, argument in r1, `bkpt 0xAB`, result in r0. */
static int32_t semihost(int32_t op, const void *arg) {
    register int32_t r0 __asm("r0") = op;
    register const void *r1 __asm("r1") = arg;
    __asm volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void board_print(const char *text) { semihost(0x04, text); /* SYS_WRITE0 */ }

void board_print_u32(uint32_t v) {
    char buf[11];
    int i = 10;
    buf[i] = 0;
    do {
        buf[--i] = (char)('0' + v % 10);
        v /= 10;
    } while (v && i > 0);
    board_print(buf + i);
}

static uint32_t str_len(const char *s) {
    uint32_t n = 0;
    while (s[n]) {
        n++;
    }
    return n;
}

int board_write_file(const char *path, const void *data, uint32_t len) {
    const uint32_t open_args[3] = {(uint32_t)path, 6 /* "wb" */, str_len(path)};
    int32_t handle = semihost(0x01, open_args); /* SYS_OPEN */
    if (handle < 0) {
        return 0;
    }
    const uint32_t write_args[3] = {(uint32_t)handle, (uint32_t)data, len};
    int32_t left = semihost(0x05, write_args); /* SYS_WRITE: bytes not written */
    semihost(0x02, &handle);                    /* SYS_CLOSE */
    return left == 0;
}

void board_exit(int status) {
    /* SYS_EXIT with ADP_Stopped_ApplicationExit (QEMU exits 0) or RunTimeErrorUnknown (1). */
    semihost(0x18, (const void *)(uintptr_t)(status == 0 ? 0x20026 : 0x20023));
    for (;;) {
    }
}
