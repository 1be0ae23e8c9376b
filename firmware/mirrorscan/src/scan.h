/* scan.h — from A1 samples to SCAN_SLICE and PLANAR_SCAN blocks, and the sweep's pace.
 *
 * Every sample is turned into the paper's frame (beta = A1 angle - mirror azimuth,
 * wrapped into (-180, 180]), so a rotation runs from beta = -180 to +180 and the
 * horizontal window [beta_min, beta_max] (at most +-25 deg) lies inside one rotation.
 * A rotation begins where beta falls back by more than 90 deg.
 *
 * Per rotation (docs/protocol.md §4), in the phases AHEAD -> IN -> PAST of the window
 * (a phase never goes back within a rotation, so jitter cannot re-open the window):
 *  - samples off the mirror (|beta| > MIRROR_HALF_WIDTH_CDEG) go to planar chunks every
 *    planar_every-th rotation: <= 83 samples and < 128 deg each; a chunk may span the
 *    mirror; the one open at the rotation's end is flagged last;
 *  - samples on the mirror but outside the window are sent nowhere;
 *  - at the window's first sample the settle rule decides: settle_ms passed since the
 *    mirror was commanded -> the window is used (slices of <= 81 samples, flagged "more"
 *    when another part follows); otherwise this rotation's window is skipped;
 *  - when the rotation passes the window, a used window moves the sweep on and the next
 *    position is commanded at once; a skipped one keeps the position for a rotation.
 * Blocks are sealed only when the sample that does not fit arrives (or the window or
 * rotation ends), so their flags are final. SCAN_BLOCKS blocks: one slice and one
 * planar chunk can fill while a third is on the wire.
 * Offsets are rounded to 1/8 deg, distances to mm, window bounds truncated to q6 -
 * the rules of backend/sim/firmware_model.py.
 */
#ifndef MIRRORSCAN_SCAN_H
#define MIRRORSCAN_SCAN_H

#include <stdint.h>

#include "config.h"
#include "rplidar.h"
#include "sweep.h"

#ifdef __cplusplus
extern "C" {
#endif

#define SCAN_SLICE_MAX_SAMPLES   81
#define SCAN_PLANAR_MAX_SAMPLES  83
#define SCAN_OFFSET_MAX_Q3     1023     /* 10 bits of 1/8 deg */
#define SCAN_BLOCKS               3

enum { SLICE_FIRST_OF_SWEEP = 0x01, SLICE_MORE_PARTS = 0x02 };
enum { PLANAR_LAST_CHUNK = 0x01 };
enum { BLOCK_FREE, BLOCK_FILLING, BLOCK_READY, BLOCK_SENDING };

typedef struct {
    uint8_t state;
    uint8_t type;             /* MSG_SCAN_SLICE or MSG_PLANAR_SCAN          */
    uint8_t n;                /* samples                                     */
    uint8_t index;            /* slice: sweep step; planar: chunk            */
    uint8_t flags;
    uint8_t ticket;           /* seal order, for FIFO sending                */
    uint16_t rotation;
    int16_t alpha_cmd_cdeg;   /* slice only                                  */
    int16_t alpha_meas_cdeg;
    int16_t beta_start_q6;
    uint8_t samples[3 * SCAN_PLANAR_MAX_SAMPLES];
} scan_block;

enum { PHASE_AHEAD, PHASE_IN, PHASE_PAST };
enum { FILL_SLICE, FILL_PLANAR };

typedef struct {
    scan_config cfg;          /* as applied (clamped)                        */
    sweep sw;
    uint16_t rotation;
    int16_t prev_beta_q6;
    uint8_t have_prev;
    int16_t win_min_q6, win_max_q6, half_width_q6;
    uint8_t phase;            /* PHASE_* of the current rotation             */
    uint8_t use_window;       /* settled when the window began               */
    uint8_t window_got;       /* a sample of this window was kept            */
    uint8_t slice_part;       /* parts of this rotation's window so far      */
    uint8_t window_done;      /* this rotation's slice is sealed             */
    uint8_t planar_now;       /* this rotation is a planar one               */
    uint8_t chunk;
    uint8_t filling[2];       /* FILL_*: block index or SCAN_BLOCKS (none)   */
    uint8_t next_ticket;
    int16_t alpha_cmd_cdeg;
    uint16_t pulse_us;        /* what the servo is driven with               */
    uint32_t commanded_ms;    /* when the current position was commanded     */
    uint16_t dropped_samples; /* no free block (sender too slow)             */
    scan_block blocks[SCAN_BLOCKS];
} scanner;

/* Beta of an A1 angle in the paper's frame, q6, in (-11520, 11520]. */
int16_t scan_beta_q6(uint16_t angle_q6);

void scan_init(scanner *s, const scan_config *clamped, uint32_t now_ms);
/* A new CONFIG_SET: restart the sweep at its first position. */
void scan_configure(scanner *s, const scan_config *clamped, uint32_t now_ms);
void scan_feed(scanner *s, const rplidar_sample *sample, uint32_t now_ms);

/* The oldest sealed block (now BLOCK_SENDING) or 0; scan_release() when sent. */
scan_block *scan_take_ready(scanner *s);
void scan_release(scanner *s, scan_block *b);
uint8_t scan_block_payload_len(const scan_block *b);
/* The block's header fields, little-endian; returns their length (10 or 6). */
uint8_t scan_block_header(const scan_block *b, uint8_t *out10);

#ifdef __cplusplus
}
#endif
#endif /* MIRRORSCAN_SCAN_H */
