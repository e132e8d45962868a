/* The C codec's test harness for the 8052 under ucsim, and for the host: the same line
 * commands and answers as protocol/c/tests/proto_tool.c (decode, encode, encode_cap, crc,
 * body_len, accepts, i16, sizeof), plus `ring`, read from the UART (sdcc) or stdin (gcc).
 *
 * There is no room for proto_tool's whole-line buffer, so a command is parsed as it
 * arrives: `decode` feeds each byte to the decoder as its two hex digits come in, and
 * reports malformed hex only when it gets there (proto_tool checks the line first). Byte
 * strings of encode, encode_cap and crc take at most BYTES_MAX bytes.
 *
 *   ring <ops>   ops run on a fresh ring (firmware/ring.h), the producer's side as the
 *                interrupt uses it: pXX puts byte XX (prints 1, or 0 when the ring is full),
 *                g gets (prints the byte in hex, or - when empty), c prints the count;
 *                answers are separated by spaces, on one line.
 */
#include <stdbool.h>
#include <stdint.h>

#include "proto.h"
#include "ring.h"

#if defined(__SDCC_mcs51)
#include <8052.h>
#define BIG __xdata /* large buffers in external RAM: the medium model's pdata page is 256 B */
#else
#include <stdio.h>
#include <stdlib.h>
#define BIG
#endif

#define BYTES_MAX 255u
#define WORD_MAX 12u /* longest command or receiver word kept */
#define END (-1)     /* end of input (host only) */

static BIG uint8_t bytes[BYTES_MAX];
static BIG uint8_t out[PROTO_MAX_WIRE];
static BIG proto_decoder_t dec;
static BIG ring_t ring;
static int ahead = -2; /* a character read but not used yet; -2: none */

#if defined(__SDCC_mcs51)
/* The crystal / (32 * 5) baud from Timer 2 (230,400 at 36.864 MHz); polled, no interrupts.
 * ucsim's flow control hands over the next byte only once this one was read, so none is lost
 * while a command works. */
static void io_init(void)
{
    SCON = 0x50; /* mode 1, REN */
    RCAP2H = 0xFFu;
    RCAP2L = 0xFBu;
    TH2 = 0xFFu;
    TL2 = 0xFBu;
    T2CON = 0x34; /* RCLK | TCLK | TR2 */
    TI = 1;
}

static int io_get(void)
{
    while (!RI) {
    }
    RI = 0;
    return SBUF;
}

static void io_put(char c)
{
    while (!TI) {
    }
    TI = 0;
    SBUF = (uint8_t)c;
}

static void io_flush(void)
{
}
#else
static void io_init(void)
{
}

static int io_get(void)
{
    int c = getchar();
    return c == EOF ? END : c;
}

static void io_put(char c)
{
    putchar(c);
}

static void io_flush(void)
{
    fflush(stdout);
}
#endif

static int peek(void)
{
    if (ahead == -2) {
        ahead = io_get();
    }
    return ahead;
}

static int next(void)
{
    int c = peek();
    ahead = -2;
    return c;
}

static bool at_end_of_word(int c)
{
    return c == ' ' || c == '\n' || c == '\r' || c == END;
}

static void skip_spaces(void)
{
    while (peek() == ' ') {
        next();
    }
}

/* The next space-separated word, cut to WORD_MAX characters; returns its full length. */
static uint16_t word(char *w)
{
    uint16_t n = 0;

    skip_spaces();
    while (!at_end_of_word(peek())) {
        char c = (char)next();
        if (n < WORD_MAX) {
            w[n] = c;
        }
        n++;
    }
    w[n < WORD_MAX ? n : WORD_MAX] = '\0';
    return n;
}

static void rest_of_line(void)
{
    int c;

    do {
        c = next();
    } while (c != '\n' && c != END);
}

static void put_str(const char *s)
{
    while (*s != '\0') {
        io_put(*s++);
    }
}

static void put_hex2(uint8_t b)
{
    static const char digits[] = "0123456789abcdef";

    io_put(digits[b >> 4]);
    io_put(digits[b & 0x0Fu]);
}

static void put_dec(int32_t v)
{
    char buf[12];
    uint8_t n = 0;
    uint32_t u = (uint32_t)(v < 0 ? -v : v);

    if (v < 0) {
        io_put('-');
    }
    do {
        buf[n++] = (char)('0' + (char)(u % 10u));
        u /= 10u;
    } while (u != 0u);
    while (n != 0u) {
        io_put(buf[--n]);
    }
}

