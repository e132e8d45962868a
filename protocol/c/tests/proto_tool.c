/* Line-oriented test harness for the C protocol codec, driven by tests/test_protocol_c.py. */
/*
 * Reads one command per line from stdin and answers on stdout, flushing after every command,
 * so one process can serve a whole test session. Numbers in commands are C literals (12, 0x0c);
 * byte strings are hex, "-" (or nothing) for none. Output bytes are lower-case hex, "-" if none.
 *
 *   decode <mcu|host> <hex>       a fresh decoder is fed the bytes one at a time; prints
 *                                   FRAME <type> <seq> <bodyhex>     for each valid frame,
 *                                   REJECT <type> <seq> <reason>     for each frame failing the type
 *                                                                    (reason 3) or length (1) check,
 *                                 in stream order, then
 *                                   STATS <rx_frames> <crc_errors> <framing_errors> <unknown_type>
 *                                         <bad_length>              (decimal)
 *   encode <type> <seq> <bodyhex> wire bytes of the frame, or "ENCODE_FAILED"
 *   encode_cap <type> <seq> <bodyhex> <out_cap>   the same with an explicit output capacity
 *   crc <hex>                     CRC-16/CCITT-FALSE as 4 hex digits
 *   body_len <type>               proto_body_len(type), decimal
 *   accepts <mcu|host> <type>     1 or 0
 *   i16 <hex of 2 bytes>          proto_get_i16, decimal
 *   sizeof                        sizeof(proto_decoder_t)
 * Type and seq in FRAME/REJECT lines are two hex digits. A malformed command prints
 * "ERROR <message>".
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "proto.h"

#define LINE_MAX_CHARS (1L << 20)
#define BYTES_MAX (LINE_MAX_CHARS / 2)

static char line[LINE_MAX_CHARS];
static uint8_t bytes[BYTES_MAX];

static int hexval(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    if (c >= 'A' && c <= 'F') {
        return c - 'A' + 10;
    }
    return -1;
}

/* Parses hex into bytes; returns the byte count or -1. NULL or "-" is no bytes. */
static long parse_hex(const char *s, uint8_t *out, long cap)
{
    long n = 0;

    if (s == NULL || strcmp(s, "-") == 0) {
        return 0;
    }
    while (s[0] != '\0') {
        int hi = hexval(s[0]);
        int lo = (hi < 0) ? -1 : hexval(s[1]);
        if (hi < 0 || lo < 0 || n >= cap) {
            return -1;
        }
        out[n++] = (uint8_t)(hi * 16 + lo);
        s += 2;
    }
    return n;
}

static void print_hex(const uint8_t *p, long n)
{
    long i;

    if (n == 0) {
        fputs("-", stdout);
    }
    for (i = 0; i < n; i++) {
        printf("%02x", p[i]);
    }
}

static int parse_num(const char *s, long lo, long hi, long *out)
{
    char *end;
    long v;

    if (s == NULL) {
        return 0;
    }
    v = strtol(s, &end, 0);
    if (*end != '\0' || end == s || v < lo || v > hi) {
        return 0;
    }
    *out = v;
    return 1;
}

static int parse_receiver(const char *s, proto_receiver_t *rx)
{
    if (s != NULL && strcmp(s, "mcu") == 0) {
        *rx = PROTO_RX_MCU;
        return 1;
    }
    if (s != NULL && strcmp(s, "host") == 0) {
        *rx = PROTO_RX_HOST;
        return 1;
    }
    return 0;
}

