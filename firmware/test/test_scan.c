/* test_scan.c — window selection, planar chunks, settle rule and sweep pace. */
#include <string.h>

#include "board.h"
#include "check.h"
#include "config.h"
#include "fake_hal.h"
#include "scan.h"
#include "wire.h"

#define MAX_RECORDS 2000

typedef struct {
    uint8_t type, n, index, flags;
    uint16_t rotation;
    int16_t alpha_cmd, beta_start;
    int16_t beta[SCAN_PLANAR_MAX_SAMPLES];      /* decoded: start + offset * 8 */
    uint16_t mm[SCAN_PLANAR_MAX_SAMPLES];
} record;

static record recs[MAX_RECORDS];
static int n_recs;
static scanner sc;

static void drain(void)
{
    scan_block *b;
    while ((b = scan_take_ready(&sc)) != 0) {
        record *r = &recs[n_recs < MAX_RECORDS ? n_recs++ : MAX_RECORDS - 1];
        int i;
        r->type = b->type;
        r->n = b->n;
        r->index = b->index;
        r->flags = b->flags;
        r->rotation = b->rotation;
        r->alpha_cmd = b->alpha_cmd_cdeg;
        r->beta_start = b->beta_start_q6;
        for (i = 0; i < b->n; i++) {
            const uint8_t *p = &b->samples[3 * i];
            uint32_t w = p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16);
            r->mm[i] = (uint16_t)(w & 0x3FFF);
            r->beta[i] = (int16_t)(b->beta_start_q6 + (int16_t)((w >> 14) * 8));
        }
        scan_release(&sc, b);
    }
}

/* A1 spinning at `samples_per_rev` samples a rotation, 7.5 Hz; distance = angle / 2 mm, so
 * every delivered sample tells which angle it came from. Feeds until t_end_us. */
static uint32_t a1_t_us;
static uint32_t a1_i;
static void spin(uint32_t samples_per_rev, uint32_t t_end_us, int drain_each)
{
    uint32_t dt_us = 133333u / samples_per_rev;
    while (a1_t_us < t_end_us) {
        rplidar_sample s;
        s.angle_q6 = (uint16_t)((uint32_t)a1_i * 23040u / samples_per_rev % 23040u);
        s.distance_q2 = (uint16_t)(4 * (s.angle_q6 / 2));
        s.quality = 15;
        s.start = (a1_i % samples_per_rev) == 0;
        scan_feed(&sc, &s, a1_t_us / 1000);
        if (drain_each)
            drain();
        a1_i++;
        a1_t_us += dt_us;
    }
}

static void start(const scan_config *c)
{
    fake_reset();
    n_recs = 0;
    a1_t_us = 0;
    a1_i = 0;
    scan_init(&sc, c, 0);
}

static int16_t beta_of_mm(uint16_t mm)
{
    return scan_beta_q6((uint16_t)(2 * mm));
}

