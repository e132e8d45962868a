/* sim_mcu.plants.interface.substeps in C, for both plants: how many equal substeps of at most max_substep_s
 * cover span_s; a span of 2^32 substeps (50 days at 1 ms) or more is cut to that. */
#ifndef PLANT_SUBSTEPS_H
#define PLANT_SUBSTEPS_H

#include <math.h>
#include <stdint.h>

static inline uint32_t plant_substeps(double span_s, double max_substep_s)
{
    double n = ceil(span_s / max_substep_s - 1e-6);
    if (!(n < 4294967295.0)) {
        return UINT32_MAX;
    }
    return n < 1.0 ? 1u : (uint32_t)n;
}

#endif
