/* scan.c — see scan.h. */
#include "scan.h"

#include "board.h"
#include "hal.h"
#include "servo.h"
#include "wire.h"

#define Q6_FULL  23040
#define Q6_HALF  11520
#define DISTANCE_MAX_MM 16383
/* the largest beta - beta_start whose rounded offset still fits 10 bits: 1023 * 8 + 3 */
#define SPAN_MAX_Q6 (SCAN_OFFSET_MAX_Q3 * 8 + 3)
/* a sample this far before the window's start is not the A1's jitter at its edge */
#define BEFORE_WINDOW_MARGIN_Q6 64
/* a sample this far above the last one kept is a late one of the rotation just ended */
#define LATE_RISE_Q6 (Q6_HALF + Q6_HALF / 2)

int16_t scan_beta_q6(uint16_t angle_q6)
{
    int32_t b = (int32_t)angle_q6 - MIRROR_AZIMUTH_Q6;
    while (b > Q6_HALF) b -= Q6_FULL;
    while (b <= -Q6_HALF) b += Q6_FULL;
    return (int16_t)b;
}

static int16_t cdeg_to_q6(int16_t cdeg)
{
    return (int16_t)((int32_t)cdeg * 64 / 100);   /* truncates toward zero */
}

static void command_position(scanner *s, uint32_t now_ms)
{
    s->alpha_cmd_cdeg = (int16_t)(s->cfg.alpha_min_cdeg +
                                  (int32_t)s->sw.index * s->cfg.alpha_step_cdeg);
    s->pulse_us = servo_pulse_for_alpha(s->alpha_cmd_cdeg);
    s->commanded_ms = now_ms;
    hal_servo_write_us(s->pulse_us);
}

/* ---- blocks ------------------------------------------------------------- */

static void seal(scanner *s, uint8_t fill, uint8_t extra_flags)
{
    scan_block *b;
    if (s->filling[fill] >= SCAN_BLOCKS)
        return;
    b = &s->blocks[s->filling[fill]];
    s->filling[fill] = SCAN_BLOCKS;
    if (b->n == 0) {                 /* nothing to say */
        b->state = BLOCK_FREE;
        return;
    }
    b->flags |= extra_flags;
    b->state = BLOCK_READY;
    b->ticket = s->next_ticket++;
}

static scan_block *open_block(scanner *s, uint8_t fill, int16_t beta_q6)
{
    uint8_t i;
    scan_block *b;
    for (i = 0; i < SCAN_BLOCKS; i++)
        if (s->blocks[i].state == BLOCK_FREE)
            break;
    if (i == SCAN_BLOCKS)
        return 0;
    b = &s->blocks[i];
    b->state = BLOCK_FILLING;
    b->n = 0;
    b->flags = 0;
    b->rotation = s->rotation;
    b->beta_start_q6 = beta_q6;
    if (fill == FILL_SLICE) {
        b->type = MSG_SCAN_SLICE;
        b->index = s->sw.index;
        if (s->sw.first && s->slice_part == 0)
            b->flags = SLICE_FIRST_OF_SWEEP;
        s->slice_part++;
        b->alpha_cmd_cdeg = s->alpha_cmd_cdeg;
        b->alpha_meas_cdeg = servo_alpha_for_pulse(s->pulse_us);
    } else {
        b->type = MSG_PLANAR_SCAN;
        b->index = s->chunk++;
        b->alpha_cmd_cdeg = b->alpha_meas_cdeg = 0;
    }
    s->filling[fill] = i;
    return b;
}

