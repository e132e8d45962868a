/* Timer2: 8-bit timer with prescaler, period register PR2 and postscaler; TMR2IF after
 * every postscale-th period. Each period start latches the CCP PWM duty cycles. */
#include "emu.h"

static uint64_t last;
static uint8_t prescaled;
static uint8_t postscaled;

static uint8_t prescale(void)
{
    uint8_t bits = (uint8_t)(REG(T2CON) & 3u);
    return bits == 0u ? 1u : bits == 1u ? 4u : 16u;
}

/* A write to TMR2 or T2CON while Timer2 runs restarts the count of the PWM period in progress:
 * with a CCP in PWM mode, that period on its pin is cut short or stretched. */
static void count_cut(void)
{
    if (timer2_running() && (ccp_pwm_mode(0) || ccp_pwm_mode(1))) {
        emu_count.pwm_periods_cut++;
    }
}

/* Writes to T2CON or TMR2 clear the prescaler and postscaler counters. */
static void t2con_write(uint16_t addr, uint8_t value)
{
    count_cut();
    emu_reg[addr] = value;
    prescaled = 0;
    postscaled = 0;
    emu_raise(EMU_EV_DRIVE);
}

static void tmr2_write(uint16_t addr, uint8_t value)
{
    count_cut();
    emu_reg[addr] = value;
    prescaled = 0;
    postscaled = 0;
}

void timer2_reset(void)
{
    last = emu_now; /* a watchdog reset happens while time goes on */
    prescaled = 0;
    postscaled = 0;
    REG(PR2) = 0xFF;
    emu_bus_hook(SFR_ADDR_T2CON, NULL, t2con_write);
    emu_bus_hook(SFR_ADDR_TMR2, NULL, tmr2_write);
}

bool timer2_running(void)
{
    return REG_BIT(T2CON, TMR2ON);
}

uint64_t timer2_cycles_to_flag(void)
{
    uint64_t ratio = prescale();
    uint64_t period = ((uint64_t)REG(PR2) + 1u) * ratio;
    uint8_t postscale = (uint8_t)(((REG(T2CON) >> _T2CON_TOUTPS0_POSN) & 0x0Fu) + 1u);
    /* Counts to the next period start; TMR2 above PR2 wraps through 0xFF first. */
    uint64_t to_start = ((uint64_t)(uint8_t)(REG(PR2) - REG(TMR2)) + 1u) * ratio - prescaled;

    if (!timer2_running()) {
        return UINT64_MAX;
    }
    return to_start + (uint64_t)(postscale - 1u - postscaled) * period;
}

void timer2_advance(void)
{
    uint64_t elapsed = emu_now - last;
    uint8_t ratio;
    uint32_t counts;
    uint8_t postscale;

    last = emu_now;
    if (!timer2_running()) {
        return;
    }
    ratio = prescale();
    counts = (uint32_t)((prescaled + elapsed) / ratio);
    prescaled = (uint8_t)((prescaled + elapsed) % ratio);
    postscale = (uint8_t)(((REG(T2CON) >> _T2CON_TOUTPS0_POSN) & 0x0Fu) + 1u);
    while (counts != 0u) {
        /* Counts left before TMR2 equals PR2 (TMR2 above PR2 wraps through 0xFF first). */
        uint32_t to_match = (uint8_t)(REG(PR2) - REG(TMR2));
        if (counts <= to_match) {
            REG(TMR2) = (uint8_t)(REG(TMR2) + counts);
            break;
        }
        /* The count after the match resets TMR2 and starts a new period. */
        counts -= to_match + 1u;
        REG(TMR2) = 0;
        ccp_period_start();
        if (++postscaled >= postscale) {
            postscaled = 0;
            REG(PIR1) |= SFR_BIT(PIR1, TMR2IF);
        }
    }
}
