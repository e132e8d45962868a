/* Board: one H-bridge per motor. CCP1 (RC2) and RD0 drive the right motor, CCP2 (RC1) and
 * RD1 the left; a high direction pin drives the motor forward. The average voltage is
 * duty / (4 (PR2 + 1)) of the supply: the duty counts Tosc, the period 4 (PR2 + 1) Tosc. */
#include "emu.h"

static double supply_V = 24.0;
static bool input_high[2]; /* a PWM input held high by its port latch, not by its CCP */

static const uint8_t CCP_PIN[2] = {2u, 1u}; /* RC2/CCP1 (right), RC1/CCP2 (left) */

/* Outside PWM mode a CCP pin is a plain port pin: an output there drives the bridge input
 * with the PORTC latch, a full-on drive when the latch is high. */
static bool latch_drives_input(uint8_t motor)
{
    return ports_is_output(SFR_ADDR_TRISC, CCP_PIN[motor]) && !ccp_pwm_mode(motor) &&
           (ports_latch(SFR_ADDR_PORTC) & (1u << CCP_PIN[motor])) != 0u;
}

void hbridge_reset(void)
{
    input_high[0] = false;
    input_high[1] = false;
}

void hbridge_inputs_changed(void)
{
    uint8_t motor;
    for (motor = 0; motor < 2u; motor++) {
        bool high = latch_drives_input(motor);
        if (high && !input_high[motor]) {
            emu_count.bridge_glitches++;
        }
        input_high[motor] = high;
    }
}

void emu_set_supply(double volts)
{
    supply_V = volts;
}

double emu_motor_voltage(uint32_t motor)
{
    uint8_t dir_pin = motor == 0u ? 0u : 1u; /* RD0, RD1 */
    double period = 4.0 * ((double)REG(PR2) + 1.0);
    double fraction;

    if (motor > 1u || !ports_is_output(SFR_ADDR_TRISC, CCP_PIN[motor]) || !ports_is_output(SFR_ADDR_TRISD, dir_pin)) {
        return 0.0; /* an undriven bridge input: the motor coasts */
    }
    if (!ccp_pwm_mode((uint8_t)motor)) {
        fraction = latch_drives_input((uint8_t)motor) ? 1.0 : 0.0;
    } else if (!timer2_running()) {
        return 0.0;
    } else {
        fraction = (double)ccp_duty((uint8_t)motor) / period;
    }
    if (fraction > 1.0) {
        fraction = 1.0; /* a duty beyond the period holds the output high */
    }
    return (ports_latch(SFR_ADDR_PORTD) & (1u << dir_pin)) ? fraction * supply_V : -fraction * supply_V;
}
