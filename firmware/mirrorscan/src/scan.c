/* scan.c — see scan.h. */
#include "scan.h"

#include "board.h"
#include "hal.h"
#include "servo.h"
#include "wire.h"

#define Q6_FULL  23040
#define Q6_HALF  11520
#define ROTATION_FALLBACK_Q6 5760   /* beta falling back by > 90 deg = new rotation */
#define DISTANCE_MAX_MM 16383

int16_t scan_beta_q6(uint16_t angle_q6)
{
    int32_t b = (int32_t)angle_q6 - MIRROR_AZIMUTH_Q6;
    while (b > Q6_HALF) b -= Q6_FULL;
    while (b <= -Q6_HALF) b += Q6_FULL;
    return (int16_t)b;
}

/* beta_q6 / 64 deg against cdeg / 100 deg, exactly */
static uint8_t in_window(const scanner *s, int16_t beta_q6)
{
    int32_t b = (int32_t)beta_q6 * 100;
    return b >= (int32_t)s->cfg.beta_min_cdeg * 64 && b <= (int32_t)s->cfg.beta_max_cdeg * 64;
}

static void command_position(scanner *s, uint32_t now_ms)
{
    s->alpha_cmd_cdeg = (int16_t)(s->cfg.alpha_min_cdeg +
                                  (int32_t)s->sw.index * s->cfg.alpha_step_cdeg);
    s->pulse_us = servo_pulse_for_alpha(s->alpha_cmd_cdeg);
    s->commanded_ms = now_ms;
    hal_servo_write_us(s->pulse_us);
}

static void seal(scanner *s, uint8_t extra_flags)
{
    scan_block *b;
    if (s->filling >= SCAN_BLOCKS)
        return;
    b = &s->blocks[s->filling];
    b->flags |= extra_flags;
    b->state = BLOCK_READY;
    b->ticket = s->next_ticket++;
    s->filling = SCAN_BLOCKS;
}

static void discard_filling(scanner *s)
{
    if (s->filling < SCAN_BLOCKS)
        s->blocks[s->filling].state = BLOCK_FREE;
    s->filling = SCAN_BLOCKS;
}

/* The block being filled with `type`, or a fresh one starting at beta; 0 if none free. */
static scan_block *open_block(scanner *s, uint8_t type, int16_t beta_q6)
{
    uint8_t i;
    scan_block *b;
    if (s->filling < SCAN_BLOCKS) {
        b = &s->blocks[s->filling];
        if (b->type == type)
            return b;
        seal(s, 0);               /* not expected: the caller seals at boundaries */
    }
    for (i = 0; i < SCAN_BLOCKS; i++)
        if (s->blocks[i].state == BLOCK_FREE)
            break;
    if (i == SCAN_BLOCKS)
        return 0;
    b = &s->blocks[i];
    b->state = BLOCK_FILLING;
    b->type = type;
    b->n = 0;
    b->flags = 0;
    b->rotation = s->rotation;
    b->beta_start_q6 = beta_q6;
    if (type == MSG_SCAN_SLICE) {
        b->index = s->sw.index;
        if (s->sw.first && s->slice_part == 0)
            b->flags = SLICE_FIRST_OF_SWEEP;
        s->slice_part++;
        b->alpha_cmd_cdeg = s->alpha_cmd_cdeg;
        b->alpha_meas_cdeg = servo_alpha_for_pulse(s->pulse_us);
    } else {
        b->index = s->chunk++;
        b->alpha_cmd_cdeg = b->alpha_meas_cdeg = 0;
    }
    s->filling = i;
    return b;
}

/* Append a sample; seals the block first if it is full or the offset would overflow. */
static void add_sample(scanner *s, uint8_t type, int16_t beta_q6, uint16_t distance_mm)
{
    uint8_t max = (type == MSG_SCAN_SLICE) ? SCAN_SLICE_MAX_SAMPLES : SCAN_PLANAR_MAX_SAMPLES;
    scan_block *b = open_block(s, type, beta_q6);
    int32_t offset;
    uint32_t packed;
    uint8_t *p;

    if (!b) {
        s->dropped_samples++;
        return;
    }
    offset = ((int32_t)beta_q6 - b->beta_start_q6) >> 3;
    if (b->n == max || offset > SCAN_OFFSET_MAX_Q3) {
        seal(s, type == MSG_SCAN_SLICE ? SLICE_MORE_PARTS : 0);
        b = open_block(s, type, beta_q6);
        if (!b) {
            s->dropped_samples++;
            return;
        }
        offset = 0;
    }
    if (offset < 0)
        offset = 0;               /* a sample measured out of order: keep it at the start */
    packed = (uint32_t)distance_mm | ((uint32_t)offset << 14);
    p = &b->samples[3 * b->n++];
    p[0] = (uint8_t)packed;
    p[1] = (uint8_t)(packed >> 8);
    p[2] = (uint8_t)(packed >> 16);
}

