/* The 8052 HAL's interrupt handlers (hal.c). sdcc builds the vector table in the file that
 * defines main(), so main.c must see these prototypes. They share register bank 1: at
 * one priority level neither can interrupt the other, and the bank saves pushing R0-R7. */
#ifndef MCS51_ISR_H
#define MCS51_ISR_H

#include <8052.h>

void hal_tick_isr(void) __interrupt(TF0_VECTOR) __using(1);
void hal_uart_isr(void) __interrupt(SI0_VECTOR) __using(1);

#endif
