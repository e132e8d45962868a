/* PIC16F877 HAL at 20 MHz: the only file that names special function registers. */
#include "hal.h"

#include "pic16f877.h"
#include "ring.h"

#define RD(r) SFR_RD(r)
#define WR(r, v) SFR_WR(r, v)
#define SET(r, b) WR(r, RD(r) | SFR_BIT(r, b))
#define CLR(r, b) WR(r, RD(r) & (uint8_t)~SFR_BIT(r, b))
#define TST(r, b) ((RD(r) & SFR_BIT(r, b)) != 0u)

#define TCY_PER_MS 5000u        /* Fosc/4 = 5 MHz */
#define TMR2_PERIOD_TCY 256u    /* (PR2 + 1) * prescale = 256 * 1: 51.2 us, 19.53 kHz PWM */
#define SPBRG_115200 10u        /* BRGH = 1: 20 MHz / (16 * 11) = 113,636 baud */
#define PORTB_DIR_RIGHT 0x02u   /* RB1: right direction latch, 1 = reverse */
#define PORTB_DIR_LEFT 0x04u    /* RB2: left direction latch, 1 = reverse */
#define PORTD_FWD_RIGHT 0x01u   /* RD0: right H-bridge direction, 1 = forward */
#define PORTD_FWD_LEFT 0x02u    /* RD1: left H-bridge direction, 1 = forward */

static ring_t rx_ring;
static volatile uint16_t ms_acc_tcy;   /* Timer2 time not yet counted as a whole ms */
static volatile uint8_t ms_pending;
static volatile uint8_t rx_lost;
static uint8_t tmr0_last;
static uint16_t tmr1_last;
static uint8_t portd_shadow;           /* avoids read-modify-write on the output latch */
static int16_t reversal_duty[2];       /* a reversed duty waiting for the bridge to idle */
static volatile uint8_t reversal_wait[2]; /* Timer2 interrupts to wait before applying it */

static void finish_reversals(void);

void hal_init(void)
{
    ring_init(&rx_ring);
    ms_acc_tcy = 0;
    ms_pending = 0;
    rx_lost = 0;
    portd_shadow = 0;
    reversal_wait[0] = 0;
    reversal_wait[1] = 0;

    WR(ADCON1, 0x06);          /* PORTA and PORTE digital */
    WR(TRISA, 0xFF);           /* RA4/T0CKI: left encoder A */
    WR(TRISB, 0xFF);           /* RB1, RB2: direction latches */
    WR(PORTD, 0x00);
    WR(TRISD, 0xFC);           /* RD0, RD1: H-bridge direction outputs */
    WR(TRISC, 0xC1);           /* RC7/RX, RC6/TX (USART), RC0/T1CKI in; RC1/CCP2, RC2/CCP1 out */

    /* TMR0 counts rising edges on T0CKI, no prescaler (PSA to the WDT), pull-ups off. */
    WR(OPTION_REG, SFR_BIT(OPTION_REG, nRBPU) | SFR_BIT(OPTION_REG, T0CS) | SFR_BIT(OPTION_REG, PSA));
    WR(TMR0, 0);
    /* TMR1 counts rising edges on T1CKI, synchronised, prescale 1:1. */
    WR(TMR1H, 0);
    WR(TMR1L, 0);
    WR(T1CON, SFR_BIT(T1CON, TMR1CS) | SFR_BIT(T1CON, TMR1ON));
    tmr0_last = 0;
    tmr1_last = 0;

    /* 10-bit PWM on CCP1/CCP2, Timer2 prescale 1, postscale 1: an interrupt each period. */
    WR(PR2, 0xFF);
    WR(CCPR1L, 0);
    WR(CCPR2L, 0);
    WR(CCP1CON, CCP_MODE_PWM);
    WR(CCP2CON, CCP_MODE_PWM);
    WR(T2CON, SFR_BIT(T2CON, TMR2ON));

    WR(SPBRG, SPBRG_115200);
    WR(TXSTA, SFR_BIT(TXSTA, TXEN) | SFR_BIT(TXSTA, BRGH));
    WR(RCSTA, SFR_BIT(RCSTA, SPEN) | SFR_BIT(RCSTA, CREN));

    WR(PIE1, SFR_BIT(PIE1, RCIE) | SFR_BIT(PIE1, TMR2IE));
    WR(INTCON, SFR_BIT(INTCON, GIE) | SFR_BIT(INTCON, PEIE));
}

void hal_isr(void)
{
    while (TST(PIR1, RCIF)) {
        if (!ring_put(&rx_ring, RD(RCREG))) {
            rx_lost++;
        }
    }
    /* OERR: a byte arrived with the 2-byte FIFO full and was lost; the receiver stays
     * stopped until CREN is cleared, which also clears OERR. */
    if (TST(RCSTA, OERR)) {
        rx_lost++;
        CLR(RCSTA, CREN);
        SET(RCSTA, CREN);
    }
    if (TST(PIR1, TMR2IF)) {
        CLR(PIR1, TMR2IF);
        finish_reversals();
        ms_acc_tcy += TMR2_PERIOD_TCY;
        if (ms_acc_tcy >= TCY_PER_MS) {
            ms_acc_tcy -= TCY_PER_MS;
            ms_pending++;
        }
    }
}

/* The ISR updates these counters; read-and-clear them with interrupts off. */
static uint8_t take_atomic(volatile uint8_t *counter)
{
    uint8_t value;
    CLR(INTCON, GIE);
    value = *counter;
    *counter = 0;
    SET(INTCON, GIE);
    return value;
}

uint8_t hal_take_ms(void)
{
    return take_atomic(&ms_pending);
}

