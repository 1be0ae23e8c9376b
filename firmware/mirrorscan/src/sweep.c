/* sweep.c — see sweep.h. */
#include "sweep.h"

uint8_t sweep_positions(int16_t alpha_min, int16_t alpha_max, uint16_t step)
{
    int32_t span = (int32_t)alpha_max - alpha_min;
    if (span <= 0 || step == 0)
        return 1;
    span = span / step + 1;
    return span > 255 ? 255 : (uint8_t)span;
}

static uint8_t bit_reverse(uint16_t k, uint8_t bits)
{
    uint16_t r = 0;
    uint8_t b;
    for (b = 0; b < bits; b++) {
        r = (uint16_t)((r << 1) | (k & 1u));
        k >>= 1;
    }
    return (uint8_t)r;
}

/* Set index/first for the current k; returns 0 if k is skipped (interlaced i >= N). */
static uint8_t place(sweep *s)
{
    switch (s->order) {
    case SWEEP_BACK_FORTH:
        s->index = (s->k < s->n) ? (uint8_t)s->k : (uint8_t)(2 * (s->n - 1) - s->k);
        s->first = (s->k == 0 || s->k == (uint16_t)(s->n - 1));
        return 1;
    case SWEEP_INTERLACED: {
        uint8_t i = bit_reverse(s->k, s->bits);
        if (i >= s->n)
            return 0;
        s->index = i;
        s->first = (s->k == 0);
        return 1;
    }
    default:
        s->index = (uint8_t)s->k;
        s->first = (s->k == 0);
        return 1;
    }
}

static uint16_t cycle_length(const sweep *s)
{
    switch (s->order) {
    case SWEEP_BACK_FORTH: return s->n > 1 ? (uint16_t)(2 * (s->n - 1)) : 1;
    case SWEEP_INTERLACED: return (uint16_t)(1u << s->bits);
    default:               return s->n;
    }
}

void sweep_init(sweep *s, uint8_t n, uint8_t order)
{
    s->n = n ? n : 1;
    s->order = order <= SWEEP_INTERLACED ? order : SWEEP_LINEAR;
    s->bits = 0;
    while ((1u << s->bits) < s->n)
        s->bits++;
    s->k = 0;
    place(s);                 /* k = 0 is never skipped: bitreverse(0) = 0 */
}

void sweep_advance(sweep *s)
{
    uint16_t cycle = cycle_length(s);
    do {                      /* interlaced skips at most half of the cycle */
        s->k = (uint16_t)((s->k + 1) % cycle);
    } while (!place(s));
}
