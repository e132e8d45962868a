/* Firmware entry points: the target's main() is `fw_init(); for (;;) fw_poll();` and its
 * interrupt vector calls fw_isr(). The emulator calls the same three functions. */
#ifndef APP_H
#define APP_H

void fw_init(void);
void fw_poll(void);
void fw_isr(void);

#endif