/* Append a sample; a full block (count or span) is sealed first and a new one opened. */
static void add_sample(scanner *s, uint8_t fill, int16_t beta_q6, uint16_t distance_mm)
{
    uint8_t max = (fill == FILL_SLICE) ? SCAN_SLICE_MAX_SAMPLES : SCAN_PLANAR_MAX_SAMPLES;
    scan_block *b = s->filling[fill] < SCAN_BLOCKS ? &s->blocks[s->filling[fill]] : 0;
    int32_t delta;
    uint32_t packed;
    uint8_t *p;

    if (b && (b->n == max || (int32_t)beta_q6 - b->beta_start_q6 > SPAN_MAX_Q6)) {
        seal(s, fill, fill == FILL_SLICE ? SLICE_MORE_PARTS : 0);
        b = 0;
    }
    if (!b)
        b = open_block(s, fill, beta_q6);
    if (!b) {
        s->dropped_samples++;        /* the sender is behind: all blocks queued */
        return;
    }
    delta = (int32_t)beta_q6 - b->beta_start_q6;
    if (delta < 0)
        delta = 0;                   /* measured out of order: keep it at the start */
    packed = (uint32_t)distance_mm | ((uint32_t)((delta + 4) >> 3) << 14);
    p = &b->samples[3 * b->n++];
    p[0] = (uint8_t)packed;
    p[1] = (uint8_t)(packed >> 8);
    p[2] = (uint8_t)(packed >> 16);
}

/* ---- the window and the sweep -------------------------------------------- */

static void enter_window(scanner *s, uint32_t now_ms)
{
    s->use_window = now_ms - s->commanded_ms >= s->cfg.settle_ms;
    s->window_got = 0;
    s->slice_part = 0;
    s->phase = PHASE_IN;
}

/* The rotation has passed the window: seal its slice, move the mirror on if it was used. */
static void leave_window(scanner *s, uint32_t now_ms)
{
    s->phase = PHASE_PAST;
    if (!s->use_window)
        return;                      /* not settled: measure this position once more */
    if (!s->window_got)
        return;                      /* no sample arrived (LIDAR bytes lost): once more, or the sweep skips it */
    seal(s, FILL_SLICE, 0);
    s->window_done = 1;
    sweep_advance(&s->sw);
    command_position(s, now_ms);
}

/* A sample well before the window while this rotation is in or past it, its slice not
 * sealed: the phase was set by garbage (after lost bytes the A1 parser can run misaligned
 * for a few samples whose fake angles follow each other, rplidar.h), and the A1 is back
 * on its track before the window. Drop what was collected and measure the window when the
 * A1 really gets there (otherwise the slice held the rotation from -140 deg on, or the
 * window went by unmeasured). */
static void back_before_window(scanner *s)
{
    if (s->filling[FILL_SLICE] < SCAN_BLOCKS)
        s->blocks[s->filling[FILL_SLICE]].state = BLOCK_FREE;
    s->filling[FILL_SLICE] = SCAN_BLOCKS;
    s->phase = PHASE_AHEAD;
    s->use_window = 0;
    s->window_got = 0;
    s->slice_part = 0;
}

static void begin_rotation(scanner *s)
{
    s->phase = PHASE_AHEAD;
    s->use_window = 0;
    s->window_done = 0;
    s->slice_part = 0;
    s->chunk = 0;
    s->planar_now = s->cfg.planar_every && (s->rotation % s->cfg.planar_every) == 0;
}

static void end_rotation(scanner *s, uint32_t now_ms)
{
    if (s->phase != PHASE_PAST)
        leave_window(s, now_ms);
    seal(s, FILL_PLANAR, PLANAR_LAST_CHUNK);
    s->rotation++;
    begin_rotation(s);
}

void scan_init(scanner *s, const scan_config *clamped, uint32_t now_ms)
{
    uint8_t i;
    for (i = 0; i < SCAN_BLOCKS; i++)
        s->blocks[i].state = BLOCK_FREE;
    s->filling[FILL_SLICE] = s->filling[FILL_PLANAR] = SCAN_BLOCKS;
    s->next_ticket = 0;
    s->rotation = 0;
    s->have_prev = 0;
    s->prev_beta_q6 = 0;
    s->dropped_samples = 0;
    s->half_width_q6 = cdeg_to_q6(MIRROR_HALF_WIDTH_CDEG);
    s->cfg = *clamped;
    begin_rotation(s);
    scan_configure(s, clamped, now_ms);
}

