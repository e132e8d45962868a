/* libFuzzer target: the firmware's whole receive path on the emulated PIC16F877 (`make fuzz`;
 * clang's -fsanitize=fuzzer). USART bytes go in at wire speed (emu_host_send); the firmware runs
 * (emu_run) with its interrupt, ring, decoder and application; its frames come out.
 *
 * An input is a list of pieces, each a control byte and up to 63 bytes for the wire:
 *   bits 0-5: how many bytes follow; bits 6-7: what then: 0 run until the wire is drained,
 *   1 and one more default period (16 ms), 2 and 100 ms (past the default watchdog),
 *   3 power-cycle the MCU once the bytes are taken (emu_reset; the EEPROM stays).
 * After the last piece the MCU is left to send what it owes, then asked GET_STATS.
 *
 * Under ASan and UBSan, each boot is checked against a reference decoder (proto.c on its own)
 * fed the same bytes:
 *   - every byte the MCU sends decodes as a host-bound frame, and the frames' seq counts up by one;
 *   - with no valid frame received it sends nothing but NACKs, and with no valid PWM received the
 *     motors stay at 0 V, unless bytes were lost to an overrun in that boot (the rest of the
 *     bytes can then make a frame the reference never saw: STATS is asked before the boot ends);
 *     the motors never go beyond the 24 V supply;
 *   - INFO says protocol 1, pwm_max 1000, encoder_cpr 600 and the boot count as boot_id;
 *   - SAMPLE ticks only go forward;
 *   - the final STATS equal the reference's counts (each bad frame counted once, under the right
 *     counter) when no byte was lost to an overrun, and count no more candidates than it when
 *     some were; never more watchdog trips or late commands than valid PWMs.
 * A violation aborts, which libFuzzer reports as a crash with the input saved. */
#include <stdbool.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "emu_api.h"
#include "proto.h"

#define CYCLES_PER_MS (EMU_TCY_HZ / 1000u)
#define PIECE_LEN_MASK 0x3Fu
#define SUPPLY_V 24.0
#define SETTLE_MS 2u      /* after the wire drains: the super-loop empties the ring */
#define OWED_MS 12u       /* enough to send a NACK, an INFO and a STATS between SAMPLEs */
#define STATS_WAIT_MS 100u
#define BOOT_ID_0 0u      /* an erased EEPROM's boot counter (0xFFFF) plus the first boot */

static const uint32_t run_after_ms[3] = {0u, 16u, 100u};

static struct {
    proto_decoder_t from_mcu; /* the MCU's frames, as the host decodes them */
    proto_decoder_t ref;      /* the bytes sent to the MCU, as the reference judges them */
    uint16_t boots;           /* power cycles in this input: the expected boot_id */
    bool seq_known;
    uint8_t next_seq;
    bool tick_known;
    uint16_t last_tick;
    unsigned valid_frames;
    unsigned valid_pwms;
    bool unexplained; /* this boot answered or drove with no valid frame or PWM received */
    bool got_stats;
    uint16_t stats[8];
} s;

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static void require(bool ok)
{
    if (!ok) {
        abort();
    }
}

static void boot(void)
{
    proto_decoder_init(&s.from_mcu, PROTO_RX_HOST);
    proto_decoder_init(&s.ref, PROTO_RX_MCU);
    s.seq_known = s.tick_known = false;
    s.valid_frames = s.valid_pwms = 0;
    s.unexplained = false;
    emu_reset();
}

static void on_mcu_frame(void)
{
    uint8_t type = proto_decoder_type(&s.from_mcu);
    const uint8_t *body = proto_decoder_body(&s.from_mcu);
    unsigned k;

    require(!s.seq_known || proto_decoder_seq(&s.from_mcu) == s.next_seq);
    s.seq_known = true;
    s.next_seq = (uint8_t)(proto_decoder_seq(&s.from_mcu) + 1u);
    s.unexplained |= s.valid_frames == 0u && type != PROTO_NACK;
    switch (type) {
    case PROTO_INFO:
        require(body[0] == PROTO_VERSION && proto_get_u16(&body[3]) == (uint16_t)(BOOT_ID_0 + s.boots));
        require(proto_get_u16(&body[8]) == 1000u && proto_get_u16(&body[10]) == 600u);
        break;
    case PROTO_SAMPLE: {
        uint16_t tick = proto_get_u16(&body[0]);
        require(!s.tick_known || (uint16_t)(tick - s.last_tick - 1u) < 0x8000u);
        s.tick_known = true;
        s.last_tick = tick;
        break;
    }
    case PROTO_STATS:
        for (k = 0; k < 8u; k++) {
            s.stats[k] = proto_get_u16(&body[2u * k]);
        }
        s.got_stats = true;
        break;
    default:
        break;
    }
}

