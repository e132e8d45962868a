/* CCP1/CCP2 in PWM mode: the 10-bit duty CCPRxL:CCPxCON<5:4> is latched into CCPRxH at
 * the start of each Timer2 period, so a new duty takes effect at the next period. */
#include "emu.h"

static uint16_t latched[2];

static uint16_t written_duty(uint8_t module)
{
    uint8_t con = module == 0u ? REG(CCP1CON) : REG(CCP2CON);
    uint8_t high = module == 0u ? REG(CCPR1L) : REG(CCPR2L);
    return (uint16_t)(((uint16_t)high << 2) | ((con >> 4) & 3u));
}

bool ccp_pwm_mode(uint8_t module)
{
    uint8_t con = module == 0u ? REG(CCP1CON) : REG(CCP2CON);
    return (con & CCP_MODE_PWM) == CCP_MODE_PWM;
}

static void con_write(uint16_t addr, uint8_t value)
{
    emu_reg[addr] = value;
    emu_raise(EMU_EV_DRIVE); /* leaving PWM mode stops the output at once */
    hbridge_inputs_changed();
}

void ccp_reset(void)
{
    latched[0] = 0;
    latched[1] = 0;
    emu_bus_hook(SFR_ADDR_CCP1CON, NULL, con_write);
    emu_bus_hook(SFR_ADDR_CCP2CON, NULL, con_write);
}

void ccp_period_start(void)
{
    uint8_t m;
    for (m = 0; m < 2u; m++) {
        uint16_t duty = written_duty(m);
        if (duty != latched[m]) {
            latched[m] = duty;
            emu_raise(EMU_EV_DRIVE);
        }
    }
    REG(CCPR1H) = (uint8_t)(latched[0] >> 2);
    REG(CCPR2H) = (uint8_t)(latched[1] >> 2);
}

uint16_t ccp_duty(uint8_t module)
{
    return ccp_pwm_mode(module) ? latched[module] : 0u;
}
