/* Firmware fuzzer: random and mutated byte streams into the emulated MCU's serial port.
 *
 *   fuzz_firmware N SEED [SECONDS]     (stops after N rounds, or SECONDS if given)
 *
 * Each of N rounds boots the firmware, sends a random mix of valid frames (any type, random
 * fields), corrupted frames and garbage at wire speed, runs on, and checks that
 *   - nothing crashes or misbehaves under ASan/UBSan;
 *   - the MCU's STATS receive counters equal those of a reference decoder fed the same bytes
 *     (every bad frame is counted exactly once, under the right counter; the reference is
 *     proto.c on its own, which tests/test_protocol_c.py checks against the Python codec);
 *   - every byte the MCU sends decodes as a valid host-bound frame;
 *   - the motor voltages stay within the supply;
 *   - the application acts on no invalid frame: without a valid PWM in the stream (as the
 *     reference decoder judges it) the motors stay at 0 V, and without any valid frame the
 *     MCU sends nothing but NACKs;
 *   - the firmware still answers GET_STATS afterwards.
 * Deterministic for a given SEED. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "emu_api.h"
#include "proto.h"

#define MAX_STREAM 600u

static uint32_t rng_state;

static uint32_t rnd(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return rng_state;
}

static proto_decoder_t from_mcu;
static unsigned long frames_out;

static void fail(unsigned long round, const char *what)
{
    fprintf(stderr, "fuzz_firmware: round %lu: %s\n", round, what);
    exit(1);
}

/* Run the MCU for `cycles`, decoding all it sends; returns the last STATS seen, if any. */
/* What the stream may make the MCU do: drive a motor (a valid PWM was in it), answer with
 * something other than NACK (a valid frame of any kind was in it). */
static bool may_drive;
static bool may_answer;

static bool run(uint32_t cycles, unsigned long round, uint16_t stats[8])
{
    bool got_stats = false;
    uint64_t end = emu_cycles() + cycles;
    uint8_t out[256];

    while (emu_cycles() < end) {
        uint32_t n;
        uint32_t i;
        (void)emu_run((uint32_t)(end - emu_cycles()));
        (void)emu_take_events();
        if (emu_motor_voltage(0) > 24.0 || emu_motor_voltage(0) < -24.0 || emu_motor_voltage(1) > 24.0 ||
            emu_motor_voltage(1) < -24.0) {
            fail(round, "a motor voltage beyond the supply");
        }
        if (!may_drive && (emu_motor_voltage(0) != 0.0 || emu_motor_voltage(1) != 0.0)) {
            fail(round, "a motor was driven without a valid PWM");
        }
        n = emu_host_recv(out, sizeof out);
        for (i = 0; i < n; i++) {
            proto_result_t r = proto_decoder_push(&from_mcu, out[i]);
            if (r == PROTO_FRAME) {
                frames_out++;
                if (!may_answer && proto_decoder_type(&from_mcu) != PROTO_NACK) {
                    fail(round, "the MCU answered a stream without a valid frame");
                }
                if (proto_decoder_type(&from_mcu) == PROTO_STATS) {
                    unsigned k;
                    for (k = 0; k < 8u; k++) {
                        stats[k] = proto_get_u16(proto_decoder_body(&from_mcu) + 2u * k);
                    }
                    got_stats = true;
                }
            } else if (r != PROTO_NONE) {
                fail(round, "the MCU sent a frame that does not decode");
            }
        }
    }
    return got_stats;
}

static uint32_t send_frame(uint8_t type, const uint8_t *body, uint8_t len, uint8_t *stream, uint32_t at)
{
    uint8_t wire[PROTO_MAX_WIRE];
    uint8_t n = proto_encode(type, (uint8_t)rnd(), body, len, wire, sizeof wire);
    if (at + n > MAX_STREAM) {
        return at;
    }
    memcpy(stream + at, wire, n);
    return at + n;
}

