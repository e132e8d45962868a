/* Firmware entry points: the target's main() is `fw_init(); for (;;) fw_poll();`, and the
 * interrupt vector is the HAL's hal_isr(). The emulator calls the same three functions. */
#ifndef APP_H
#define APP_H

void fw_init(void);
void fw_poll(void);

#endif
