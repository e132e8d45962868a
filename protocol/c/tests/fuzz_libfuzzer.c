/* libFuzzer target for the C protocol decoder (`make fuzz`; needs clang's -fsanitize=fuzzer).
 *
 * The first input byte picks the receiver (bit 0: host, else MCU); the rest is pushed byte by
 * byte. Under ASan and UBSan, every push is checked against SPEC §2.1:
 *   - a result other than PROTO_NONE comes only at a 0x00, and an empty candidate is no error;
 *   - each non-empty candidate moves exactly one counter, by one: the one its result names;
 *   - a FRAME has a type this receiver accepts and that type's body length, and encoding it
 *     again gives exactly the candidate's bytes (COBS of a payload <= 32 bytes is unique), so
 *     no frame with a wrong CRC or a non-canonical encoding can pass;
 *   - a rejected frame (type or length) has a valid CRC, so it re-encodes to the candidate too.
 * A violation aborts, which libFuzzer reports as a crash with the input saved. */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "proto.h"

#define CAND_CAP 64u

static unsigned long counter_sum(const proto_decoder_t *d)
{
    return (unsigned long)d->rx_frames + d->crc_errors + d->framing_errors + d->unknown_type + d->bad_length;
}

static void require(int ok)
{
    if (!ok) {
        abort();
    }
}

/* The payload of a candidate that passed the CRC re-encodes to the candidate's bytes. */
static void check_reencodes(const proto_decoder_t *d, const uint8_t *cand, size_t total)
{
    uint8_t wire[PROTO_MAX_WIRE];
    uint8_t body_len = proto_decoder_body_len(d);
    uint8_t n = proto_encode(proto_decoder_type(d), proto_decoder_seq(d), proto_decoder_body(d), body_len, wire,
                             (uint8_t)sizeof wire);

    require(n == (uint8_t)(body_len + 6u) && total == (size_t)n - 1u && memcmp(wire, cand, total) == 0);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    proto_decoder_t d;
    proto_decoder_t before;
    uint8_t cand[CAND_CAP];
    size_t total = 0, i;
    proto_receiver_t rx;

    if (size == 0) {
        return 0;
    }
    rx = (data[0] & 1u) ? PROTO_RX_HOST : PROTO_RX_MCU;
    proto_decoder_init(&d, rx);
    for (i = 1; i < size; i++) {
        uint8_t b = data[i];
        proto_result_t r;

        before = d;
        r = proto_decoder_push(&d, b);
        if (b != 0u) {
            require(r == PROTO_NONE && counter_sum(&d) == counter_sum(&before));
            if (total < CAND_CAP) {
                cand[total] = b;
            }
            total++;
            continue;
        }
        if (total == 0u) {
            require(r == PROTO_NONE && counter_sum(&d) == counter_sum(&before));
            continue;
        }
        require(counter_sum(&d) == counter_sum(&before) + 1u);
        switch (r) {
        case PROTO_FRAME:
            require(d.rx_frames == (uint16_t)(before.rx_frames + 1u));
            require(proto_accepts(rx, proto_decoder_type(&d)));
            require(proto_body_len(proto_decoder_type(&d)) == (int8_t)proto_decoder_body_len(&d));
            check_reencodes(&d, cand, total);
            break;
        case PROTO_ERR_FRAMING:
            require(d.framing_errors == (uint16_t)(before.framing_errors + 1u));
            break;
        case PROTO_ERR_CRC:
            require(d.crc_errors == (uint16_t)(before.crc_errors + 1u) && total <= PROTO_MAX_ENCODED);
            break;
        case PROTO_ERR_TYPE:
            require(d.unknown_type == (uint16_t)(before.unknown_type + 1u) && !proto_accepts(rx, proto_decoder_type(&d)));
            break;
        case PROTO_ERR_LENGTH:
            require(d.bad_length == (uint16_t)(before.bad_length + 1u) && proto_accepts(rx, proto_decoder_type(&d)));
            require(proto_body_len(proto_decoder_type(&d)) != (int8_t)proto_decoder_body_len(&d));
            break;
        default:
            require(0);
        }
        if (r == PROTO_ERR_TYPE || r == PROTO_ERR_LENGTH) {
            /* passed the CRC: a real payload, so COBS gives back exactly the candidate */
            uint8_t wire[PROTO_MAX_WIRE];
            uint8_t n = proto_encode(proto_decoder_type(&d), proto_decoder_seq(&d), proto_decoder_body(&d),
                                     proto_decoder_body_len(&d), wire, (uint8_t)sizeof wire);
            require(n != 0u && total == (size_t)n - 1u && memcmp(wire, cand, total) == 0);
        }
        total = 0;
    }
    return 0;
}
