/* 8052 entry point (sdcc). Including isr.h here is what puts the HAL's handlers in the
 * interrupt vector table. */
#include "app.h"
#include "isr.h"

void main(void)
{
    fw_init();
    for (;;) {
        fw_poll();
    }
}
