/* The consumer's side of the byte ring (ring.h has the producer's). */
#include "ring.h"

/* Compile-time check (C99 has no _Static_assert): RING_SIZE is a power of two <= 128. */
typedef char ring_size_is_power_of_two[((RING_SIZE & (RING_SIZE - 1u)) == 0u && RING_SIZE <= 128u) ? 1 : -1];

void ring_init(ring_t *r)
{
    r->head = 0;
    r->tail = 0;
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
