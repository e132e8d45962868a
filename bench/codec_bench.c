/* Throughput of the C protocol codec: frames encoded and decoded per second (make bench). */
/*
 * Usage: codec_bench [seconds]   (default 1.0)
 * Encodes SAMPLE and PWM frames alternately with proto_encode, feeds every wire byte to a
 * decoder of the receiving side with proto_decoder_push, and checks that each frame decodes.
 * Prints one line: "<frames> <seconds> <frames_per_s>"; exits 1 if a frame failed to decode.
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime */

#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "proto.h"

#define BATCH 10000L

static double now_s(void)
{
    struct timespec ts;

    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* One frame out and back in; returns 1 when it decoded as that frame. */
static int round_trip(proto_decoder_t *d, uint8_t type, uint8_t seq, const uint8_t *body, uint8_t len)
{
    uint8_t wire[PROTO_MAX_WIRE];
    uint8_t n = proto_encode(type, seq, body, len, wire, sizeof wire);
    int ok = 0;

    for (uint8_t i = 0; i < n; i++) {
        if (proto_decoder_push(d, wire[i]) == PROTO_FRAME) {
            ok = proto_decoder_type(d) == type && proto_decoder_seq(d) == seq;
        }
    }
    return ok;
}

int main(int argc, char **argv)
{
    double seconds = argc > 1 ? atof(argv[1]) : 1.0;
    proto_decoder_t host, mcu;
    uint8_t sample[PROTO_LEN_SAMPLE] = {0};
    uint8_t pwm[PROTO_LEN_PWM] = {0};
    long frames = 0, bad = 0;
    double start, elapsed;

    proto_decoder_init(&host, PROTO_RX_HOST);
    proto_decoder_init(&mcu, PROTO_RX_MCU);
    start = now_s();
    do {
        for (long i = 0; i < BATCH; i += 2) {
            uint8_t seq = (uint8_t)(frames + i);
            proto_put_u16(sample, (uint16_t)(frames + i)); /* tick */
            proto_put_u16(sample + 2, (uint16_t)(3 * i));  /* count_r */
            proto_put_u16(sample + 4, (uint16_t)(5 * i));  /* count_l */
            sample[6] = seq;
            proto_put_i16(pwm + 1, (int16_t)(i % 1024));
            proto_put_i16(pwm + 3, (int16_t)(-(i % 1024)));
            pwm[0] = seq;
            bad += !round_trip(&host, PROTO_SAMPLE, seq, sample, PROTO_LEN_SAMPLE);
            bad += !round_trip(&mcu, PROTO_PWM, seq, pwm, PROTO_LEN_PWM);
        }
        frames += BATCH;
        elapsed = now_s() - start;
    } while (elapsed < seconds);
    printf("%ld %.6f %.1f\n", frames, elapsed, (double)frames / elapsed);
    if (bad != 0) {
        fprintf(stderr, "codec_bench: %ld frames did not decode\n", bad);
        return 1;
    }
    return 0;
}
