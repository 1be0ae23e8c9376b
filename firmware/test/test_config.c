/* test_config.c — CONFIG_SET clamping and the command parser with malformed input. */
#include <string.h>

#include "check.h"
#include "commands.h"
#include "config.h"
#include "wire.h"

static scan_config make(int bmin, int bmax, int amin, int amax, int step, int settle, int order, int planar)
{
    scan_config c;
    c.beta_min_cdeg = (int16_t)bmin;
    c.beta_max_cdeg = (int16_t)bmax;
    c.alpha_min_cdeg = (int16_t)amin;
    c.alpha_max_cdeg = (int16_t)amax;
    c.alpha_step_cdeg = (uint16_t)step;
    c.settle_ms = (uint16_t)settle;
    c.order = (uint8_t)order;
    c.planar_every = (uint8_t)planar;
    return c;
}

static void test_clamp_cases(void)
{
    scan_config req, out;
    uint8_t clamped;

    config_defaults(&req);
    CHECK_EQ(config_clamp(&req, &out), 0);
    CHECK(memcmp(&req, &out, sizeof req) == 0);

    /* beta beyond the mirror, given the wrong way round: clamped, then swapped */
    req = make(3000, -3000, 0, 2000, 100, 20, 2, 1);
    clamped = config_clamp(&req, &out);
    CHECK_EQ(out.beta_min_cdeg, -2500);
    CHECK_EQ(out.beta_max_cdeg, 2500);
    CHECK_EQ(clamped, CLAMPED_BETA_MIN | CLAMPED_BETA_MAX);

    /* only swapped: both fields differ from the request */
    req = make(1000, -500, 0, 2000, 100, 20, 2, 1);
    clamped = config_clamp(&req, &out);
    CHECK_EQ(out.beta_min_cdeg, -500);
    CHECK_EQ(out.beta_max_cdeg, 1000);
    CHECK_EQ(clamped, CLAMPED_BETA_MIN | CLAMPED_BETA_MAX);

    /* alpha: limits, then whole degrees (halves up), then swapped */
    req = make(-2000, 2000, -500, 3100, 100, 20, 2, 1);
    clamped = config_clamp(&req, &out);
    CHECK_EQ(out.alpha_min_cdeg, 0);
    CHECK_EQ(out.alpha_max_cdeg, 3000);
    CHECK_EQ(clamped, CLAMPED_ALPHA_MIN | CLAMPED_ALPHA_MAX);
    req = make(-2000, 2000, 1249, 1250, 100, 20, 2, 1);
    clamped = config_clamp(&req, &out);
    CHECK_EQ(out.alpha_min_cdeg, 1200);
    CHECK_EQ(out.alpha_max_cdeg, 1300);
    CHECK_EQ(clamped, CLAMPED_ALPHA_MIN | CLAMPED_ALPHA_MAX);
    req = make(-2000, 2000, 2000, 500, 100, 20, 2, 1);
    clamped = config_clamp(&req, &out);
    CHECK_EQ(out.alpha_min_cdeg, 500);
    CHECK_EQ(out.alpha_max_cdeg, 2000);
    CHECK_EQ(clamped, CLAMPED_ALPHA_MIN | CLAMPED_ALPHA_MAX);
    req = make(-2000, 2000, 2999, 2999, 100, 20, 2, 1);
    config_clamp(&req, &out);
    CHECK_EQ(out.alpha_max_cdeg, 3000);              /* rounding stays within the limit */

    /* step: whole degrees, at least one */
    req = make(-2000, 2000, 0, 2000, 0, 20, 2, 1);
    CHECK_EQ(config_clamp(&req, &out), CLAMPED_ALPHA_STEP);
    CHECK_EQ(out.alpha_step_cdeg, 100);
    req.alpha_step_cdeg = 149;
    config_clamp(&req, &out);
    CHECK_EQ(out.alpha_step_cdeg, 100);
    req.alpha_step_cdeg = 150;
    config_clamp(&req, &out);
    CHECK_EQ(out.alpha_step_cdeg, 200);
    req.alpha_step_cdeg = 65535;
    config_clamp(&req, &out);
    CHECK_EQ(out.alpha_step_cdeg, 65500);
    req.alpha_step_cdeg = 300;
    CHECK_EQ(config_clamp(&req, &out), 0);

    /* settle, order, planar_every */
    req = make(-2000, 2000, 0, 2000, 100, 1001, 3, 255);
    clamped = config_clamp(&req, &out);
    CHECK_EQ(out.settle_ms, 1000);
    CHECK_EQ(out.order, 0);
    CHECK_EQ(out.planar_every, 255);
    CHECK_EQ(clamped, CLAMPED_SETTLE | CLAMPED_ORDER);
    req = make(-2000, 2000, 0, 2000, 100, 1000, 1, 0);
    CHECK_EQ(config_clamp(&req, &out), 0);
}

static unsigned rng = 2024;
static unsigned next_rand(void)
{
    rng = rng * 1103515245u + 12345u;
    return rng >> 8;
}

