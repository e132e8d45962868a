/* Data EEPROM (256 bytes): EEADR/EEDATA/EECON1 and the 0x55, 0xAA unlock sequence on
 * EECON2. A write completes at once (the chip takes about 4 ms; nothing here waits on it). */
#include <string.h>

#include "emu.h"

static uint8_t data[EMU_EEPROM_SIZE];
static bool loaded;    /* until emu_eeprom_load(), the array is erased (0xFF) */
static uint8_t unlock; /* 0: locked, 1: saw 0x55, 2: saw 0x55 then 0xAA */

static void eecon1_write(uint16_t addr, uint8_t value)
{
    uint8_t wren = SFR_BIT(EECON1, WREN);
    bool program = (value & SFR_BIT(EECON1, EEPGD)) != 0u;

    emu_reg[addr] = (uint8_t)(value & (uint8_t)~(SFR_BIT(EECON1, RD) | SFR_BIT(EECON1, WR)));
    if (program) {
        return; /* program memory access is not modelled */
    }
    if (value & SFR_BIT(EECON1, RD)) {
        REG(EEDATA) = data[REG(EEADR)];
    }
    if ((value & SFR_BIT(EECON1, WR)) && (value & wren) && unlock == 2u) {
        data[REG(EEADR)] = REG(EEDATA);
        REG(PIR2) |= SFR_BIT(PIR2, EEIF);
    }
    unlock = 0;
}

static void eecon2_write(uint16_t addr, uint8_t value)
{
    (void)addr;
    unlock = (value == 0x55u) ? 1u : (value == 0xAAu && unlock == 1u) ? 2u : 0u;
}

static uint8_t eecon2_read(uint16_t addr)
{
    (void)addr;
    return 0; /* EECON2 is not a physical register */
}

void eeprom_reset(void)
{
    if (!loaded) {
        memset(data, 0xFF, sizeof data);
        loaded = true;
    }
    unlock = 0;
    emu_bus_hook(SFR_ADDR_EECON1, NULL, eecon1_write);
    emu_bus_hook(SFR_ADDR_EECON2, eecon2_read, eecon2_write);
}

void emu_eeprom_load(const uint8_t *src)
{
    memcpy(data, src, sizeof data);
    loaded = true;
}

void emu_eeprom_save(uint8_t *out)
{
    memcpy(out, data, sizeof data);
}
