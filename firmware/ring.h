/* Single-producer single-consumer byte ring: the USART interrupt puts, the super-loop gets. */
#ifndef RING_H
#define RING_H

#include <stdbool.h>
#include <stdint.h>

/* A power of two: 64 bytes (5.6 ms of line time at 113,636 baud) in the PIC16F877's bank 3; a
 * HAL short of RAM builds with its own (the 8052's pdata holds 32: the Makefile's MCS51_RING). */
#ifndef RING_SIZE
#define RING_SIZE 64u
#endif
#define RING_MASK ((uint8_t)(RING_SIZE - 1u))

typedef struct {
    uint8_t buf[RING_SIZE];
    volatile uint8_t head; /* written only by the producer */
    volatile uint8_t tail; /* written only by the consumer */
} ring_t;

/* The producer's side is macros, so that the interrupt calls nothing (the PIC16's return
 * stack has 8 levels). Free-running 8-bit indices: no slot is wasted. */
#define RING_COUNT(r) ((uint8_t)((r)->head - (r)->tail))
#define RING_FULL(r) (RING_COUNT(r) >= RING_SIZE)
/* Only when !RING_FULL(r). */
#define RING_PUT(r, byte)                                                                          \
    do {                                                                                           \
        (r)->buf[(r)->head & RING_MASK] = (byte);                                                  \
        (r)->head = (uint8_t)((r)->head + 1u);                                                     \
    } while (0)

void ring_init(ring_t *r);
/* Returns false when the ring is empty. */
bool ring_get(ring_t *r, uint8_t *byte);

#endif