static void test_clamp_random(void)
{
    int i;
    for (i = 0; i < 20000; i++) {
        uint8_t raw[LEN_CONFIG_BLOCK], again[LEN_CONFIG_BLOCK];
        scan_config req, out, twice;
        uint8_t clamped;
        int k;
        for (k = 0; k < LEN_CONFIG_BLOCK; k++)
            raw[k] = (uint8_t)next_rand();
        config_unpack(raw, &req);
        config_pack(&req, again);
        CHECK(memcmp(raw, again, sizeof raw) == 0);     /* layout round trip */
        clamped = config_clamp(&req, &out);
        CHECK(out.beta_min_cdeg >= -2500 && out.beta_max_cdeg <= 2500);
        CHECK(out.beta_min_cdeg <= out.beta_max_cdeg);
        CHECK(out.alpha_min_cdeg >= 0 && out.alpha_max_cdeg <= 3000);
        CHECK(out.alpha_min_cdeg <= out.alpha_max_cdeg);
        CHECK(out.alpha_min_cdeg % 100 == 0 && out.alpha_max_cdeg % 100 == 0);
        CHECK(out.alpha_step_cdeg >= 100 && out.alpha_step_cdeg % 100 == 0);
        CHECK(out.settle_ms <= 1000);
        CHECK(out.order <= 2);
        CHECK_EQ(!!(clamped & CLAMPED_BETA_MIN), out.beta_min_cdeg != req.beta_min_cdeg);
        CHECK_EQ(!!(clamped & CLAMPED_ALPHA_STEP), out.alpha_step_cdeg != req.alpha_step_cdeg);
        CHECK_EQ(!!(clamped & CLAMPED_ORDER), out.order != req.order);
        CHECK_EQ(clamped & CLAMPED_PLANAR_EVERY, 0);
        CHECK_EQ(config_clamp(&out, &twice), 0);          /* applied values are stable */
    }
}

static void parse(uint8_t type, const uint8_t *payload, uint8_t len, command *c)
{
    wire_frame f;
    f.type = type;
    f.seq = 0;
    f.len = len;
    f.secure = 0;
    f.payload = payload;
    command_parse(&f, c);
}

static void test_commands(void)
{
    static const uint8_t types[] = {MSG_HEARTBEAT, MSG_ERROR, MSG_CONFIG_SET, MSG_DRIVE,
                                    MSG_ESTOP, MSG_REQUEST};
    static const uint8_t lengths[] = {LEN_HEARTBEAT, LEN_ERROR, LEN_CONFIG_SET, LEN_DRIVE,
                                      LEN_ESTOP, LEN_REQUEST};
    uint8_t payload[255];
    command c;
    int i, len;

    memset(payload, 0xA5, sizeof payload);
    for (i = 0; i < (int)sizeof types; i++) {
        for (len = 0; len <= 255; len++) {
            parse(types[i], payload, (uint8_t)len, &c);
            if (len == lengths[i]) {
                CHECK(c.kind != CMD_REJECTED);
            } else {
                CHECK_EQ(c.kind, CMD_REJECTED);
                CHECK_EQ(c.error_code, ERR_BAD_LENGTH);
                CHECK_EQ(c.error_detail, types[i]);
            }
        }
    }
    /* unknown types, and well-formed robot->gateway messages, are not commands */
    parse(0x7F, payload, 3, &c);
    CHECK_EQ(c.kind, CMD_REJECTED);
    CHECK_EQ(c.error_code, ERR_UNKNOWN_TYPE);
    CHECK_EQ(c.error_detail, 0x7F);
    parse(MSG_TELEMETRY, payload, LEN_TELEMETRY, &c);
    CHECK_EQ(c.kind, CMD_REJECTED);
    CHECK_EQ(c.error_code, ERR_UNKNOWN_TYPE);
    parse(MSG_SCAN_SLICE, payload, 11, &c);                 /* 10 + 3n does not fit */
    CHECK_EQ(c.error_code, ERR_BAD_LENGTH);

    /* field decoding */
    {
        const uint8_t drive[5] = {0xA2, 0xFE, 0xB0, 0x04, 0x02};
        parse(MSG_DRIVE, drive, 5, &c);
        CHECK_EQ(c.kind, CMD_DRIVE);
        CHECK_EQ(c.u.drive.speed_mm_s, -350);
        CHECK_EQ(c.u.drive.turn_mrad_s, 1200);
        CHECK_EQ(c.u.drive.mode, 2);
    }
    {
        const uint8_t estop[1] = {7};
        parse(MSG_ESTOP, estop, 1, &c);
        CHECK_EQ(c.kind, CMD_ESTOP);
        CHECK(c.u.estop_engage != 0);                      /* anything but 0 engages */
    }
    /* random payloads of every length for every type: never a crash, always a verdict */
    for (i = 0; i < 50000; i++) {
        uint8_t type = (uint8_t)next_rand();
        uint8_t n = (uint8_t)(next_rand() % 40);
        int k;
        for (k = 0; k < n; k++)
            payload[k] = (uint8_t)next_rand();
        parse(type, payload, n, &c);
        CHECK(c.kind <= CMD_SECURE);
        if (c.kind == CMD_REJECTED)
            CHECK(c.error_code == ERR_BAD_LENGTH || c.error_code == ERR_UNKNOWN_TYPE);
    }
}

void test_config_commands(void)
{
    test_clamp_cases();
    test_clamp_random();
    test_commands();
}