void scan_configure(scanner *s, const scan_config *clamped, uint32_t now_ms)
{
    s->cfg = *clamped;
    s->win_min_q6 = cdeg_to_q6(s->cfg.beta_min_cdeg);
    s->win_max_q6 = cdeg_to_q6(s->cfg.beta_max_cdeg);
    sweep_init(&s->sw, sweep_positions(s->cfg.alpha_min_cdeg, s->cfg.alpha_max_cdeg,
                                       s->cfg.alpha_step_cdeg),
               s->cfg.order);
    command_position(s, now_ms);
    if (s->phase == PHASE_IN) {      /* the window under way was measured for the old config */
        if (s->filling[FILL_SLICE] < SCAN_BLOCKS)
            s->blocks[s->filling[FILL_SLICE]].state = BLOCK_FREE;
        s->filling[FILL_SLICE] = SCAN_BLOCKS;
        s->use_window = 0;
    }
}

void scan_feed(scanner *s, const rplidar_sample *sample, uint32_t now_ms)
{
    int16_t beta = scan_beta_q6(sample->angle_q6);
    uint16_t mm = (uint16_t)(((uint32_t)sample->distance_q2 + 2) >> 2);
    uint8_t raw;
    if (mm > DISTANCE_MAX_MM)
        mm = DISTANCE_MAX_MM;

    /* jitter at the seam: -179.9, then +179.9 from before it, then -179.8; taken as a rise,
       the late sample would end a rotation one sample long, so it is dropped */
    if (s->have_prev && (int32_t)beta > (int32_t)s->prev_beta_q6 + LATE_RISE_Q6)
        return;
    /* a rotation runs from beta -180 to +180: falling back by half a turn starts one */
    if (s->have_prev && (int32_t)beta < (int32_t)s->prev_beta_q6 - Q6_HALF)
        end_rotation(s, now_ms);
    s->have_prev = 1;
    s->prev_beta_q6 = beta;

    raw = beta < s->win_min_q6 ? PHASE_AHEAD : (beta <= s->win_max_q6 ? PHASE_IN : PHASE_PAST);
    if (s->phase != PHASE_AHEAD && !s->window_done && s->slice_part <= 1
        && (int32_t)beta < (int32_t)s->win_min_q6 - BEFORE_WINDOW_MARGIN_Q6)
        back_before_window(s);
    if (raw > s->phase) {
        if (s->phase == PHASE_AHEAD)
            enter_window(s, now_ms);    /* also for an empty window: the settle rule */
        if (raw == PHASE_PAST)
            leave_window(s, now_ms);
    }
    if (s->phase == PHASE_IN) {
        if (s->use_window) {
            add_sample(s, FILL_SLICE, beta, mm);
            s->window_got = 1;
        }
        return;
    }
    if (s->planar_now && (beta > s->half_width_q6 || beta < -s->half_width_q6))
        add_sample(s, FILL_PLANAR, beta, mm);
}

scan_block *scan_take_ready(scanner *s)
{
    scan_block *best = 0;
    uint8_t i;
    for (i = 0; i < SCAN_BLOCKS; i++) {
        scan_block *b = &s->blocks[i];
        if (b->state != BLOCK_READY)
            continue;
        /* oldest ticket first; tickets wrap, so compare by difference */
        if (!best || (int8_t)(b->ticket - best->ticket) < 0)
            best = b;
    }
    if (best)
        best->state = BLOCK_SENDING;
    return best;
}

void scan_release(scanner *s, scan_block *b)
{
    (void)s;
    b->state = BLOCK_FREE;
}

uint8_t scan_block_payload_len(const scan_block *b)
{
    uint8_t header = (b->type == MSG_SCAN_SLICE) ? LEN_SLICE_HEADER : LEN_PLANAR_HEADER;
    return (uint8_t)(header + 3 * b->n);
}

static uint8_t *put16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    return p + 2;
}

uint8_t scan_block_header(const scan_block *b, uint8_t *out)
{
    uint8_t *p = put16(out, b->rotation);
    *p++ = b->index;
    *p++ = b->flags;
    if (b->type == MSG_SCAN_SLICE) {
        p = put16(p, (uint16_t)b->alpha_cmd_cdeg);
        p = put16(p, (uint16_t)b->alpha_meas_cdeg);
    }
    p = put16(p, (uint16_t)b->beta_start_q6);
    return (uint8_t)(p - out);
}
