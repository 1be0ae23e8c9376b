/* test_app.c — the whole robot on the fake HAL: boot messages, commands and their
 * replies, the drive watchdog, garbage on the command line, the LIDAR data path with a
 * 64-byte TX ring drained at 115200 baud, lost LIDAR bytes and a stalled LIDAR. */
#include <stdlib.h>
#include <string.h>

#include "app.h"
#include "check.h"
#include "fake_hal.h"
#include "wire.h"

/* ---- the gateway side ------------------------------------------------------ */

typedef struct {
    uint8_t type;
    uint8_t len;
    uint8_t payload[255];
    uint32_t at_ms;
} rx_msg;

#define MAX_MSGS 6000
static rx_msg msgs[MAX_MSGS];
static int n_msgs;
static wire_decoder up;             /* decodes the robot's uplink */
static uint8_t up_buf[300];
static uint32_t up_pos;             /* fake.link bytes decoded so far */
static uint32_t now_ms;

static void collect(void)
{
    wire_frame f;
    while (up_pos < fake.link_n) {
        wire_decoder_put(&up, fake.link[up_pos++]);
        while (wire_decoder_next(&up, &f)) {
            rx_msg *m = &msgs[n_msgs < MAX_MSGS ? n_msgs++ : MAX_MSGS - 1];
            m->type = f.type;
            m->len = f.len;
            memcpy(m->payload, f.payload, f.len);
            m->at_ms = now_ms;
        }
    }
}

static int count(uint8_t type)
{
    int i, n = 0;
    for (i = 0; i < n_msgs; i++)
        n += msgs[i].type == type;
    return n;
}

static const rx_msg *last(uint8_t type)
{
    int i;
    for (i = n_msgs - 1; i >= 0; i--)
        if (msgs[i].type == type)
            return &msgs[i];
    return 0;
}

static int count_error(uint8_t code)
{
    int i, n = 0;
    for (i = 0; i < n_msgs; i++)
        n += msgs[i].type == MSG_ERROR && msgs[i].payload[0] == code;
    return n;
}

static uint8_t gw_seq;
static uint8_t frame_buf[64];
static int frame_n;
static void frame_put(uint8_t b) { frame_buf[frame_n++] = b; }

static void send_cmd(uint8_t type, const uint8_t *payload, uint8_t len)
{
    wire_encoder e;
    wire_encoder_init(&e, frame_put);
    e.seq = gw_seq++;
    frame_n = 0;
    wire_begin(&e, type, len);
    wire_bytes(&e, payload, len);
    wire_end(&e);
    fake_gateway_bytes(frame_buf, (uint32_t)frame_n);
}

static void send_drive(int16_t speed, int16_t turn)
{
    uint8_t p[5] = {(uint8_t)speed, (uint8_t)((uint16_t)speed >> 8), (uint8_t)turn,
                    (uint8_t)((uint16_t)turn >> 8), 2};
    send_cmd(MSG_DRIVE, p, 5);
}

/* ---- the UART TX ring, drained at 11.52 bytes/ms ---------------------------- */
static uint32_t tx_level_x100, tx_seen;
static void uart_model(void)
{
    uint32_t level;
    tx_level_x100 += (fake.link_n - tx_seen) * 100;
    tx_seen = fake.link_n;
    tx_level_x100 = tx_level_x100 > 1152 ? tx_level_x100 - 1152 : 0;   /* one ms of 115200 */
    level = (tx_level_x100 + 99) / 100;
    CHECK(level <= 63);                               /* the robot never overfills it */
    fake.link_room = (uint8_t)(level >= 63 ? 0 : 63 - level);
}

static void run_until(uint32_t end_ms)
{
    while (now_ms < end_ms) {
        now_ms++;
        uart_model();
        app_poll(now_ms, now_ms * 1000u);
        CHECK_EQ(fake.link_overflows, 0);
        collect();
    }
}

static void boot(void)
{
    fake_reset();
    n_msgs = 0;
    up_pos = 0;
    now_ms = 0;
    gw_seq = 0;
    tx_level_x100 = tx_seen = 0;
    wire_decoder_init(&up, up_buf, sizeof up_buf);
    app_init(0, 0, 0x01);
    app_poll(0, 0);
    collect();
}

