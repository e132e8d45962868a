/* Board: two quadrature encoders (600 pulses per motor revolution) and their direction
 * latches. Right: A -> RC0/T1CKI (Timer1), left: A -> RA4/T0CKI (Timer0). A 74HC74 per
 * encoder clocks channel B on each rising edge of A; its Q output (1 = reverse) goes to
 * RB1 (right) and RB2 (left). */
#include "emu.h"

typedef struct {
    int64_t quarters; /* shaft position, quarter pulses; phase = quarters mod 4 */
    bool latch;       /* 74HC74 Q */
} encoder_t;

static encoder_t enc[2];

/* Phase 0..3 of the quadrature cycle -> channel levels. Forward (rising phase) A leads B:
 * A rises entering phase 0 with B low; backwards A rises entering phase 1 with B high. */
static bool level_a(int64_t q)
{
    return ((q & 3) == 0) || ((q & 3) == 1);
}

static bool level_b(int64_t q)
{
    return ((q & 3) == 1) || ((q & 3) == 2);
}

static void publish(uint32_t motor)
{
    const encoder_t *e = &enc[motor];
    bool a = level_a(e->quarters);
    if (motor == 0u) {
        ports_set_input(SFR_ADDR_PORTC, 0, a);
        ports_set_input(SFR_ADDR_PORTB, 1, e->latch);
    } else {
        ports_set_input(SFR_ADDR_PORTA, 4, a);
        ports_set_input(SFR_ADDR_PORTB, 2, e->latch);
    }
}

/* The shafts and the latches are board hardware: an MCU reset leaves them as they are. */
void encoder_reset(void)
{
    publish(0);
    publish(1);
}

void emu_set_encoder(uint32_t motor, int64_t quarters)
{
    encoder_t *e;
    if (motor > 1u) {
        return;
    }
    e = &enc[motor];
    while (e->quarters != quarters) {
        bool a_before = level_a(e->quarters);
        bool a_after;
        e->quarters += quarters > e->quarters ? 1 : -1;
        a_after = level_a(e->quarters);
        if (a_after == a_before) {
            continue;
        }
        if (a_after) {
            e->latch = level_b(e->quarters);
        }
        if (motor == 0u) {
            timer1_edge(a_after);
        } else {
            timer0_edge(a_after);
        }
    }
    publish(motor);
}
