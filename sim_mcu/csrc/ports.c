/* I/O ports A..E: output latches, TRIS direction registers and the pins the board drives. */
#include "emu.h"

#define NPORTS 5u

static uint8_t latch[NPORTS];
static uint8_t pins_in[NPORTS]; /* levels the board puts on each pin */

static unsigned index_of(uint16_t port_addr)
{
    return (unsigned)(port_addr - SFR_ADDR_PORTA);
}

static uint16_t tris_of(uint16_t port_addr)
{
    return (uint16_t)(port_addr + (SFR_ADDR_TRISA - SFR_ADDR_PORTA));
}

/* A read returns the pin levels: the latch where the pin is an output. */
static uint8_t port_read(uint16_t addr)
{
    uint8_t tris = emu_reg[tris_of(addr)];
    unsigned i = index_of(addr);
    return (uint8_t)((latch[i] & (uint8_t)~tris) | (pins_in[i] & tris));
}

static void port_write(uint16_t addr, uint8_t value)
{
    latch[index_of(addr)] = value;
    emu_raise(EMU_EV_DRIVE); /* the direction pins of the H-bridge are port outputs */
    hbridge_inputs_changed();
}

static void tris_write(uint16_t addr, uint8_t value)
{
    emu_reg[addr] = value;
    emu_raise(EMU_EV_DRIVE);
    hbridge_inputs_changed();
}

void ports_reset(void)
{
    unsigned i;
    for (i = 0; i < NPORTS; i++) {
        uint16_t port = (uint16_t)(SFR_ADDR_PORTA + i);
        latch[i] = 0xFF; /* unknown at power-on (datasheet: xxxx xxxx): taken as the worst, all high */
        pins_in[i] = 0;
        emu_reg[tris_of(port)] = 0xFF; /* every pin an input at power-on */
        emu_bus_hook(port, port_read, port_write);
        emu_bus_hook(tris_of(port), NULL, tris_write);
    }
}

void ports_set_input(uint16_t port_addr, uint8_t bit, bool level)
{
    unsigned i = index_of(port_addr);
    pins_in[i] = (uint8_t)(level ? (pins_in[i] | (1u << bit)) : (pins_in[i] & ~(1u << bit)));
}

bool ports_is_output(uint16_t tris_addr, uint8_t bit)
{
    return (emu_reg[tris_addr] & (1u << bit)) == 0u;
}

uint8_t ports_latch(uint16_t port_addr)
{
    return latch[index_of(port_addr)];
}
