/* PIC16F877 target entry points (XC8). Not part of the emulation image: there the
 * emulator's core plays the reset vector and the interrupt vector. */
#include <xc.h>

#include "app.h"

#pragma config FOSC = HS, WDTE = OFF, PWRTE = ON, BOREN = ON, LVP = OFF, CPD = OFF, WRT = OFF, CP = OFF

void __interrupt() isr(void)
{
    fw_isr();
}

void main(void)
{
    fw_init();
    for (;;) {
        fw_poll();
    }
}