static void put_bytes(const uint8_t *p, uint16_t n)
{
    uint16_t i;

    if (n == 0u) {
        io_put('-');
    }
    for (i = 0; i < n; i++) {
        put_hex2(p[i]);
    }
}

static int8_t hexval(int c)
{
    if (c >= '0' && c <= '9') {
        return (int8_t)(c - '0');
    }
    if (c >= 'a' && c <= 'f') {
        return (int8_t)(c - 'a' + 10);
    }
    if (c >= 'A' && c <= 'F') {
        return (int8_t)(c - 'A' + 10);
    }
    return -1;
}

/* A number as strtol(s, &end, 0) reads one, the whole word, within lo..hi. */
static bool parse_num(const char *s, int32_t lo, int32_t hi, int32_t *v)
{
    uint8_t base = 10;
    bool neg = false;
    bool digits = false;
    uint32_t u = 0;

    if (*s == '+' || *s == '-') {
        neg = *s++ == '-';
    }
    if (s[0] == '0' && (s[1] == 'x' || s[1] == 'X') && hexval(s[2]) >= 0) {
        base = 16;
        s += 2;
    } else if (s[0] == '0') {
        base = 8;
    }
    for (; *s != '\0'; s++) {
        int8_t d = hexval(*s);
        if (d < 0 || d >= (int8_t)base) {
            return false;
        }
        if (u < 0x10000ul) { /* beyond every range asked for: stop growing */
            u = u * base + (uint32_t)d;
        }
        digits = true;
    }
    if (!digits) {
        return false;
    }
    *v = neg ? -(int32_t)u : (int32_t)u;
    return *v >= lo && *v <= hi;
}

static bool num_word(int32_t lo, int32_t hi, int32_t *v)
{
    char w[WORD_MAX + 1];

    return word(w) <= WORD_MAX && parse_num(w, lo, hi, v);
}

static bool receiver_word(proto_receiver_t *rx)
{
    char w[WORD_MAX + 1];
    uint16_t n = word(w);

    if (n == 3u && w[0] == 'm' && w[1] == 'c' && w[2] == 'u') {
        *rx = PROTO_RX_MCU;
        return true;
    }
    if (n == 4u && w[0] == 'h' && w[1] == 'o' && w[2] == 's' && w[3] == 't') {
        *rx = PROTO_RX_HOST;
        return true;
    }
    return false;
}

/* A hex word into bytes[]; returns the count, or -1 when malformed or over BYTES_MAX. */
static int16_t bytes_word(void)
{
    int16_t n = 0;

    skip_spaces();
    if (peek() == '-') {
        next();
        return at_end_of_word(peek()) ? 0 : -1;
    }
    while (!at_end_of_word(peek())) {
        int8_t hi = hexval(next());
        int8_t lo = hexval(at_end_of_word(peek()) ? 0 : next());
        if (hi < 0 || lo < 0 || n >= (int16_t)BYTES_MAX) {
            return -1;
        }
        bytes[n++] = (uint8_t)((uint8_t)hi << 4 | (uint8_t)lo);
    }
    return n;
}

static void cmd_decode(void)
{
    proto_receiver_t rx;
    bool ok = receiver_word(&rx);

    if (ok) {
        proto_decoder_init(&dec, rx);
        skip_spaces();
        if (peek() == '-') {
            next();
            ok = at_end_of_word(peek());
        }
        while (ok && !at_end_of_word(peek())) {
            int8_t hi = hexval(next());
            int8_t lo = hexval(at_end_of_word(peek()) ? 0 : next());
            proto_result_t r;
            if (hi < 0 || lo < 0) {
                ok = false;
                break;
            }
            r = proto_decoder_push(&dec, (uint8_t)((uint8_t)hi << 4 | (uint8_t)lo));
            if (r == PROTO_FRAME) {
                put_str("FRAME ");
                put_hex2(proto_decoder_type(&dec));
                io_put(' ');
                put_hex2(proto_decoder_seq(&dec));
                io_put(' ');
                put_bytes(proto_decoder_body(&dec), proto_decoder_body_len(&dec));
                io_put('\n');
            } else if (r == PROTO_ERR_TYPE || r == PROTO_ERR_LENGTH) {
                put_str("REJECT ");
                put_hex2(proto_decoder_type(&dec));
                io_put(' ');
                put_hex2(proto_decoder_seq(&dec));
                put_str(r == PROTO_ERR_TYPE ? " 3\n" : " 1\n");
            }
        }
    }
    if (!ok) {
        put_str("ERROR usage: decode <mcu|host> <hex>\n");
        return;
    }
    put_str("STATS ");
    put_dec(dec.rx_frames);
    io_put(' ');
    put_dec(dec.crc_errors);
    io_put(' ');
    put_dec(dec.framing_errors);
    io_put(' ');
    put_dec(dec.unknown_type);
    io_put(' ');
    put_dec(dec.bad_length);
    io_put('\n');
}

