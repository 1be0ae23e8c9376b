/* rplidar.c — see rplidar.h. */
#include "rplidar.h"

#include "board.h"

static const uint8_t SCAN_DESCRIPTOR[7] = {0xA5, 0x5A, 0x05, 0x00, 0x00, 0x40, 0x81};

void rplidar_parser_init(rplidar_parser *p)
{
    p->n = 0;
    p->lost = 0;
}

/* Does buf[0..n) look like the beginning of a sample? */
static uint8_t prefix_valid(const uint8_t *b, uint8_t n)
{
    if (n >= 1 && !((b[0] ^ (b[0] >> 1)) & 1u))
        return 0;                         /* S and !S must differ */
    if (n >= 2 && !(b[1] & 1u))
        return 0;                         /* check bit C */
    if (n >= 3 && (uint16_t)((b[1] | ((uint16_t)b[2] << 8)) >> 1) >= RPLIDAR_ANGLE_Q6_FULL)
        return 0;
    return 1;
}

uint8_t rplidar_parser_feed(rplidar_parser *p, uint8_t byte, rplidar_sample *out)
{
    p->buf[p->n++] = byte;
    /* drop leading bytes until what is held can still be a sample (at most 4 passes) */
    while (p->n > 0 && !prefix_valid(p->buf, p->n)) {
        uint8_t i;
        for (i = 1; i < p->n; i++)
            p->buf[i - 1] = p->buf[i];
        p->n--;
        p->lost++;
    }
    if (p->n < 5)
        return 0;
    p->n = 0;
    out->start = p->buf[0] & 1u;
    out->quality = p->buf[0] >> 2;
    out->angle_q6 = (uint16_t)((p->buf[1] | ((uint16_t)p->buf[2] << 8)) >> 1);
    out->distance_q2 = (uint16_t)(p->buf[3] | ((uint16_t)p->buf[4] << 8));
    return 1;
}

/* ---- driver ------------------------------------------------------------- */

static void request(rplidar *l, uint8_t cmd)
{
    uint8_t req[2];
    req[0] = RPLIDAR_SYNC;
    req[1] = cmd;
    l->send(req, 2);
}

static void enter(rplidar *l, uint8_t state, uint32_t now_ms)
{
    l->state = state;
    l->since_ms = now_ms;
    l->desc_n = 0;
    l->parser.n = 0;
    l->have_angle = 0;        /* a new scan may start anywhere */
    l->cand_n = 0;
}

#define FOLLOW_MIN_Q6 (-64)   /* -1 deg: the A1's own jitter              */
#define FOLLOW_MAX_Q6 384     /* +6 deg: a few samples lost in a row      */
#define CANDIDATE_RUN 3

/* Does `angle` follow `prev` (mod 360 deg)? */
static uint8_t follows(uint16_t prev, uint16_t angle)
{
    int32_t d = (int32_t)angle - prev;
    if (d <= -(int32_t)(RPLIDAR_ANGLE_Q6_FULL / 2)) d += RPLIDAR_ANGLE_Q6_FULL;
    if (d > (int32_t)(RPLIDAR_ANGLE_Q6_FULL / 2)) d -= RPLIDAR_ANGLE_Q6_FULL;
    return d >= FOLLOW_MIN_Q6 && d <= FOLLOW_MAX_Q6;
}

/* 1 if the sample belongs to the A1's angle track (see rplidar.h). */
static uint8_t plausible(rplidar *l, uint16_t angle)
{
    if (!l->have_angle || follows(l->last_angle_q6, angle)) {
        l->have_angle = 1;
        l->last_angle_q6 = angle;
        l->cand_n = 0;
        return 1;
    }
    if (l->cand_n && follows(l->cand_angle_q6, angle))
        l->cand_n++;
    else
        l->cand_n = 1;
    l->cand_angle_q6 = angle;
    if (l->cand_n == CANDIDATE_RUN) {   /* the track moved: follow it */
        l->last_angle_q6 = angle;
        l->cand_n = 0;
        return 1;
    }
    l->parser.lost = (uint16_t)(l->parser.lost + 5);
    return 0;
}

void rplidar_init(rplidar *l, rplidar_send_fn send, uint32_t now_ms)
{
    l->send = send;
    rplidar_parser_init(&l->parser);
    l->restarts = 0;
    l->last_sample_ms = now_ms;
    request(l, RPLIDAR_CMD_STOP);      /* whatever it was doing before we booted */
    enter(l, RPLIDAR_STOPPING, now_ms);
}

uint8_t rplidar_feed(rplidar *l, uint8_t byte, uint32_t now_ms, rplidar_sample *out)
{
    switch (l->state) {
    case RPLIDAR_WAIT_DESCRIPTOR:
        /* anything before the descriptor (old samples, the boot banner) is noise */
        if (byte == SCAN_DESCRIPTOR[l->desc_n])
            l->desc_n++;
        else
            l->desc_n = (byte == SCAN_DESCRIPTOR[0]) ? 1 : 0;
        if (l->desc_n == sizeof SCAN_DESCRIPTOR) {
            enter(l, RPLIDAR_SCANNING, now_ms);
            l->last_sample_ms = now_ms;
        }
        return 0;
    case RPLIDAR_SCANNING:
        if (rplidar_parser_feed(&l->parser, byte, out) && plausible(l, out->angle_q6)) {
            l->last_sample_ms = now_ms;
            return 1;
        }
        return 0;
    default:                           /* stopping / resetting: ignore */
        return 0;
    }
}

uint8_t rplidar_poll(rplidar *l, uint32_t now_ms)
{
    uint32_t in_state = now_ms - l->since_ms;
    switch (l->state) {
    case RPLIDAR_STOPPING:
        if (in_state >= LIDAR_STOP_WAIT_MS) {
            request(l, RPLIDAR_CMD_SCAN);
            enter(l, RPLIDAR_WAIT_DESCRIPTOR, now_ms);
        }
        break;
    case RPLIDAR_RESETTING:
        if (in_state >= LIDAR_RESET_WAIT_MS) {
            request(l, RPLIDAR_CMD_STOP);
            enter(l, RPLIDAR_STOPPING, now_ms);
        }
        break;
    case RPLIDAR_WAIT_DESCRIPTOR:
        if (in_state >= LIDAR_DESCRIPTOR_MS) {
            request(l, RPLIDAR_CMD_RESET);
            enter(l, RPLIDAR_RESETTING, now_ms);
            l->restarts++;
            return RPLIDAR_SILENT;
        }
        break;
    case RPLIDAR_SCANNING:
        if (now_ms - l->last_sample_ms >= LIDAR_STALL_MS) {
            request(l, RPLIDAR_CMD_STOP);
            enter(l, RPLIDAR_STOPPING, now_ms);
            l->restarts++;
            return RPLIDAR_STALLED;
        }
        break;
    }
    return RPLIDAR_OK;
}
