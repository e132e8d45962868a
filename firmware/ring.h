/* Single-producer single-consumer byte ring: the USART ISR puts, the super-loop gets. */
#ifndef RING_H
#define RING_H

#include <stdbool.h>
#include <stdint.h>

#define RING_SIZE 32u /* power of two; 32 bytes = 2.8 ms of line time at 113,636 baud */

typedef struct {
    uint8_t buf[RING_SIZE];
    volatile uint8_t head; /* written only by the producer */
    volatile uint8_t tail; /* written only by the consumer */
} ring_t;

void ring_init(ring_t *r);
/* Returns false (and drops the byte) when the ring is full. */
bool ring_put(ring_t *r, uint8_t byte);
/* Returns false when the ring is empty. */
bool ring_get(ring_t *r, uint8_t *byte);
uint8_t ring_count(const ring_t *r);

#endif