static void cmd_decode(char *args)
{
    proto_receiver_t rx;
    proto_decoder_t d;
    long n, i;
    char *who = strtok(args, " ");
    char *hex = strtok(NULL, " ");

    if (!parse_receiver(who, &rx) || (n = parse_hex(hex, bytes, BYTES_MAX)) < 0) {
        puts("ERROR usage: decode <mcu|host> <hex>");
        return;
    }
    proto_decoder_init(&d, rx);
    for (i = 0; i < n; i++) {
        proto_result_t r = proto_decoder_push(&d, bytes[i]);
        if (r == PROTO_FRAME) {
            printf("FRAME %02x %02x ", proto_decoder_type(&d), proto_decoder_seq(&d));
            print_hex(proto_decoder_body(&d), proto_decoder_body_len(&d));
            putchar('\n');
        } else if (r == PROTO_ERR_TYPE || r == PROTO_ERR_LENGTH) {
            printf("REJECT %02x %02x %u\n", proto_decoder_type(&d), proto_decoder_seq(&d),
                   r == PROTO_ERR_TYPE ? PROTO_NACK_UNKNOWN_TYPE : PROTO_NACK_BAD_LENGTH);
        }
    }
    printf("STATS %u %u %u %u %u\n", (unsigned)d.rx_frames, (unsigned)d.crc_errors,
           (unsigned)d.framing_errors, (unsigned)d.unknown_type, (unsigned)d.bad_length);
}

static void cmd_encode(char *args, int with_cap)
{
    uint8_t out[255];
    long type, seq, cap = (long)sizeof out, n;
    uint8_t wire;
    char *t = strtok(args, " ");
    char *s = strtok(NULL, " ");
    char *b = strtok(NULL, " ");
    char *c = with_cap ? strtok(NULL, " ") : NULL;

    if (!parse_num(t, 0, 255, &type) || !parse_num(s, 0, 255, &seq) ||
        (n = parse_hex(b, bytes, 255)) < 0 || (with_cap && !parse_num(c, 0, 255, &cap))) {
        puts("ERROR usage: encode <type> <seq> <bodyhex> [<out_cap>]");
        return;
    }
    wire = proto_encode((uint8_t)type, (uint8_t)seq, n ? bytes : NULL, (uint8_t)n, out, (uint8_t)cap);
    if (wire == 0u) {
        puts("ENCODE_FAILED");
        return;
    }
    print_hex(out, wire);
    putchar('\n');
}

static void cmd_crc(char *args)
{
    long n = parse_hex(strtok(args, " "), bytes, BYTES_MAX);

    if (n < 0) {
        puts("ERROR usage: crc <hex>");
        return;
    }
    printf("%04x\n", (unsigned)proto_crc16(bytes, (size_t)n));
}

static void cmd_misc(const char *cmd, char *args)
{
    proto_receiver_t rx;
    long v, n;

    if (strcmp(cmd, "body_len") == 0 && parse_num(strtok(args, " "), 0, 255, &v)) {
        printf("%d\n", (int)proto_body_len((uint8_t)v));
    } else if (strcmp(cmd, "accepts") == 0 && parse_receiver(strtok(args, " "), &rx) &&
               parse_num(strtok(NULL, " "), 0, 255, &v)) {
        printf("%d\n", proto_accepts(rx, (uint8_t)v) ? 1 : 0);
    } else if (strcmp(cmd, "i16") == 0 && (n = parse_hex(strtok(args, " "), bytes, BYTES_MAX)) == 2) {
        printf("%d\n", (int)proto_get_i16(bytes));
    } else if (strcmp(cmd, "sizeof") == 0) {
        printf("%u\n", (unsigned)sizeof(proto_decoder_t));
    } else {
        printf("ERROR unknown or malformed command: %s\n", cmd);
    }
}

int main(void)
{
    while (fgets(line, (int)sizeof line, stdin) != NULL) {
        size_t len = strlen(line);
        char *cmd, *args;

        if (len > 0 && line[len - 1] != '\n' && !feof(stdin)) {
            puts("ERROR line too long");
            return 1;
        }
        line[strcspn(line, "\r\n")] = '\0';
        cmd = line;
        args = strchr(line, ' ');
        if (args != NULL) {
            *args++ = '\0';
        } else {
            args = line + strlen(line);
        }
        if (cmd[0] == '\0') {
            continue;
        }
        if (strcmp(cmd, "decode") == 0) {
            cmd_decode(args);
        } else if (strcmp(cmd, "encode") == 0) {
            cmd_encode(args, 0);
        } else if (strcmp(cmd, "encode_cap") == 0) {
            cmd_encode(args, 1);
        } else if (strcmp(cmd, "crc") == 0) {
            cmd_crc(args);
        } else {
            cmd_misc(cmd, args);
        }
        fflush(stdout);
    }
    return 0;
}
