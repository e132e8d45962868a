/* Byte ring buffer with free-running 8-bit indices (one slot is never wasted). */
#include "ring.h"

#define RING_MASK ((uint8_t)(RING_SIZE - 1u))

/* Compile-time check (C99 has no _Static_assert): RING_SIZE is a power of two <= 128. */
typedef char ring_size_is_power_of_two[((RING_SIZE & (RING_SIZE - 1u)) == 0u && RING_SIZE <= 128u) ? 1 : -1];

void ring_init(ring_t *r)
{
    r->head = 0;
    r->tail = 0;
}

uint8_t ring_count(const ring_t *r)
{
    return (uint8_t)(r->head - r->tail);
}

bool ring_put(ring_t *r, uint8_t byte)
{
    uint8_t head = r->head;
    if ((uint8_t)(head - r->tail) >= RING_SIZE) {
        return false;
    }
    r->buf[head & RING_MASK] = byte;
    r->head = (uint8_t)(head + 1u);
    return true;
}

bool ring_get(ring_t *r, uint8_t *byte)
{
    uint8_t tail = r->tail;
    if (tail == r->head) {
        return false;
    }
    *byte = r->buf[tail & RING_MASK];
    r->tail = (uint8_t)(tail + 1u);
    return true;
}