/* A random stream: valid frames of every type, mutated frames, garbage, empty frames. */
static uint32_t make_stream(uint8_t *stream)
{
    static const uint8_t types[] = {PROTO_HELLO, PROTO_CONFIG, PROTO_PWM,    PROTO_STOP, PROTO_GET_STATS,
                                    PROTO_INFO,  PROTO_SAMPLE, PROTO_NACK,   0x00,       0x7E};
    uint32_t at = 0;
    unsigned pieces = 1u + rnd() % 12u;

    while (pieces-- != 0u && at < MAX_STREAM - PROTO_MAX_WIRE) {
        uint8_t body[PROTO_MAX_BODY];
        uint8_t type = types[rnd() % sizeof types];
        int8_t nominal = proto_body_len(type);
        uint8_t len = (uint8_t)(nominal < 0 || rnd() % 8u == 0u ? rnd() % 10u : (uint32_t)nominal);
        uint32_t start = at;
        unsigned i;

        for (i = 0; i < len; i++) {
            body[i] = (uint8_t)rnd();
        }
        if (type == PROTO_CONFIG && len == 3u && rnd() % 2u) {
            body[0] = (uint8_t)(1u + rnd() % 20u); /* mostly valid settings */
            body[1] = (uint8_t)(1u + rnd() % 10u);
            body[2] = (uint8_t)(rnd() % 2u);
        }
        switch (rnd() % 6u) {
        case 0: /* garbage, sometimes ended by a delimiter */
            for (i = rnd() % 40u; i != 0u && at < MAX_STREAM; i--) {
                stream[at++] = (uint8_t)rnd();
            }
            break;
        case 1: /* a frame with one byte changed */
            at = send_frame(type, body, len, stream, at);
            if (at > start) {
                stream[start + rnd() % (at - start)] ^= (uint8_t)(1u + rnd() % 255u);
            }
            break;
        case 2: /* a truncated frame */
            at = send_frame(type, body, len, stream, at);
            if (at > start + 1u) {
                at = start + rnd() % (at - start - 1u);
                stream[at++] = 0;
            }
            break;
        default:
            at = send_frame(type, body, len, stream, at);
            break;
        }
    }
    return at;
}

int main(int argc, char **argv)
{
    unsigned long rounds = argc > 1 ? strtoul(argv[1], NULL, 10) : 200u;
    unsigned long round;
    uint8_t erased[EMU_EEPROM_SIZE];
    double seconds = argc > 3 ? strtod(argv[3], NULL) : 0.0;
    time_t start = time(NULL);
    emu_costs_t costs;

    rng_state = argc > 2 ? (uint32_t)strtoul(argv[2], NULL, 10) * 2654435761u + 1u : 1u;
    memset(erased, 0xFF, sizeof erased);
    /* This checks the receive path's logic, not its speed. At the 8052-derived cost of 565 Tcy
     * a byte the decoder falls behind frames sent back to back (firmware/README.md: the
     * super-loop's budget), and a ring overrun would lose bytes the reference decoder counts;
     * at the hand count's 110 Tcy a byte it keeps up with the line. */
    emu_get_costs(&costs);
    costs.rx_byte = 110;
    costs.rx_frame = 250;
    emu_set_costs(&costs);
    for (round = 0; round < rounds; round++) {
        uint8_t stream[MAX_STREAM + 1];
        uint32_t len = make_stream(stream);
        proto_decoder_t ref;
        uint16_t stats[8];
        uint8_t wire[PROTO_MAX_WIRE];
        uint8_t n;
        uint32_t i;

        if (seconds > 0.0 && difftime(time(NULL), start) >= seconds) {
            break;
        }
        emu_eeprom_load(erased);
        emu_reset();
        proto_decoder_init(&from_mcu, PROTO_RX_HOST);
        proto_decoder_init(&ref, PROTO_RX_MCU);
        stream[len++] = 0; /* end the last candidate, as the flush before HELLO would */
        may_drive = may_answer = false;
        for (i = 0; i < len; i++) {
            if (proto_decoder_push(&ref, stream[i]) == PROTO_FRAME) {
                may_answer = true;
                may_drive = may_drive || proto_decoder_type(&ref) == PROTO_PWM;
            }
        }
        (void)emu_host_send(stream, len);
        (void)run(5000u * (2u + len / 10u), round, stats);
        if (emu_wire_pending() != 0u) {
            fail(round, "the wire did not drain");
        }
        may_answer = true; /* the GET_STATS below is valid */
        n = proto_encode(PROTO_GET_STATS, 0, NULL, 0, wire, sizeof wire);
        (void)emu_host_send(wire, n);
        if (!run(5000u * 60u, round, stats)) {
            fail(round, "no STATS after the stream");
        }
        /* The reference counted the stream; the firmware also counted the GET_STATS itself. */
        if (stats[0] != (uint16_t)(ref.rx_frames + 1u) || stats[1] != ref.crc_errors ||
            stats[2] != ref.framing_errors || stats[3] != 0u || stats[4] != ref.unknown_type ||
            stats[5] != ref.bad_length) {
            fprintf(stderr, "MCU: rx %u crc %u framing %u overruns %u unknown %u length %u; reference: rx %u+1 crc %u "
                            "framing %u unknown %u length %u\n",
                    stats[0], stats[1], stats[2], stats[3], stats[4], stats[5], ref.rx_frames, ref.crc_errors,
                    ref.framing_errors, ref.unknown_type, ref.bad_length);
            fail(round, "STATS disagree with the reference decoder");
        }
    }
    printf("fuzz_firmware: %lu rounds, %lu frames from the MCU, ok\n", round, frames_out);
    return 0;
}
