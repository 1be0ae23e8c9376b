/* sweep.h — the order in which the mirror visits its positions (docs/protocol.md §4).
 *
 * Positions alpha_i = alpha_min + i * step, i = 0 .. N-1, N = (max - min) / step + 1.
 *   SWEEP_LINEAR        0, 1, .., N-1, 0, 1, ..            new sweep at 0
 *   SWEEP_BACK_FORTH    0 .. N-1, N-2 .. 1, 0 .. N-1, ..   new sweep at each end (0, N-1)
 *   SWEEP_INTERLACED    i = bitreverse(k, B), k = 0 .. 2^B - 1, B = ceil(log2 N),
 *                       skipping i >= N (N = 5: 0 4 2 1 3)  new sweep at k = 0
 */
#ifndef MIRRORSCAN_SWEEP_H
#define MIRRORSCAN_SWEEP_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

enum { SWEEP_LINEAR = 0, SWEEP_BACK_FORTH = 1, SWEEP_INTERLACED = 2 };

typedef struct {
    uint8_t n;       /* positions                                       */
    uint8_t order;
    uint8_t bits;    /* B of the interlaced order                       */
    uint16_t k;      /* place in the order's cycle                      */
    uint8_t index;   /* current position i                              */
    uint8_t first;   /* the current position starts a new sweep         */
} sweep;

/* N for a (clamped) window; at least 1. */
uint8_t sweep_positions(int16_t alpha_min, int16_t alpha_max, uint16_t step);
/* Start at the order's first position. */
void sweep_init(sweep *s, uint8_t n, uint8_t order);
/* Move on to the next position of the order. */
void sweep_advance(sweep *s);

#ifdef __cplusplus
}
#endif
#endif /* MIRRORSCAN_SWEEP_H */