static void test_boot_and_heartbeat(void)
{
    boot();
    CHECK(n_msgs >= 2);
    CHECK_EQ(msgs[0].type, MSG_CONFIG_APPLIED);       /* the config in force ... */
    CHECK_EQ(msgs[0].payload[0], 0);
    CHECK_EQ(wire_get_i16(msgs[0].payload + 1), -2000);
    CHECK_EQ(msgs[0].payload[15], 0);
    CHECK_EQ(msgs[1].type, MSG_ERROR);                /* ... and why we booted */
    CHECK_EQ(msgs[1].payload[0], ERR_RESET);
    CHECK_EQ(wire_get_u16(msgs[1].payload + 1), 0x01);
    CHECK_EQ(fake.lidar_motor, 1);
    CHECK(fake.lidar_tx_n >= 2 && fake.lidar_tx[0] == 0xA5 && fake.lidar_tx[1] == 0x25);
    run_until(1010);                                 /* what is due at 1000 has gone out */
    CHECK(fake.lidar_tx_n >= 4 && fake.lidar_tx[3] == 0x20);   /* SCAN after STOP */
    CHECK_EQ(count(MSG_HEARTBEAT), 5);
    CHECK_EQ(count(MSG_TELEMETRY), 2);
    CHECK_EQ(count(MSG_ODOMETRY), 10);
    {
        const rx_msg *hb = last(MSG_HEARTBEAT);
        CHECK_EQ(wire_get_u32(hb->payload), 1000);
        CHECK_EQ(hb->payload[4], STATE_LINK_LOST | STATE_SWEEPING);   /* no gateway yet */
    }
    {
        const rx_msg *t = last(MSG_TELEMETRY);
        CHECK_EQ(wire_get_u16(t->payload + 4), 7400);  /* battery */
        CHECK_EQ(t->len, LEN_TELEMETRY);
    }
}

static void test_drive_watchdog(void)
{
    int i;
    boot();
    run_until(100);
    send_drive(500, 0);
    run_until(101);
    CHECK_EQ(fake.motor_left, 255);
    CHECK_EQ(fake.motor_right, 255);
    /* heartbeats keep the link, never the motors */
    for (i = 0; i < 6; i++) {
        uint8_t hb[5] = {0, 0, 0, 0, 0};
        run_until(now_ms + 100);
        send_cmd(MSG_HEARTBEAT, hb, 5);
        if (now_ms < 600)
            CHECK_EQ(fake.motor_left, 255);
    }
    run_until(601);                                  /* the DRIVE arrived at 101 */
    CHECK_EQ(fake.motor_left, 0);
    CHECK_EQ(fake.motor_right, 0);
    CHECK_EQ(count_error(ERR_DRIVE_TIMEOUT), 1);
    CHECK_EQ(last(MSG_ERROR)->at_ms, 601);
    run_until(850);
    {
        const rx_msg *hb = last(MSG_HEARTBEAT);
        CHECK_EQ(hb->payload[4] & (STATE_LINK_LOST | STATE_MOTORS_ENABLED), 0);
    }
    run_until(2000);
    CHECK_EQ(count_error(ERR_DRIVE_TIMEOUT), 1);       /* once */
    CHECK(last(MSG_HEARTBEAT)->payload[4] & STATE_LINK_LOST);   /* 1 s without a frame */

    /* e-stop latches: DRIVE ignored until released */
    {
        uint8_t on = 1, off = 0;
        send_drive(200, 0);
        run_until(now_ms + 10);
        CHECK_EQ(fake.motor_left, 102);
        send_cmd(MSG_ESTOP, &on, 1);
        run_until(now_ms + 10);
        CHECK_EQ(fake.motor_left, 0);
        send_drive(200, 0);
        run_until(now_ms + 250);
        CHECK_EQ(fake.motor_left, 0);
        CHECK(last(MSG_HEARTBEAT)->payload[4] & STATE_ESTOP);
        send_cmd(MSG_ESTOP, &off, 1);
        send_drive(-200, 400);
        run_until(now_ms + 10);
        CHECK_EQ(fake.motor_left, -128);               /* -250 mm/s: -127.5 */
        CHECK_EQ(fake.motor_right, -77);               /* -150 mm/s */
    }
}

