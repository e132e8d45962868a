/* The emulator's chunk loop: the MCU and the plant alongside it (emu_api.h). One call runs
 * the chunks of a whole control period; in Python, the loop around each chunk cost more
 * than the chunk. */
#include "emu.h"

#define ANGLE_LIMIT 9.0e18 /* quarters: far beyond any run, inside int64_t */

/* math.floor, for the encoder's range (an image has no libm) */
static int64_t floor_to_int(double x)
{
    const int64_t t = (int64_t)x;
    return (double)t > x ? t - 1 : t;
}

uint32_t emu_machine_run(emu_machine_t *m, uint32_t chunks, uint32_t chunk_cycles, uint8_t *out, uint32_t cap,
                         uint32_t *out_len)
{
    uint32_t done;
    if (*out_len > cap) {
        *out_len = cap; /* nothing is written past out[cap - 1] */
    }
    for (done = 0; done < chunks;) {
        /* Read before each chunk: a change of duty or direction raises EMU_EV_DRIVE, which
         * ends the chunk, so the plant sees each voltage from the moment it is latched. */
        const double u_r = emu_motor_voltage(0u), u_l = emu_motor_voltage(1u);
        uint32_t cycles, events, delimiter = 0u;

        emu_set_encoder(0u, m->quarters[0]);
        emu_set_encoder(1u, m->quarters[1]);
        cycles = emu_run(chunk_cycles);
        events = emu_take_events();
        m->cycles += cycles;
        done++;
        if (!m->started && (u_r != 0.0 || u_l != 0.0)) {
            m->started = 1u;
        }
        if (m->started) {
            double angles[2];
            double q_r, q_l;
            if (m->plant_step(m->plant, (double)cycles / (double)EMU_TCY_HZ, u_r, u_l, angles) != 0) {
                m->failed = EMU_MACHINE_PLANT_FAILED;
                return done;
            }
            q_r = angles[0] * m->quarters_per_rad;
            q_l = angles[1] * m->quarters_per_rad;
            if (!(q_r > -ANGLE_LIMIT && q_r < ANGLE_LIMIT && q_l > -ANGLE_LIMIT && q_l < ANGLE_LIMIT)) {
                m->failed = EMU_MACHINE_ANGLE_INVALID; /* NaN or diverged */
                return done;
            }
            m->quarters[0] = floor_to_int(q_r);
            m->quarters[1] = floor_to_int(q_l);
        }
        if (events & EMU_EV_TX_BYTE) {
            const uint32_t start = *out_len;
            uint32_t i;
            *out_len += emu_host_recv(out + start, cap - start);
            for (i = start; i < *out_len; i++) {
                delimiter |= out[i] == 0u;
            }
        }
        if (delimiter || *out_len == cap) {
            break;
        }
    }
    return done;
}
