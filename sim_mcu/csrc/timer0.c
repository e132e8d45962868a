/* Timer0: 8-bit timer/counter with prescaler; T0IF on overflow. Counts T0CKI edges when
 * OPTION_REG.T0CS = 1, instruction cycles otherwise. */
#include "emu.h"

static uint64_t last;      /* emu_now at the previous advance */
static uint16_t prescaled; /* events counted towards the next increment */

static uint16_t prescale(void)
{
    uint8_t opt = REG(OPTION_REG);
    return (opt & SFR_BIT(OPTION_REG, PSA)) ? 1u : (uint16_t)(2u << (opt & 7u));
}

static void count(uint32_t n)
{
    uint16_t ratio = prescale();
    uint32_t total = (uint32_t)REG(TMR0) + (uint32_t)((prescaled + n) / ratio);
    prescaled = (uint16_t)((prescaled + n) % ratio);
    if (total > 0xFFu) {
        REG(INTCON) |= SFR_BIT(INTCON, TMR0IF);
    }
    REG(TMR0) = (uint8_t)total;
}

static void tmr0_write(uint16_t addr, uint8_t value)
{
    emu_reg[addr] = value;
    prescaled = 0; /* a write to TMR0 clears the prescaler */
}

void timer0_reset(void)
{
    last = emu_now; /* a watchdog reset happens while time goes on */
    prescaled = 0;
    emu_bus_hook(SFR_ADDR_TMR0, NULL, tmr0_write);
}

void timer0_advance(void)
{
    uint64_t elapsed = emu_now - last;
    last = emu_now;
    if (!REG_BIT(OPTION_REG, T0CS)) {
        count((uint32_t)elapsed);
    }
}

void timer0_edge(bool rising)
{
    bool falling_edge_selected = REG_BIT(OPTION_REG, T0SE);
    /* RA4/T0CKI must be an input for the pin to reach the counter. */
    if (REG_BIT(OPTION_REG, T0CS) && !ports_is_output(SFR_ADDR_TRISA, 4) && rising != falling_edge_selected) {
        count(1);
    }
}
