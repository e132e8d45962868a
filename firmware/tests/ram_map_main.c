/* Links the firmware for an 8-bit target (sdcc -mhc08) only to read its memory map, locals
 * included (tests/test_firmware_ram.py): the register bus as stubs, main() as on the PIC. */
#include <stdint.h>

#include "app.h"

uint8_t emu_sfr_read(uint16_t addr)
{
    return (uint8_t)addr;
}

void emu_sfr_write(uint16_t addr, uint8_t value)
{
    (void)addr;
    (void)value;
}

void main(void)
{
    fw_init();
    for (;;) {
        fw_poll();
        fw_isr();
    }
}