static void test_default_rotations(void)
{
    scan_config c;
    int i, j, slices = 0, planar_samples[40] = {0}, slice_samples[40] = {0};
    int last_chunk_seen[40] = {0};
    static const int order[] = {0, 16, 8, 4, 20, 12, 2, 18, 10, 6, 14, 1};
    config_defaults(&c);
    start(&c);
    CHECK_EQ(fake.servo_us, 1000);                   /* alpha_min commanded at boot */
    spin(267, 30 * 133333u, 1);
    CHECK(n_recs > 0);
    for (i = 0; i < n_recs; i++) {
        record *r = &recs[i];
        CHECK(r->rotation < 40);
        if (r->rotation >= 40)
            continue;
        for (j = 0; j < r->n; j++) {
            int16_t real = beta_of_mm(r->mm[j]);
            CHECK(r->beta[j] - real <= 5 && real - r->beta[j] <= 5);   /* 1/8 deg rounding + 1 from mm */
            if (r->type == MSG_SCAN_SLICE)
                CHECK(real >= -1280 && real <= 1280);       /* inside +-20 deg */
            else
                CHECK(real > 1600 || real < -1600);         /* off the +-25 deg mirror */
        }
        if (r->type == MSG_SCAN_SLICE) {
            if (slices < 12) {
                CHECK_EQ(r->index, order[slices]);
                CHECK_EQ(r->alpha_cmd, order[slices] * 100);
                CHECK_EQ(r->flags, slices == 0 ? SLICE_FIRST_OF_SWEEP : 0);
            }
            slices++;
            slice_samples[r->rotation] += r->n;
        } else {
            CHECK(r->n <= SCAN_PLANAR_MAX_SAMPLES);
            CHECK(r->beta[r->n - 1] - r->beta_start <= 1023 * 8);
            CHECK(!last_chunk_seen[r->rotation]);            /* nothing after the last */
            if (r->flags & PLANAR_LAST_CHUNK)
                last_chunk_seen[r->rotation] = 1;
            planar_samples[r->rotation] += r->n;
        }
    }
    /* rotation 0 starts at beta 0, mid-window, right after boot: not settled, skipped;
     * from rotation 1 on, every rotation has a slice (settle 20 ms < one rotation) */
    CHECK_EQ(slice_samples[0], 0);
    CHECK_EQ(slices, 29 - 1 + 1);
    for (i = 1; i < 29; i++) {
        int in_window = 0, off_mirror = 0;
        uint32_t k;
        for (k = 0; k < 267; k++) {
            int16_t b = scan_beta_q6((uint16_t)(k * 23040u / 267));
            in_window += (b >= -1280 && b <= 1280);
            off_mirror += (b > 1600 || b < -1600);
        }
        CHECK_EQ(slice_samples[i], in_window);
        CHECK_EQ(planar_samples[i], off_mirror);
        CHECK(last_chunk_seen[i]);
    }
    /* the mirror is already at the next position: order[29 % 21 ...] is past the table */
    CHECK(fake.servo_us >= 1000 && fake.servo_us <= 1200);
}

static void test_settle_waits(void)
{
    scan_config c;
    int i, slices = 0;
    config_defaults(&c);
    c.settle_ms = 1000;
    start(&c);
    spin(267, 45 * 133333u, 1);                      /* 6 s */
    for (i = 0; i < n_recs; i++) {
        if (recs[i].type != MSG_SCAN_SLICE)
            continue;
        /* each position waits ~8 rotations for its window */
        static const int order[] = {0, 16, 8, 4, 20, 12, 2};
        CHECK_EQ(recs[i].index, order[slices < 7 ? slices : 6]);
        if (slices > 0)
            CHECK(recs[i].rotation >= 8 * slices);
        slices++;
    }
    CHECK(slices >= 4 && slices <= 6);
}

static void test_split_window(void)
{
    scan_config c;
    int i, parts = 0, total = 0, first_rot = -1;
    config_defaults(&c);
    c.planar_every = 0;                              /* no planar: only slices */
    start(&c);
    spin(1440, 3 * 133333u, 1);                      /* 0.25 deg steps: 161 window samples */
    for (i = 0; i < n_recs; i++) {
        record *r = &recs[i];
        CHECK_EQ(r->type, MSG_SCAN_SLICE);
        if (first_rot < 0)
            first_rot = r->rotation;
        if (r->rotation != first_rot)
            continue;
        if (parts == 0) {
            CHECK_EQ(r->n, SCAN_SLICE_MAX_SAMPLES);
            CHECK_EQ(r->flags, SLICE_FIRST_OF_SWEEP | SLICE_MORE_PARTS);
        } else {
            CHECK_EQ(r->flags & SLICE_FIRST_OF_SWEEP, 0);
        }
        total += r->n;
        parts++;
    }
    CHECK_EQ(parts, 2);
    CHECK_EQ(total, 161);
    CHECK_EQ(recs[1].flags & SLICE_MORE_PARTS, 0);
}

static void test_planar_every(void)
{
    scan_config c;
    int i, rot_with_planar[20] = {0};
    config_defaults(&c);
    c.planar_every = 3;
    start(&c);
    spin(267, 12 * 133333u, 1);
    for (i = 0; i < n_recs; i++)
        if (recs[i].type == MSG_PLANAR_SCAN && recs[i].rotation < 20)
            rot_with_planar[recs[i].rotation] = 1;
    for (i = 0; i < 11; i++)
        CHECK_EQ(rot_with_planar[i], i % 3 == 0);
}

