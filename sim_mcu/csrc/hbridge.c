/* Board: one H-bridge per motor. CCP1 (RC2) and RD0 drive the right motor, CCP2 (RC1) and
 * RD1 the left; a high direction pin drives the motor forward. The average voltage is
 * duty / (4 (PR2 + 1)) of the supply: the duty counts Tosc, the period 4 (PR2 + 1) Tosc. */
#include "emu.h"

static double supply_V = 24.0;

void hbridge_reset(void)
{
}

void emu_set_supply(double volts)
{
    supply_V = volts;
}

double emu_motor_voltage(uint32_t motor)
{
    uint8_t ccp_pin = motor == 0u ? 2u : 1u; /* RC2/CCP1, RC1/CCP2 */
    uint8_t dir_pin = motor == 0u ? 0u : 1u; /* RD0, RD1 */
    double period = 4.0 * ((double)REG(PR2) + 1.0);
    double fraction;

    if (motor > 1u || !timer2_running() || !ports_is_output(SFR_ADDR_TRISC, ccp_pin) ||
        !ports_is_output(SFR_ADDR_TRISD, dir_pin)) {
        return 0.0; /* an undriven bridge input: the motor coasts */
    }
    fraction = (double)ccp_duty((uint8_t)motor) / period;
    if (fraction > 1.0) {
        fraction = 1.0; /* a duty beyond the period holds the output high */
    }
    return (ports_latch(SFR_ADDR_PORTD) & (1u << dir_pin)) ? fraction * supply_V : -fraction * supply_V;
}