static uint8_t settled(const scanner *s, uint32_t now_ms)
{
    return now_ms - s->commanded_ms >= s->cfg.settle_ms;
}

/* The rotation has passed the window: seal its slice, move the mirror on if it was used. */
static void pass_window(scanner *s, uint32_t now_ms)
{
    uint8_t used = (s->window == WINDOW_USED) ||
                   (s->window == WINDOW_AHEAD && settled(s, now_ms)); /* empty window */
    if (s->window == WINDOW_USED && s->filling < SCAN_BLOCKS &&
        s->blocks[s->filling].type == MSG_SCAN_SLICE)
        seal(s, 0);
    s->window = WINDOW_PASSED;
    if (used) {
        sweep_advance(&s->sw);
        command_position(s, now_ms);
    }
}

static void new_rotation(scanner *s, uint32_t now_ms)
{
    if (s->window != WINDOW_PASSED)
        pass_window(s, now_ms);
    if (s->filling < SCAN_BLOCKS && s->blocks[s->filling].type == MSG_PLANAR_SCAN)
        seal(s, PLANAR_LAST_CHUNK);
    else
        seal(s, 0);
    s->rotation++;
    s->window = WINDOW_AHEAD;
    s->slice_part = 0;
    s->chunk = 0;
    s->planar_now = s->cfg.planar_every && (s->rotation % s->cfg.planar_every) == 0;
}

void scan_init(scanner *s, const scan_config *clamped, uint32_t now_ms)
{
    uint8_t i;
    for (i = 0; i < SCAN_BLOCKS; i++)
        s->blocks[i].state = BLOCK_FREE;
    s->filling = SCAN_BLOCKS;
    s->next_ticket = 0;
    s->rotation = 0;
    s->have_prev = 0;
    s->prev_beta_q6 = 0;
    s->dropped_samples = 0;
    s->window = WINDOW_AHEAD;
    s->slice_part = 0;
    s->chunk = 0;
    scan_configure(s, clamped, now_ms);
    s->planar_now = s->cfg.planar_every != 0;
}

void scan_configure(scanner *s, const scan_config *clamped, uint32_t now_ms)
{
    s->cfg = *clamped;
    if (s->filling < SCAN_BLOCKS && s->blocks[s->filling].type == MSG_SCAN_SLICE)
        discard_filling(s);      /* measured under the old config */
    sweep_init(&s->sw, sweep_positions(s->cfg.alpha_min_cdeg, s->cfg.alpha_max_cdeg,
                                       s->cfg.alpha_step_cdeg),
               s->cfg.order);
    command_position(s, now_ms);
    s->slice_part = 0;
    /* the rest of this rotation: a window already under way is not used */
    if (!s->have_prev || (int32_t)s->prev_beta_q6 * 100 < (int32_t)s->cfg.beta_min_cdeg * 64)
        s->window = WINDOW_AHEAD;
    else
        s->window = in_window(s, s->prev_beta_q6) ? WINDOW_SKIPPED : WINDOW_PASSED;
    s->planar_now = s->planar_now && s->cfg.planar_every != 0;
}

void scan_feed(scanner *s, const rplidar_sample *sample, uint32_t now_ms)
{
    int16_t beta = scan_beta_q6(sample->angle_q6);
    uint16_t mm = sample->distance_q2 >> 2;
    if (mm > DISTANCE_MAX_MM)
        mm = DISTANCE_MAX_MM;

    if (s->have_prev && (int32_t)beta < (int32_t)s->prev_beta_q6 - ROTATION_FALLBACK_Q6)
        new_rotation(s, now_ms);
    s->have_prev = 1;
    s->prev_beta_q6 = beta;

    if (in_window(s, beta)) {
        if (s->window == WINDOW_AHEAD) {
            if (s->filling < SCAN_BLOCKS)
                seal(s, 0);           /* the planar chunk before the window */
            s->window = settled(s, now_ms) ? WINDOW_USED : WINDOW_SKIPPED;
        }
        if (s->window == WINDOW_USED)
            add_sample(s, MSG_SCAN_SLICE, beta, mm);
        return;                       /* mirror samples never go to planar chunks */
    }
    if (s->window != WINDOW_PASSED && (int32_t)beta * 100 > (int32_t)s->cfg.beta_max_cdeg * 64)
        pass_window(s, now_ms);
    if (s->planar_now)
        add_sample(s, MSG_PLANAR_SCAN, beta, mm);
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