static void test_config_and_requests(void)
{
    uint8_t p[15] = {7};
    const rx_msg *m;
    int before;
    boot();
    run_until(50);
    /* beta 3000..-3000, alpha 1250..-100, step 50, settle 5000, order 9, planar 4 */
    {
        int16_t v[4] = {3000, -3000, 1250, -100};
        int i;
        for (i = 0; i < 4; i++) {
            p[1 + 2 * i] = (uint8_t)v[i];
            p[2 + 2 * i] = (uint8_t)((uint16_t)v[i] >> 8);
        }
        p[9] = 50; p[10] = 0;
        p[11] = 0x88; p[12] = 0x13;
        p[13] = 9; p[14] = 4;
    }
    before = count(MSG_CONFIG_APPLIED);
    send_cmd(MSG_CONFIG_SET, p, 15);
    run_until(60);
    CHECK_EQ(count(MSG_CONFIG_APPLIED), before + 1);
    m = last(MSG_CONFIG_APPLIED);
    CHECK_EQ(m->payload[0], 7);                          /* echoes config_id */
    CHECK_EQ(wire_get_i16(m->payload + 1), -2500);
    CHECK_EQ(wire_get_i16(m->payload + 3), 2500);
    CHECK_EQ(wire_get_i16(m->payload + 5), 0);
    CHECK_EQ(wire_get_i16(m->payload + 7), 1300);
    CHECK_EQ(wire_get_u16(m->payload + 9), 100);
    CHECK_EQ(wire_get_u16(m->payload + 11), 1000);
    CHECK_EQ(m->payload[13], 0);
    CHECK_EQ(m->payload[14], 4);
    CHECK_EQ(m->payload[15], 0x7F);                      /* all but planar_every clamped */
    CHECK_EQ(fake.servo_us, 1000);                       /* the sweep restarted at alpha 0 */

    /* REQUEST: config and telemetry now; an unknown one is an error */
    {
        uint8_t what = MSG_CONFIG_APPLIED;
        int t_before = count(MSG_TELEMETRY);
        send_cmd(MSG_REQUEST, &what, 1);
        what = MSG_TELEMETRY;
        send_cmd(MSG_REQUEST, &what, 1);
        what = 0x55;
        send_cmd(MSG_REQUEST, &what, 1);
        run_until(70);
        CHECK_EQ(count(MSG_CONFIG_APPLIED), before + 2);
        CHECK_EQ(last(MSG_CONFIG_APPLIED)->payload[0], 7);
        CHECK_EQ(count(MSG_TELEMETRY), t_before + 1);
        CHECK_EQ(wire_get_u16(last(MSG_TELEMETRY)->payload + 14), 4);   /* rx_ok */
        CHECK(count_error(ERR_UNKNOWN_TYPE) == 1);
    }
}

static void test_malformed_commands(void)
{
    unsigned seed = 99;
    int i, bad_frame_errors;
    boot();
    run_until(10);
    /* wrong lengths and types */
    {
        uint8_t p[8] = {0x10, 0, 0, 0, 0, 0, 0, 0};
        send_cmd(MSG_DRIVE, p, 4);
        send_cmd(MSG_ESTOP, p, 2);
        send_cmd(0x7F, p, 3);
        send_cmd(MSG_TELEMETRY, p, 8);          /* a robot->gateway type, wrong length */
        run_until(20);
        /* both bad lengths came in one pass: one pending error per code, the latest */
        CHECK_EQ(count_error(ERR_BAD_LENGTH), 1);
        CHECK_EQ(wire_get_u16(last(MSG_ERROR)->payload + 1) == MSG_ESTOP ||
                 count_error(ERR_UNKNOWN_TYPE) == 1, 1);
        CHECK_EQ(count_error(ERR_UNKNOWN_TYPE), 1);
        CHECK_EQ(fake.motor_left, 0);
    }
    /* a bad CRC and a truncated frame, then a good DRIVE still works */
    {
        uint8_t p[5] = {100, 0, 0, 0, 0};
        send_cmd(MSG_DRIVE, p, 5);
        frame_buf[7] ^= 0x40;                        /* corrupt the one just queued */
        fake.gw_rx[fake.gw_rx_n - frame_n + 7] ^= 0x40;
        fake_gateway_bytes(frame_buf, 7);            /* truncated copy */
        run_until(30);
        CHECK_EQ(fake.motor_left, 0);
        send_drive(100, 0);
        run_until(40);
        CHECK_EQ(fake.motor_left, 51);
    }
    run_until(600);
    /* garbage: 20 000 random bytes over ~2 s never move the robot or stop it talking */
    for (i = 0; i < 200; i++) {
        uint8_t junk[100];
        int k;
        for (k = 0; k < 100; k++) {
            seed = seed * 1103515245u + 12345u;
            junk[k] = (uint8_t)(seed >> 16);
            if ((seed >> 8) % 13 == 0) junk[k] = 0x4D;
            if ((seed >> 9) % 17 == 0) junk[k] = 0x53;
            if ((seed >> 10) % 19 == 0) junk[k] = 0x10;
        }
        fake_gateway_bytes(junk, 100);
        run_until(now_ms + 10);
        CHECK_EQ(fake.motor_left, 0);
        CHECK_EQ(fake.motor_right, 0);
    }
    bad_frame_errors = count_error(ERR_BAD_FRAME);
    CHECK(bad_frame_errors >= 5);
    CHECK(bad_frame_errors <= 12);                  /* at most one per heartbeat period */
    {
        uint8_t what = MSG_TELEMETRY;
        int before = count(MSG_TELEMETRY);
        uint8_t pad[40];
        memset(pad, 0, sizeof pad);
        fake_gateway_bytes(pad, sizeof pad);        /* flush whatever false frame is open */
        send_cmd(MSG_REQUEST, &what, 1);
        run_until(now_ms + 20);
        CHECK_EQ(count(MSG_TELEMETRY), before + 1);
        CHECK(wire_get_u16(last(MSG_TELEMETRY)->payload + 16) > 1000);   /* rx_bad */
    }
    CHECK(count(MSG_HEARTBEAT) >= 12);
}

