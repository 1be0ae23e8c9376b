/* test_rplidar.c — A1 sample parser (resync, lost bytes) and driver (requests, recovery). */
#include <string.h>

#include "check.h"
#include "fake_hal.h"
#include "rplidar.h"

static int make_sample(uint8_t *out, uint16_t angle_q6, uint16_t distance_q2, uint8_t start)
{
    uint16_t a = (uint16_t)((angle_q6 << 1) | 1u);         /* check bit C = 1 */
    out[0] = (uint8_t)((15u << 2) | (start ? 1u : 2u));    /* quality 15, S / !S */
    out[1] = (uint8_t)a;
    out[2] = (uint8_t)(a >> 8);
    out[3] = (uint8_t)distance_q2;
    out[4] = (uint8_t)(distance_q2 >> 8);
    return 5;
}

static int stream_of(uint8_t *buf, int n_samples)
{
    int i, n = 0;
    for (i = 0; i < n_samples; i++)
        n += make_sample(buf + n, (uint16_t)((i * 86) % 23040), (uint16_t)(1000 + 4 * i), i % 267 == 0);
    return n;
}

static void test_clean_stream(void)
{
    static uint8_t buf[5 * 300];
    rplidar_parser p;
    rplidar_sample s;
    int n = stream_of(buf, 300), i, got = 0;
    rplidar_parser_init(&p);
    for (i = 0; i < n; i++) {
        if (rplidar_parser_feed(&p, buf[i], &s)) {
            CHECK_EQ(s.angle_q6, (got * 86) % 23040);
            CHECK_EQ(s.distance_q2, 1000 + 4 * got);
            CHECK_EQ(s.quality, 15);
            CHECK_EQ(s.start, got % 267 == 0);
            got++;
        }
    }
    CHECK_EQ(got, 300);
    CHECK_EQ(p.lost, 0);
}

static void test_garbage_then_samples(void)
{
    /* bytes that can never start a sample (S == !S) are dropped one by one */
    static const uint8_t garbage[] = {0x00, 0x03, 0xFC, 0xFF, 0x00};
    static uint8_t buf[5 * 50];
    rplidar_parser p;
    rplidar_sample s;
    int n = stream_of(buf, 50), i, got = 0;
    rplidar_parser_init(&p);
    for (i = 0; i < (int)sizeof garbage; i++)
        CHECK_EQ(rplidar_parser_feed(&p, garbage[i], &s), 0);
    for (i = 0; i < n; i++)
        if (rplidar_parser_feed(&p, buf[i], &s)) {
            CHECK_EQ(s.angle_q6, got * 86);
            got++;
        }
    CHECK_EQ(got, 50);
    CHECK_EQ(p.lost, (int)sizeof garbage);

    /* a valid-looking first byte with a bad check bit: dropped, the real sample follows */
    rplidar_parser_init(&p);
    got = 0;
    rplidar_parser_feed(&p, 0x3E, &s);           /* S=0 !S=1: plausible start */
    rplidar_parser_feed(&p, 0x10, &s);           /* C = 0: not a sample */
    for (i = 0; i < n; i++)
        got += rplidar_parser_feed(&p, buf[i], &s);
    CHECK_EQ(got, 50);
    CHECK_EQ(p.lost, 2);
}

static void test_lost_bytes_resync(void)
{
    /* 3 bytes vanish (SoftwareSerial had interrupts off) at every possible place */
    static uint8_t buf[5 * 80], cut[5 * 80];
    int n = stream_of(buf, 80), at;
    for (at = 100; at < 115; at++) {
        rplidar_parser p;
        rplidar_sample s;
        int m = 0, i, got = 0, tail_ok = 0;
        for (i = 0; i < n; i++)
            if (i < at || i >= at + 3)
                cut[m++] = buf[i];
        rplidar_parser_init(&p);
        for (i = 0; i < m; i++) {
            if (rplidar_parser_feed(&p, cut[i], &s)) {
                got++;
                /* after the gap the stream is aligned again: the last samples are exact */
                if (i >= m - 5 * 10 && s.angle_q6 % 86 == 0 && s.distance_q2 == 1000 + 4 * (s.angle_q6 / 86))
                    tail_ok++;
            }
        }
        CHECK(got <= 80);
        CHECK(got >= 76);
        CHECK(p.lost > 0);               /* counted, not silent */
        CHECK_EQ(tail_ok, 10);
    }
}

static uint8_t sent[64];
static int n_sent;
static void record_send(const uint8_t *b, uint8_t n)
{
    while (n-- && n_sent < (int)sizeof sent)
        sent[n_sent++] = *b++;
}

static void feed_all(rplidar *l, const uint8_t *b, int n, uint32_t t, int *samples)
{
    rplidar_sample s;
    int i;
    for (i = 0; i < n; i++)
        *samples += rplidar_feed(l, b[i], t, &s);
}

