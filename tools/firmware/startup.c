/*
 * Minimal Cortex-M startup for the QEMU mps2 boards (an386: Cortex-M4F, an500: Cortex-M7).
 *
 * Debian's newlib ships no Cortex-M vector table or linker script, so this file provides the
 * vector table and the reset handler: it enables the FPU (CPACR, before any floating-point
 * instruction), copies .data from flash, zeroes .bss, opens the semihosting handles and runs
 * main(); exit() reports main's status to QEMU, which becomes QEMU's exit code.  Faults end the
 * run with status 99 so that a crash can never look like a pass.  Link with link.ld and
 * --specs=rdimon.specs -nostartfiles.
 */
#include <stdint.h>
#include <stdlib.h>

extern int main(void);
extern void initialise_monitor_handles(void);

extern uint32_t __data_load__, __data_start__, __data_end__, __bss_start__, __bss_end__, __stack_top__;

#define CPACR (*(volatile uint32_t *)0xE000ED88u)
#define CPACR_CP10_CP11_FULL (0xFu << 20)

void Reset_Handler(void);
void Fault_Handler(void);

void Reset_Handler(void)
{
    uint32_t *src = &__data_load__;
    uint32_t *dst;
    CPACR |= CPACR_CP10_CP11_FULL;
    __asm__ volatile("dsb\n\tisb" ::: "memory");
    for (dst = &__data_start__; dst < &__data_end__;) {
        *dst++ = *src++;
    }
    for (dst = &__bss_start__; dst < &__bss_end__;) {
        *dst++ = 0u;
    }
    initialise_monitor_handles();
    exit(main());
}

/* What crti.o would provide; exit() runs __libc_fini_array, which calls _fini. */
void _init(void);
void _fini(void);
void _init(void) {}
void _fini(void) {}

void Fault_Handler(void)
{
    exit(99);
}

typedef void (*vector)(void);

__attribute__((section(".vectors"), used)) static const vector vectors[16] = {
    (vector)(uintptr_t)&__stack_top__,
    Reset_Handler,
    Fault_Handler, /* NMI */
    Fault_Handler, /* HardFault */
    Fault_Handler, /* MemManage */
    Fault_Handler, /* BusFault */
    Fault_Handler, /* UsageFault */
    0, 0, 0, 0,
    Fault_Handler, /* SVCall */
    Fault_Handler, /* DebugMon */
    0,
    Fault_Handler, /* PendSV */
    Fault_Handler, /* SysTick */
};
