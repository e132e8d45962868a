/* Board HAL: the firmware's only door to the PIC16F877's peripherals (see README.md for
 * the pin map). Everything above it is plain C that never names a register. */
#ifndef HAL_H
#define HAL_H

#include <stdbool.h>
#include <stdint.h>

#define HAL_PWM_MAX 1023       /* 10-bit duty: PR2 = 255, Timer2 prescale 1 */
#define HAL_ENCODER_CPR 600u   /* A-channel rising edges per motor revolution */
#define HAL_MOTOR_RIGHT 0u     /* CCP1 */
#define HAL_MOTOR_LEFT 1u      /* CCP2 */

/* Configure every peripheral used, then enable interrupts. */
void hal_init(void);
/* The interrupt vector's body: USART receive and the Timer2 time base. */
void hal_isr(void);

/* Milliseconds elapsed since the previous call (from the Timer2 interrupt). */
uint8_t hal_take_ms(void);
/* Restart the millisecond time base now (Timer2 and its accumulator): the next ms
 * ends exactly 1 ms from this call. The current PWM period is cut short once. */
void hal_clock_restart(void);

/* USART: received bytes come from the ISR's ring buffer. */
bool hal_uart_get(uint8_t *byte);
bool hal_uart_tx_ready(void);
void hal_uart_tx(uint8_t byte);
/* Bytes lost since the previous call (hardware OERR or a full ring buffer). */
uint8_t hal_uart_take_overruns(void);

/* Set one motor's duty, −HAL_PWM_MAX..+HAL_PWM_MAX (the caller clamps); positive = forward. */
void hal_pwm_set(uint8_t motor, int16_t duty);

/* Signed encoder pulses of each motor since the previous call, forward positive. */
void hal_encoders_read(int16_t *d_right, int16_t *d_left);

uint8_t hal_eeprom_read(uint8_t addr);
void hal_eeprom_write(uint8_t addr, uint8_t value);

#endif