/* Run the MCU for at least `cycles`, checking all it does; stops early at a STATS if asked to. */
static void run(uint64_t cycles, bool until_stats)
{
    uint64_t end = emu_cycles() + cycles;
    uint8_t out[64];

    while (emu_cycles() < end && !(until_stats && s.got_stats)) {
        double v_r, v_l;
        uint32_t n, i;

        (void)emu_run((uint32_t)(end - emu_cycles()));
        (void)emu_take_events();
        v_r = emu_motor_voltage(0);
        v_l = emu_motor_voltage(1);
        require(v_r <= SUPPLY_V && v_r >= -SUPPLY_V && v_l <= SUPPLY_V && v_l >= -SUPPLY_V);
        s.unexplained |= s.valid_pwms == 0u && (v_r != 0.0 || v_l != 0.0);
        n = emu_host_recv(out, sizeof out);
        for (i = 0; i < n; i++) {
            proto_result_t r = proto_decoder_push(&s.from_mcu, out[i]);
            require(r == PROTO_NONE || r == PROTO_FRAME);
            if (r == PROTO_FRAME) {
                on_mcu_frame();
            }
        }
    }
}

/* Candidates a STATS counted: valid frames and every kind of error but overruns. */
static unsigned long candidates(const uint16_t stats[8])
{
    return (unsigned long)stats[0] + stats[1] + stats[2] + stats[4] + stats[5];
}

static unsigned long candidates_seen(const proto_decoder_t *d)
{
    return (unsigned long)d->rx_frames + d->crc_errors + d->framing_errors + d->unknown_type + d->bad_length;
}

/* The bytes onto the wire, and into the reference: what it accepts, the MCU may act on. */
static void send(const uint8_t *bytes, size_t n)
{
    size_t i;

    for (i = 0; i < n; i++) {
        if (proto_decoder_push(&s.ref, bytes[i]) == PROTO_FRAME) {
            s.valid_frames++;
            s.valid_pwms += proto_decoder_type(&s.ref) == PROTO_PWM;
        }
    }
    require(emu_host_send(bytes, (uint32_t)n) == n);
    while (emu_wire_pending() != 0u) {
        run(CYCLES_PER_MS, false);
    }
    run((uint64_t)SETTLE_MS * CYCLES_PER_MS, false);
}

/* Let the MCU send what it owes, then ask GET_STATS and wait for the answer (into s.stats). */
static void query_stats(void)
{
    static const uint8_t delimiter = 0x00u;
    uint8_t wire[PROTO_MAX_WIRE];
    uint8_t n = proto_encode(PROTO_GET_STATS, 0, NULL, 0, wire, sizeof wire);

    run((uint64_t)OWED_MS * CYCLES_PER_MS, false);
    send(&delimiter, 1); /* ends a candidate the input left open, as a host's flush would */
    /* That candidate may be a GET_STATS of the input's: its STATS, with fewer frames counted,
     * must not pass for the answer to ours. */
    run((uint64_t)OWED_MS * CYCLES_PER_MS, false);
    s.got_stats = false;
    send(wire, n);
    run((uint64_t)STATS_WAIT_MS * CYCLES_PER_MS, true);
    require(s.got_stats);
}

/* What this boot did unexplained needs bytes lost to an overrun (STATS, before the boot ends). */
static void check_explained(void)
{
    if (s.unexplained) {
        query_stats();
        require(s.stats[3] != 0u);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    uint8_t erased[EMU_EEPROM_SIZE];
    size_t at = 0;

    memset(erased, 0xFF, sizeof erased);
    emu_eeprom_load(erased);
    s.boots = 0;
    boot();
    while (at < size) {
        uint8_t control = data[at++];
        size_t len = control & PIECE_LEN_MASK;
        uint8_t then = (uint8_t)(control >> 6);

        if (len > size - at) {
            len = size - at;
        }
        send(data + at, len);
        at += len;
        if (then == 3u) {
            check_explained();
            s.boots++;
            boot();
        } else {
            run((uint64_t)run_after_ms[then] * CYCLES_PER_MS, false);
        }
    }
    query_stats();
    require(!s.unexplained || s.stats[3] != 0u);
    if (s.stats[3] == 0u) {
        require(s.stats[0] == s.ref.rx_frames && s.stats[1] == s.ref.crc_errors &&
                s.stats[2] == s.ref.framing_errors && s.stats[4] == s.ref.unknown_type &&
                s.stats[5] == s.ref.bad_length);
    } else {
        /* A byte lost to an overrun cuts a candidate short or, a 0x00, merges two: never more. */
        require(candidates(s.stats) <= candidates_seen(&s.ref));
    }
    require(s.stats[6] <= s.valid_pwms && s.stats[7] <= s.valid_pwms);
    return 0;
}