static void test_slow_sender(void)
{
    scan_config c;
    int i, slices_after = 0;
    config_defaults(&c);
    start(&c);
    spin(267, 3 * 133333u, 0);                       /* nobody sends: blocks run out */
    CHECK(sc.dropped_samples > 0);
    drain();
    n_recs = 0;
    spin(267, 8 * 133333u, 1);                       /* and it recovers */
    for (i = 0; i < n_recs; i++)
        slices_after += recs[i].type == MSG_SCAN_SLICE;
    CHECK(slices_after >= 4);
}

/* All window samples of rotation 3 lost (e.g. UART overruns while a command arrives): that
 * position must be measured in the next rotation, not skipped. */
static void test_lost_window_repeats_position(void)
{
    static const int order[] = {0, 16, 8, 4, 20, 12, 2};
    const uint32_t spr = 267;
    scan_config c;
    int i, slices = 0, missing_rotation = 0;
    config_defaults(&c);
    start(&c);
    while (a1_t_us < 10 * 133333u) {
        rplidar_sample s;
        uint16_t deg;
        s.angle_q6 = (uint16_t)((uint32_t)a1_i * 23040u / spr % 23040u);
        s.distance_q2 = (uint16_t)(4 * (s.angle_q6 / 2));
        s.quality = 15;
        s.start = (a1_i % spr) == 0;
        deg = s.angle_q6 / 64;
        /* beta rotations start at A1 angle 180: shift by half a turn to name them */
        if (!((a1_i + spr / 2) / spr == 3 && (deg < 25 || deg >= 335)))
            scan_feed(&sc, &s, a1_t_us / 1000);
        drain();
        a1_i++;
        a1_t_us += 133333u / spr;
    }
    for (i = 0; i < n_recs; i++) {
        if (recs[i].type != MSG_SCAN_SLICE)
            continue;
        if (slices < 7)
            CHECK_EQ(recs[i].index, order[slices]);
        if (recs[i].rotation == 3)
            missing_rotation = -1;                   /* rotation 3 must have no slice */
        slices++;
    }
    CHECK(missing_rotation == 0);
    CHECK(slices >= 7);
}

static void test_reconfigure_mid_window(void)
{
    scan_config c, c2;
    int i, slices = 0;
    config_defaults(&c);
    start(&c);
    spin(267, 2 * 133333u + 3000, 1);                /* rotation 2 begins at beta 0... */
    /* find a moment inside the window: A1 angle ~ 10 deg of rotation 3 */
    for (i = 0; i < 1000 && !(sc.phase == PHASE_IN && sc.prev_beta_q6 > 300); i++)
        spin(267, a1_t_us + 1, 1);
    CHECK(sc.phase == PHASE_IN);
    c2 = c;
    c2.order = SWEEP_LINEAR;
    c2.alpha_min_cdeg = 500;
    c2.alpha_max_cdeg = 1000;
    n_recs = 0;
    scan_configure(&sc, &c2, a1_t_us / 1000);
    CHECK_EQ(fake.servo_us, 1050);                   /* restarted at its first position */
    spin(267, a1_t_us + 4 * 133333u, 1);
    for (i = 0; i < n_recs; i++) {
        if (recs[i].type != MSG_SCAN_SLICE)
            continue;
        CHECK_EQ(recs[i].alpha_cmd, 500 + 100 * slices);   /* linear from alpha_min */
        CHECK_EQ(recs[i].flags & SLICE_FIRST_OF_SWEEP, slices == 0);
        slices++;
    }
    CHECK(slices >= 3);
}

/* After lost bytes the A1 parser can hand out a few misaligned samples whose fake angles
 * follow each other (rplidar.h), so a run of them passes the angle track: in the window
 * while the A1 is before it (the slice then held the rotation from there on: betas from
 * -140 deg on simavr), or past it (the window went by unmeasured). Seeded: every rotation
 * gets one such run at a random point before the window, alternately in and past it. */
