/* Timer1: 16-bit timer/counter with prescaler; TMR1IF on overflow. Counts rising edges
 * on RC0/T1CKI when T1CON.TMR1CS = 1, instruction cycles otherwise. */
#include "emu.h"

static uint64_t last;
static uint8_t prescaled;

static void count(uint32_t n)
{
    uint8_t ratio = (uint8_t)(1u << ((REG(T1CON) >> _T1CON_T1CKPS0_POSN) & 3u));
    uint32_t value = ((uint32_t)REG(TMR1H) << 8) | REG(TMR1L);
    uint32_t total = value + (uint32_t)((prescaled + n) / ratio);
    prescaled = (uint8_t)((prescaled + n) % ratio);
    if (total > 0xFFFFu) {
        REG(PIR1) |= SFR_BIT(PIR1, TMR1IF);
    }
    REG(TMR1L) = (uint8_t)total;
    REG(TMR1H) = (uint8_t)(total >> 8);
}

void timer1_reset(void)
{
    last = emu_now; /* a watchdog reset happens while time goes on */
    prescaled = 0;
}

void timer1_advance(void)
{
    uint64_t elapsed = emu_now - last;
    last = emu_now;
    if (REG_BIT(T1CON, TMR1ON) && !REG_BIT(T1CON, TMR1CS)) {
        count((uint32_t)elapsed);
    }
}

void timer1_edge(bool rising)
{
    if (rising && REG_BIT(T1CON, TMR1ON) && REG_BIT(T1CON, TMR1CS) && !ports_is_output(SFR_ADDR_TRISC, 0)) {
        count(1);
    }
}