/* ---- LIDAR through the app ------------------------------------------------------- */

static uint32_t a1_i;
static void a1_bytes_for_ms(int drop_every, int drop_n)
{
    /* 2 samples per ms (267 per 133 ms rotation), 5 bytes each; optionally lose bytes */
    static uint32_t byte_count;
    int k;
    for (k = 0; k < 2; k++) {
        uint16_t angle = (uint16_t)((a1_i * 23040u / 267u) % 23040u);
        uint16_t a = (uint16_t)((angle << 1) | 1u);
        uint16_t q2 = (uint16_t)(4 * 1500);
        uint8_t s[5];
        int j;
        s[0] = (uint8_t)((15u << 2) | ((a1_i % 267u) == 0 ? 1u : 2u));
        s[1] = (uint8_t)a;
        s[2] = (uint8_t)(a >> 8);
        s[3] = (uint8_t)q2;
        s[4] = (uint8_t)(q2 >> 8);
        for (j = 0; j < 5; j++, byte_count++) {
            if (drop_every && (byte_count % (uint32_t)drop_every) < (uint32_t)drop_n)
                continue;
            fake_lidar_bytes(&s[j], 1);
        }
        a1_i++;
    }
}

static void run_lidar(uint32_t end_ms, int drop_every, int drop_n)
{
    while (now_ms < end_ms) {
        a1_bytes_for_ms(drop_every, drop_n);
        now_ms++;
        uart_model();
        app_poll(now_ms, now_ms * 1000u);
        collect();
    }
}

static void start_lidar(void)
{
    static const uint8_t descriptor[] = {0xA5, 0x5A, 0x05, 0x00, 0x00, 0x40, 0x81};
    boot();
    run_until(15);                                   /* STOP, then SCAN */
    CHECK_EQ(the_app.lidar.state, RPLIDAR_WAIT_DESCRIPTOR);
    fake_lidar_bytes(descriptor, sizeof descriptor);
    run_until(16);
    CHECK_EQ(the_app.lidar.state, RPLIDAR_SCANNING);
    a1_i = 0;
}