static void test_driver(void)
{
    static const uint8_t banner[] = "RP LIDAR System.\r\nFirmware Ver 1.29\r\n";
    static const uint8_t descriptor[] = {0xA5, 0x5A, 0x05, 0x00, 0x00, 0x40, 0x81};
    static uint8_t samples[5 * 20];
    rplidar l;
    int got = 0, ns = stream_of(samples, 20);
    uint32_t t = 1000;

    n_sent = 0;
    rplidar_init(&l, record_send, t);
    CHECK_EQ(n_sent, 2);
    CHECK(sent[0] == 0xA5 && sent[1] == 0x25);        /* STOP first */
    CHECK_EQ(rplidar_poll(&l, t + 5), RPLIDAR_OK);
    CHECK_EQ(n_sent, 2);                              /* waits >= 1 ms after STOP */
    rplidar_poll(&l, t += 10);
    CHECK_EQ(n_sent, 4);
    CHECK(sent[2] == 0xA5 && sent[3] == 0x20);        /* SCAN */
    CHECK_EQ(l.state, RPLIDAR_WAIT_DESCRIPTOR);

    /* old samples and noise before the descriptor are ignored, then samples flow */
    feed_all(&l, samples, 12, t, &got);
    feed_all(&l, descriptor, 3, t, &got);
    feed_all(&l, descriptor, 7, t, &got);             /* a broken descriptor, then a real one */
    CHECK_EQ(l.state, RPLIDAR_SCANNING);
    CHECK_EQ(got, 0);
    feed_all(&l, samples, ns, t, &got);
    CHECK_EQ(got, 20);

    /* a stall: no sample for LIDAR_STALL_MS -> STOP, then SCAN again */
    CHECK_EQ(rplidar_poll(&l, t + 999), RPLIDAR_OK);
    CHECK_EQ(rplidar_poll(&l, t += 1000), RPLIDAR_STALLED);
    CHECK_EQ(l.restarts, 1);
    CHECK(sent[n_sent - 1] == 0x25);
    rplidar_poll(&l, t += 10);
    CHECK(sent[n_sent - 1] == 0x20);

    /* silent A1 (e.g. it reset and printed its banner): no descriptor -> RESET */
    feed_all(&l, banner, (int)sizeof banner - 1, t, &got);
    CHECK_EQ(rplidar_poll(&l, t += 1000), RPLIDAR_SILENT);
    CHECK_EQ(l.restarts, 2);
    CHECK(sent[n_sent - 2] == 0xA5 && sent[n_sent - 1] == 0x40);
    CHECK_EQ(l.state, RPLIDAR_RESETTING);
    rplidar_poll(&l, t += 800);
    CHECK(sent[n_sent - 1] == 0x25);                  /* after the reboot: STOP, SCAN */
    rplidar_poll(&l, t += 10);
    CHECK(sent[n_sent - 1] == 0x20);
    feed_all(&l, descriptor, 7, t, &got);
    got = 0;
    feed_all(&l, samples, ns, t, &got);
    CHECK_EQ(got, 20);
}

static void test_angle_track(void)
{
    /* a misaligned sample can pass the check bits: its angle gives it away */
    static const uint8_t descriptor[] = {0xA5, 0x5A, 0x05, 0x00, 0x00, 0x40, 0x81};
    uint8_t s[5];
    rplidar l;
    rplidar_sample out;
    int got = 0, i;
    uint16_t lost0;
    n_sent = 0;
    rplidar_init(&l, record_send, 0);
    rplidar_poll(&l, 20);
    feed_all(&l, descriptor, 7, 20, &got);
    for (i = 0; i < 10; i++) {                        /* 10 deg .. 22.6 deg */
        make_sample(s, (uint16_t)(640 + 86 * i), 4000, 0);
        feed_all(&l, s, 5, 21, &got);
    }
    CHECK_EQ(got, 10);
    lost0 = l.parser.lost;
    make_sample(s, 200 * 64, 1234, 0);                /* garbage that looks like a sample */
    CHECK_EQ(rplidar_feed(&l, s[0], 22, &out) + rplidar_feed(&l, s[1], 22, &out) +
             rplidar_feed(&l, s[2], 22, &out) + rplidar_feed(&l, s[3], 22, &out) +
             rplidar_feed(&l, s[4], 22, &out), 0);
    CHECK_EQ(l.parser.lost, lost0 + 5);               /* dropped and counted */
    make_sample(s, (uint16_t)(640 + 86 * 10), 4000, 0);
    got = 0;
    feed_all(&l, s, 5, 23, &got);
    CHECK_EQ(got, 1);                                 /* the track goes on */
    /* scattered jumps are all dropped */
    {
        static const uint16_t jumps[] = {23000, 5000, 15000, 8000};
        for (i = 0; i < 4; i++) {
            make_sample(s, jumps[i], 4000, 0);
            feed_all(&l, s, 5, 24, &got);
        }
        CHECK_EQ(got, 1);
    }
    /* a run of three that follow each other: the A1 really is there now (third taken) */
    got = 0;
    for (i = 0; i < 3; i++) {
        make_sample(s, (uint16_t)(22900 + 56 * i), 4000, 0);
        feed_all(&l, s, 5, 25, &got);
    }
    CHECK_EQ(got, 1);
    make_sample(s, 40, 4000, 1);                      /* 359.x -> 0.6 deg follows */
    feed_all(&l, s, 5, 26, &got);
    CHECK_EQ(got, 2);
}

void test_rplidar(void)
{
    test_clean_stream();
    test_garbage_then_samples();
    test_lost_bytes_resync();
    test_driver();
    test_angle_track();
}