void hal_clock_restart(void)
{
    CLR(INTCON, GIE);
    WR(TMR2, 0); /* also clears the prescaler and postscaler */
    CLR(PIR1, TMR2IF);
    ms_acc_tcy = 0;
    ms_pending = 0;
    SET(INTCON, GIE);
}

uint8_t hal_uart_take_overruns(void)
{
    return take_atomic(&rx_lost);
}

bool hal_uart_get(uint8_t *byte)
{
    return ring_get(&rx_ring, byte);
}

bool hal_uart_tx_ready(void)
{
    return TST(PIR1, TXIF);
}

void hal_uart_tx(uint8_t byte)
{
    WR(TXREG, byte);
}

static void write_duty(uint8_t motor, uint16_t mag)
{
    uint8_t dc_low = (uint8_t)((mag & 3u) << 4);
    uint8_t dc_high = (uint8_t)(mag >> 2);

    if (motor == HAL_MOTOR_RIGHT) {
        WR(CCPR1L, dc_high);
        WR(CCP1CON, CCP_MODE_PWM | dc_low);
    } else {
        WR(CCPR2L, dc_high);
        WR(CCP2CON, CCP_MODE_PWM | dc_low);
    }
}

static uint16_t magnitude(int16_t duty)
{
    return (uint16_t)(duty < 0 ? -duty : duty);
}

static uint8_t direction_pin(uint8_t motor)
{
    return motor == HAL_MOTOR_RIGHT ? PORTD_FWD_RIGHT : PORTD_FWD_LEFT;
}

static void set_direction(uint8_t motor, bool forward)
{
    uint8_t pin = direction_pin(motor);
    portd_shadow = (uint8_t)(forward ? (portd_shadow | pin) : (portd_shadow & (uint8_t)~pin));
    WR(PORTD, portd_shadow);
}

/* True unless both the duty in force (CCPRxH, latched) and the one written (CCPRxL) are
 * below 4/1023: only then can the direction flip at once without a glitch. */
static bool bridge_driven(uint8_t motor)
{
    if (motor == HAL_MOTOR_RIGHT) {
        return RD(CCPR1H) != 0u || RD(CCPR1L) != 0u;
    }
    return RD(CCPR2H) != 0u || RD(CCPR2L) != 0u;
}

/* Timer2 interrupt: a reversal waiting for its zero duty to have run a whole period. */
static void finish_reversals(void)
{
    uint8_t motor;
    for (motor = 0; motor < 2u; motor++) {
        if (reversal_wait[motor] != 0u && --reversal_wait[motor] == 0u) {
            set_direction(motor, reversal_duty[motor] > 0);
            write_duty(motor, magnitude(reversal_duty[motor]));
        }
    }
}

void hal_pwm_set(uint8_t motor, int16_t duty)
{
    bool forward_now = (portd_shadow & direction_pin(motor)) != 0u;

    CLR(INTCON, GIE);
    reversal_wait[motor] = 0;
    /* The direction pin acts at once but a duty only from the next PWM period. A stop keeps
     * the direction; a reversal zeroes the duty first and lets the Timer2 interrupt set the
     * direction and the new duty once the zero has held a whole period (the second interrupt
     * from now: the first may be one already pending), so the bridge never drives the new
     * direction at the old duty. */
    if (duty != 0 && (duty > 0) != forward_now && bridge_driven(motor)) {
        write_duty(motor, 0);
        reversal_duty[motor] = duty;
        reversal_wait[motor] = 2;
    } else {
        if (duty != 0) {
            set_direction(motor, duty > 0);
        }
        write_duty(motor, magnitude(duty));
    }
    SET(INTCON, GIE);
}

void hal_encoders_read(int16_t *d_right, int16_t *d_left)
{
    uint8_t t0 = RD(TMR0);
    uint8_t hi = RD(TMR1H);
    uint8_t lo = RD(TMR1L);
    uint8_t portb;
    uint16_t t1;
    uint8_t pulses_left;
    uint16_t pulses_right;

    if (RD(TMR1H) != hi) { /* TMR1L rolled over between the two reads */
        hi = RD(TMR1H);
        lo = RD(TMR1L);
    }
    t1 = (uint16_t)(((uint16_t)hi << 8) | lo);
    portb = RD(PORTB);

    pulses_left = (uint8_t)(t0 - tmr0_last);
    pulses_right = (uint16_t)(t1 - tmr1_last);
    tmr0_last = t0;
    tmr1_last = t1;
    /* Fewer than 32768 pulses pass between two reads (one read per ms). */
    *d_right = (portb & PORTB_DIR_RIGHT) ? (int16_t)-(int16_t)pulses_right : (int16_t)pulses_right;
    *d_left = (portb & PORTB_DIR_LEFT) ? (int16_t)-(int16_t)pulses_left : (int16_t)pulses_left;
}

uint8_t hal_eeprom_read(uint8_t addr)
{
    WR(EEADR, addr);
    CLR(EECON1, EEPGD);
    SET(EECON1, RD);
    return RD(EEDATA);
}

void hal_eeprom_write(uint8_t addr, uint8_t value)
{
    bool gie = TST(INTCON, GIE);

    while (TST(EECON1, WR)) {
        /* a previous write is still in progress */
    }
    WR(EEADR, addr);
    WR(EEDATA, value);
    CLR(EECON1, EEPGD);
    SET(EECON1, WREN);
    CLR(INTCON, GIE);          /* the unlock sequence must not be interrupted */
    WR(EECON2, 0x55);
    WR(EECON2, 0xAA);
    SET(EECON1, WR);
    if (gie) {
        SET(INTCON, GIE);
    }
    CLR(EECON1, WREN);
}