static void test_lidar_path(void)
{
    int slices, planars, i;
    start_lidar();
    run_lidar(16 + 4040, 0, 0);                      /* 4 s: 30 rotations */
    slices = count(MSG_SCAN_SLICE);
    planars = count(MSG_PLANAR_SCAN);
    CHECK(slices >= 28 && slices <= 31);
    CHECK(planars >= 3 * 27);
    CHECK_EQ(up.bad_frames, 0);                      /* the uplink is clean */
    CHECK_EQ(up.lost_frames, 0);                     /* and nothing was dropped */
    CHECK_EQ(the_app.scan.dropped_samples, 0);       /* the 64-byte ring kept up */
    for (i = 0; i < n_msgs; i++) {
        if (msgs[i].type == MSG_SCAN_SLICE) {
            CHECK(msgs[i].len >= 10 && (msgs[i].len - 10) % 3 == 0);
            CHECK((msgs[i].len - 10) / 3 >= 29 && (msgs[i].len - 10) / 3 <= 30);  /* 40 deg / 1.35 */
            CHECK_EQ(wire_get_u16(msgs[i].payload + 10) & 0x3FFF, 1500);
        }
    }
    CHECK_EQ(count(MSG_TELEMETRY), 8);               /* periodic messages kept their pace */
    for (i = 0; i < n_msgs; i++)                     /* each within 30 ms of its time */
        if (msgs[i].type == MSG_TELEMETRY)
            CHECK(msgs[i].at_ms - wire_get_u32(msgs[i].payload) <= 1 &&
                  wire_get_u32(msgs[i].payload) % 500 < 30);
    CHECK(count(MSG_HEARTBEAT) >= 19);
    CHECK_EQ(wire_get_u16(last(MSG_TELEMETRY)->payload + 10), 0);   /* no bytes lost */
}

static void test_lidar_byte_loss(void)
{
    int slices;
    start_lidar();
    /* 3 bytes lost in every 600 (a command byte every ~50 ms on SoftwareSerial) */
    run_lidar(16 + 4000, 600, 3);
    slices = count(MSG_SCAN_SLICE);
    CHECK(slices >= 28);                              /* a slice every rotation */
    {
        /* slices hold only window samples, and the sweep skips no position */
        static const int order[] = {0, 16, 8, 4, 20, 12, 2, 18, 10, 6, 14, 1, 17, 9, 5, 13, 3,
                                    19, 11, 7, 15};
        int i, k = 0, prev_rot = -1;
        for (i = 0; i < n_msgs; i++) {
            const rx_msg *m = &msgs[i];
            int j, n = (m->len - 10) / 3;
            int16_t start;
            if (m->type != MSG_SCAN_SLICE)
                continue;
            start = wire_get_i16(m->payload + 8);
            CHECK(start >= -1280 && start <= 1280);
            CHECK(n <= 30);
            for (j = 0; j < n; j++) {
                const uint8_t *p = m->payload + 10 + 3 * j;
                uint32_t w = p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16);
                CHECK_EQ(w & 0x3FFF, 1500);
                CHECK(start + (int)(w >> 14) * 8 <= 1284);
            }
            CHECK_EQ(m->payload[2], order[k % 21]);
            if (prev_rot >= 0)
                CHECK_EQ(wire_get_u16(m->payload), prev_rot + 1);
            prev_rot = wire_get_u16(m->payload);
            k++;
        }
    }
    CHECK(the_app.lidar.parser.lost > 0);
    CHECK(wire_get_u16(last(MSG_TELEMETRY)->payload + 10) > 0);     /* counted */
    CHECK_EQ(count_error(ERR_LIDAR_TIMEOUT), 0);                    /* not fatal */
    CHECK_EQ(the_app.lidar.state, RPLIDAR_SCANNING);
}

static void test_lidar_stall(void)
{
    uint32_t tx_before;
    start_lidar();
    run_lidar(500, 0, 0);
    tx_before = fake.lidar_tx_n;
    run_until(1400);                                 /* the A1 goes quiet */
    CHECK_EQ(count_error(ERR_LIDAR_TIMEOUT), 0);
    run_until(1600);
    CHECK_EQ(count_error(ERR_LIDAR_TIMEOUT), 1);
    CHECK(fake.lidar_tx_n >= tx_before + 4);         /* STOP + SCAN again */
    CHECK_EQ(fake.lidar_tx[fake.lidar_tx_n - 1], 0x20);
    run_until(6000);                                 /* still quiet: RESET, retries, */
    CHECK_EQ(count_error(ERR_LIDAR_TIMEOUT), 1);     /* reported once per outage */
    CHECK(the_app.lidar.restarts >= 3);
    CHECK(wire_get_u16(last(MSG_TELEMETRY)->payload + 12) >= 3);    /* lidar_resyncs */
}

void test_app(void)
{
    test_boot_and_heartbeat();
    test_drive_watchdog();
    test_config_and_requests();
    test_malformed_commands();
    test_lidar_path();
    test_lidar_byte_loss();
    test_lidar_stall();
}