static void cmd_encode(bool with_cap)
{
    int32_t type = 0, seq = 0, cap = 255;
    int16_t n = -1;
    uint8_t wire;
    bool ok = num_word(0, 255, &type) && num_word(0, 255, &seq) && (n = bytes_word()) >= 0 &&
              (!with_cap || num_word(0, 255, &cap));

    if (!ok) {
        put_str("ERROR usage: encode <type> <seq> <bodyhex> [<out_cap>]\n");
        return;
    }
    /* proto_encode writes at most PROTO_MAX_WIRE bytes, whatever the capacity claimed. */
    wire = proto_encode((uint8_t)type, (uint8_t)seq, n != 0 ? bytes : NULL, (uint8_t)n, out, (uint8_t)cap);
    if (wire == 0u) {
        put_str("ENCODE_FAILED\n");
        return;
    }
    put_bytes(out, wire);
    io_put('\n');
}

static void cmd_crc(void)
{
    int16_t n = bytes_word();
    uint16_t crc;

    if (n < 0) {
        put_str("ERROR usage: crc <hex>\n");
        return;
    }
    crc = proto_crc16(bytes, (size_t)n);
    put_hex2((uint8_t)(crc >> 8));
    put_hex2((uint8_t)crc);
    io_put('\n');
}

static void cmd_ring(void)
{
    bool first = true;

    ring_init(&ring);
    skip_spaces();
    while (!at_end_of_word(peek())) {
        int op = next();
        uint8_t b;
        if (!first) {
            io_put(' ');
        }
        first = false;
        if (op == 'p') {
            int8_t hi = hexval(next());
            int8_t lo = hexval(next());
            b = (uint8_t)((uint8_t)hi << 4 | (uint8_t)lo);
            if (RING_FULL(&ring)) {
                io_put('0');
            } else {
                RING_PUT(&ring, b);
                io_put('1');
            }
        } else if (op == 'g') {
            if (ring_get(&ring, &b)) {
                put_hex2(b);
            } else {
                io_put('-');
            }
        } else {
            put_dec(RING_COUNT(&ring));
        }
    }
    io_put('\n');
}

static bool is(const char *w, const char *name)
{
    while (*w != '\0' && *w == *name) {
        w++;
        name++;
    }
    return *w == *name;
}

/* body_len, accepts, i16, sizeof, or an unknown command (answered as proto_tool does:
 * words after the arguments are ignored). */
static void cmd_misc(const char *cmd)
{
    proto_receiver_t rx;
    int32_t v;
    bool ok = false;

    if (is(cmd, "body_len") && num_word(0, 255, &v)) {
        put_dec(proto_body_len((uint8_t)v));
        ok = true;
    } else if (is(cmd, "accepts") && receiver_word(&rx) && num_word(0, 255, &v)) {
        io_put(proto_accepts(rx, (uint8_t)v) ? '1' : '0');
        ok = true;
    } else if (is(cmd, "i16") && bytes_word() == 2) {
        put_dec(proto_get_i16(bytes));
        ok = true;
    } else if (is(cmd, "sizeof")) {
        put_dec((int32_t)sizeof(proto_decoder_t));
        ok = true;
    }
    if (!ok) {
        put_str("ERROR unknown or malformed command: ");
        put_str(cmd);
    }
    io_put('\n');
}

int main(void)
{
    io_init();
    for (;;) {
        char cmd[WORD_MAX + 1];
        uint16_t n;

        if (peek() == END) {
            return 0;
        }
        if (peek() == ' ') { /* proto_tool reads an empty command there, and skips the line */
            rest_of_line();
            continue;
        }
        n = word(cmd);
        if (n == 0u) {
            rest_of_line();
            continue;
        }
        if (n > WORD_MAX) {
            cmd_misc(cmd);
        } else if (is(cmd, "decode")) {
            cmd_decode();
        } else if (is(cmd, "encode")) {
            cmd_encode(false);
        } else if (is(cmd, "encode_cap")) {
            cmd_encode(true);
        } else if (is(cmd, "crc")) {
            cmd_crc();
        } else if (is(cmd, "ring")) {
            cmd_ring();
        } else {
            cmd_misc(cmd);
        }
        rest_of_line();
        io_flush();
    }
}