static uint32_t garbage_rand;
static uint32_t next_garbage(uint32_t n)
{
    garbage_rand = garbage_rand * 1103515245u + 12345u;
    return (garbage_rand >> 8) % n;
}

static void test_garbage_run_before_the_window(void)
{
    const uint32_t spr = 267;
    scan_config c;
    uint32_t seed;
    for (seed = 1; seed <= 8; seed++) {
        int i, slices = 0, bad = 0, gaps = 0, prev_rot = -1, rot = -1;
        int32_t at = 0, garbage = 0;
        garbage_rand = seed;
        config_defaults(&c);
        start(&c);
        while (a1_t_us < 12 * 133333u) {
            rplidar_sample s;
            int16_t beta;
            s.angle_q6 = (uint16_t)((uint32_t)a1_i * 23040u / spr % 23040u);
            s.distance_q2 = (uint16_t)(4 * (s.angle_q6 / 2));
            s.quality = 15;
            s.start = (a1_i % spr) == 0;
            beta = scan_beta_q6(s.angle_q6);
            if (sc.rotation != rot) {        /* a new rotation: where its garbage run goes */
                rot = sc.rotation;
                at = -150 * 64 + (int32_t)next_garbage(110 * 64);          /* -150 .. -40 deg */
                garbage = (rot & 1) ? -19 * 64 + (int32_t)next_garbage(38 * 64)   /* in */
                                    : 25 * 64 + (int32_t)next_garbage((uint32_t)(at + 175 * 64 - 25 * 64));
            }
            if (rot > 0 && at && beta >= at) {
                int k;
                for (k = 0; k < 3; k++) {    /* three fake samples, 0.5 deg apart */
                    rplidar_sample g = s;
                    g.angle_q6 = (uint16_t)((garbage + 32 * k + 23040 + MIRROR_AZIMUTH_Q6) % 23040);
                    g.distance_q2 = 4 * 777;
                    scan_feed(&sc, &g, a1_t_us / 1000);
                }
                at = 0;
            }
            scan_feed(&sc, &s, a1_t_us / 1000);
            drain();
            a1_i++;
            a1_t_us += 133333u / spr;
        }
        for (i = 0; i < n_recs; i++) {
            int j;
            if (recs[i].type != MSG_SCAN_SLICE)
                continue;
            for (j = 0; j < recs[i].n; j++)
                if (recs[i].beta[j] < -1280 - 4 || recs[i].beta[j] > 1280 + 4 || recs[i].mm[j] == 777)
                    bad++;
            if (prev_rot >= 0 && recs[i].rotation != prev_rot + 1)
                gaps++;
            prev_rot = recs[i].rotation;
            slices++;
        }
        CHECK_EQ(bad, 0);                    /* window samples only, no fake one */
        CHECK_EQ(gaps, 0);                   /* every rotation measured its window */
        CHECK(slices >= 10);
    }
}

#define Q6_HALF_TURN 11520

static void test_late_sample_at_the_seam(void)
{
    /* each turn's second sample comes from before the seam (+179 deg, jitter): it is dropped,
     * so 10 turns make 10 rotations, not 20 with a two-sample one between each */
    const uint32_t spr = 267;
    scan_config c;
    uint32_t i;
    config_defaults(&c);
    start(&c);
    for (i = 0; i < 10 * spr + 5; i++) {
        rplidar_sample s;
        int32_t beta = -Q6_HALF_TURN + 1 + (int32_t)((i % spr) * 23040u / spr);
        if (i % spr == 1)
            beta = 179 * 64;
        s.angle_q6 = (uint16_t)((beta + 23040 + MIRROR_AZIMUTH_Q6) % 23040);
        s.distance_q2 = 4 * 1000;
        s.quality = 15;
        s.start = 0;
        scan_feed(&sc, &s, a1_t_us / 1000);
        drain();
        a1_t_us += 133333u / spr;
    }
    CHECK_EQ(sc.rotation, 10);
}

void test_scan(void)
{
    test_default_rotations();
    test_settle_waits();
    test_split_window();
    test_planar_every();
    test_slow_sender();
    test_reconfigure_mid_window();
    test_lost_window_repeats_position();
    test_garbage_run_before_the_window();
    test_late_sample_at_the_seam();
}
