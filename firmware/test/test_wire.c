/* test_wire.c — CRC, streaming encoder, downlink decoder, and the shared vectors. */
#include <stdlib.h>
#include <string.h>

#include "check.h"
#include "commands.h"
#include "config.h"
#include "messages.h"
#include "scan.h"
#include "wire.h"

/* ---- capture sink for the encoder -------------------------------------- */
static unsigned char cap[2048];
static int cap_n;
static void cap_put(uint8_t b)
{
    if (cap_n < (int)sizeof cap)
        cap[cap_n++] = b;
}

int hex_decode(const char *hex, unsigned char *out, int cap_bytes)
{
    int n = 0;
    if (strcmp(hex, "-") == 0)
        return 0;
    while (hex[0] && hex[1]) {
        char pair[3] = {hex[0], hex[1], 0};
        char *end;
        long v = strtol(pair, &end, 16);
        if (*end || n >= cap_bytes)
            return -1;
        out[n++] = (unsigned char)v;
        hex += 2;
    }
    return hex[0] ? -1 : n;
}

static void test_crc(void)
{
    CHECK_EQ(wire_crc((const uint8_t *)"123456789", 9), 0x6F91);
    CHECK_EQ(wire_crc((const uint8_t *)"", 0), 0xFFFF);
}

static void test_encoder_streams(void)
{
    wire_encoder e;
    const uint8_t payload[5] = {0x78, 0x56, 0x34, 0x12, 0x0a};
    unsigned char want[13];
    cap_n = 0;
    wire_encoder_init(&e, cap_put);
    wire_begin(&e, MSG_HEARTBEAT, 5);
    CHECK_EQ(cap_n, 6);                /* header out before any payload: no buffering */
    wire_bytes(&e, payload, 5);
    CHECK_EQ(cap_n, 11);
    wire_end(&e);
    CHECK_EQ(hex_decode("4d5310010005785634120a5f19", want, sizeof want), 13);
    CHECK_EQ(cap_n, 13);
    CHECK(memcmp(cap, want, 13) == 0);
    CHECK_EQ(e.seq, 1);                /* seq +1 per frame */
    e.seq = 255;
    wire_begin(&e, MSG_ESTOP, 1);
    wire_u8(&e, 0);
    wire_end(&e);
    CHECK_EQ(e.seq, 0);                /* mod 256 */
}

static uint8_t big_buf[300];

static void test_decoder_basics(void)
{
    wire_decoder d;
    wire_frame f;
    unsigned char frame[40];
    uint8_t small[WIRE_RX_ROBOT_BUFFER];
    int n = hex_decode("4d5310410805a2feb00402bc74", frame, sizeof frame), i, got = 0;

    /* byte by byte, then again after garbage containing false magics */
    wire_decoder_init(&d, small, sizeof small);
    for (i = 0; i < n; i++) {
        wire_decoder_put(&d, frame[i]);
        while (wire_decoder_next(&d, &f)) {
            got++;
            CHECK_EQ(f.type, MSG_DRIVE);
            CHECK_EQ(f.len, 5);
            CHECK_EQ(wire_get_i16(f.payload), -350);
        }
    }
    CHECK_EQ(got, 1);
    {
        const uint8_t junk[] = {0x4D, 0x4D, 0x53, 0x10, 0x41, 0x00, 0x05, 0x00, 0x53, 0x4D};
        for (i = 0; i < (int)sizeof junk; i++) {
            wire_decoder_put(&d, junk[i]);
            while (wire_decoder_next(&d, &f))
                got++;
        }
        for (i = 0; i < n; i++) {
            wire_decoder_put(&d, frame[i]);
            while (wire_decoder_next(&d, &f))
                got++;
        }
    }
    CHECK_EQ(got, 2);
    CHECK(d.bad_frames >= 1);          /* the false header 4D 53 10 41 00 05 ... failed */

    /* a frame longer than the robot's buffer is counted bad, then the stream recovers */
    wire_decoder_init(&d, small, sizeof small);
    {
        const uint8_t long_header[] = {0x4D, 0x53, 0x10, 0x10, 0x00, 0xF0};
        for (i = 0; i < 6; i++) {
            wire_decoder_put(&d, long_header[i]);
            while (wire_decoder_next(&d, &f))
                got++;
        }
        CHECK_EQ(d.bad_frames, 1);
        for (i = 0; i < n; i++) {
            wire_decoder_put(&d, frame[i]);
            while (wire_decoder_next(&d, &f))
                got++;
        }
        CHECK_EQ(got, 3);
        CHECK_EQ(d.frames, 1);
    }
    (void)big_buf;
}

static void test_decoder_random(void)
{
    /* random bytes with frames mixed in: never a crash, never a frame that is not one */
    wire_decoder d;
    wire_frame f;
    uint8_t buf[WIRE_RX_ROBOT_BUFFER];
    unsigned char frame[40];
    int n = hex_decode("4d531042090101463f", frame, sizeof frame);
    unsigned seed = 12345;
    long i, good = 0, inserted = 0;
    wire_decoder_init(&d, buf, sizeof buf);
    for (i = 0; i < 200000; i++) {
        uint8_t b;
        seed = seed * 1103515245u + 12345u;
        if ((seed >> 16) % 500 == 0) {
            int k;
            for (k = 0; k < n; k++) {
                wire_decoder_put(&d, frame[k]);
                while (wire_decoder_next(&d, &f))
                    good += (f.type == MSG_ESTOP && f.len == 1 && f.payload[0] == 1);
            }
            inserted++;
            continue;
        }
        b = (uint8_t)(seed >> 24);
        if ((seed >> 8) % 7 == 0)
            b = 0x4D;                  /* plenty of false starts */
        if ((seed >> 8) % 11 == 0)
            b = 0x53;
        wire_decoder_put(&d, b);
        while (wire_decoder_next(&d, &f)) {
            CHECK(f.len <= WIRE_RX_ROBOT_BUFFER - WIRE_OVERHEAD);
            good += (f.type == MSG_ESTOP && f.len == 1 && f.payload[0] == 1);
        }
        CHECK(d.n < sizeof buf);
    }
    CHECK(inserted > 100);
    /* garbage right before a frame can hide it only inside a false frame's span */
    CHECK(good >= inserted * 9 / 10);
    CHECK(good <= inserted + 2);       /* a random 16-bit CRC match is (almost) impossible */
}

void test_wire(void)
{
    test_crc();
    test_encoder_streams();
    test_decoder_basics();
    test_decoder_random();
}

/* ---- shared vectors ------------------------------------------------------- */

#define MAX_TOKENS 48

static const char *field(char **tok, int ntok, const char *key)
{
    size_t k = strlen(key);
    int i;
    for (i = 0; i < ntok; i++)
        if (strncmp(tok[i], key, k) == 0 && tok[i][k] == '=')
            return tok[i] + k + 1;
    printf("FAIL vectors: field %s missing\n", key);
    t_failures++;
    return "0";
}

static long num(char **tok, int ntok, const char *key)
{
    return strtol(field(tok, ntok, key), 0, 10);
}

static void config_from_fields(char **tok, int ntok, scan_config *c)
{
    c->beta_min_cdeg = (int16_t)num(tok, ntok, "beta_min_cdeg");
    c->beta_max_cdeg = (int16_t)num(tok, ntok, "beta_max_cdeg");
    c->alpha_min_cdeg = (int16_t)num(tok, ntok, "alpha_min_cdeg");
    c->alpha_max_cdeg = (int16_t)num(tok, ntok, "alpha_max_cdeg");
    c->alpha_step_cdeg = (uint16_t)num(tok, ntok, "alpha_step_cdeg");
    c->settle_ms = (uint16_t)num(tok, ntok, "settle_ms");
    c->order = (uint8_t)num(tok, ntok, "order");
    c->planar_every = (uint8_t)num(tok, ntok, "planar_every");
}

/* Write the message the firmware's own way (typed writers / block streaming). */
static int typed_encode(wire_encoder *e, int type, char **tok, int ntok)
{
    switch (type) {
    case MSG_HEARTBEAT:
        msg_heartbeat(e, (uint32_t)strtoul(field(tok, ntok, "time_ms"), 0, 10),
                      (uint8_t)num(tok, ntok, "state"));
        return 1;
    case MSG_CONFIG_APPLIED: {
        scan_config c;
        config_from_fields(tok, ntok, &c);
        msg_config_applied(e, (uint8_t)num(tok, ntok, "config_id"), &c,
                           (uint8_t)num(tok, ntok, "clamped"));
        return 1;
    }
    case MSG_TELEMETRY: {
        telemetry_msg t;
        t.uptime_ms = (uint32_t)strtoul(field(tok, ntok, "uptime_ms"), 0, 10);
        t.battery_mv = (uint16_t)num(tok, ntok, "battery_mv");
        t.loop_us_max = (uint16_t)num(tok, ntok, "loop_us_max");
        t.rotations = (uint16_t)num(tok, ntok, "rotations");
        t.lidar_bytes_lost = (uint16_t)num(tok, ntok, "lidar_bytes_lost");
        t.lidar_resyncs = (uint16_t)num(tok, ntok, "lidar_resyncs");
        t.rx_ok = (uint16_t)num(tok, ntok, "rx_ok");
        t.rx_bad = (uint16_t)num(tok, ntok, "rx_bad");
        t.motor_left = (int16_t)num(tok, ntok, "motor_left");
        t.motor_right = (int16_t)num(tok, ntok, "motor_right");
        t.state = (uint8_t)num(tok, ntok, "state");
        msg_telemetry(e, &t);
        return 1;
    }
    case MSG_ODOMETRY:
        msg_odometry(e, (uint32_t)strtoul(field(tok, ntok, "time_ms"), 0, 10),
                     (int32_t)num(tok, ntok, "x_mm"), (int32_t)num(tok, ntok, "y_mm"),
                     (int16_t)num(tok, ntok, "heading_mrad"));
        return 1;
    case MSG_ERROR:
        msg_error(e, (uint8_t)num(tok, ntok, "code"), (uint16_t)num(tok, ntok, "detail"));
        return 1;
    case MSG_LINK_SECURITY: {
        uint16_t counts[5];
        counts[0] = (uint16_t)num(tok, ntok, "accepted");
        counts[1] = (uint16_t)num(tok, ntok, "bad_tag");
        counts[2] = (uint16_t)num(tok, ntok, "replayed");
        counts[3] = (uint16_t)num(tok, ntok, "too_old");
        counts[4] = (uint16_t)num(tok, ntok, "unsecured");
        msg_link_security(e, (uint8_t)num(tok, ntok, "keyed"),
                          (uint32_t)strtoul(field(tok, ntok, "epoch"), 0, 10), counts);
        return 1;
    }
    case MSG_SCAN_SLICE:
    case MSG_PLANAR_SCAN: {
        static scan_block b;
        uint8_t header[LEN_SLICE_HEADER], n;
        int ns;
        memset(&b, 0, sizeof b);
        b.type = (uint8_t)type;
        b.rotation = (uint16_t)num(tok, ntok, "rotation");
        b.index = (uint8_t)num(tok, ntok, type == MSG_SCAN_SLICE ? "step" : "chunk");
        b.flags = (uint8_t)num(tok, ntok, "flags");
        if (type == MSG_SCAN_SLICE) {
            b.alpha_cmd_cdeg = (int16_t)num(tok, ntok, "alpha_cmd_cdeg");
            b.alpha_meas_cdeg = (int16_t)num(tok, ntok, "alpha_meas_cdeg");
        }
        b.beta_start_q6 = (int16_t)num(tok, ntok, "beta_start_q6");
        ns = hex_decode(field(tok, ntok, "samples"), b.samples, sizeof b.samples);
        CHECK(ns >= 0 && ns % 3 == 0);
        b.n = (uint8_t)(ns / 3);
        n = scan_block_header(&b, header);
        wire_begin(e, b.type, scan_block_payload_len(&b));
        wire_bytes(e, header, n);
        wire_bytes(e, b.samples, (uint8_t)(3 * b.n));
        wire_end(e);
        return 1;
    }
    default:
        return 0;                      /* downlink types: checked by decoding */
    }
}

/* What the firmware makes of a downlink frame, against the vector's fields. */
static void check_command(const wire_frame *f, char **tok, int ntok)
{
    command c;
    command_parse(f, &c);
    switch (f->type) {
    case MSG_CONFIG_SET: {
        scan_config want;
        CHECK_EQ(c.kind, CMD_CONFIG_SET);
        config_from_fields(tok, ntok, &want);
        CHECK_EQ(c.u.config_set.id, num(tok, ntok, "config_id"));
        CHECK(memcmp(&c.u.config_set.config, &want, sizeof want) == 0);
        break;
    }
    case MSG_DRIVE:
        CHECK_EQ(c.kind, CMD_DRIVE);
        CHECK_EQ(c.u.drive.speed_mm_s, num(tok, ntok, "speed_mm_s"));
        CHECK_EQ(c.u.drive.turn_mrad_s, num(tok, ntok, "turn_mrad_s"));
        CHECK_EQ(c.u.drive.mode, num(tok, ntok, "mode"));
        break;
    case MSG_ESTOP:
        CHECK_EQ(c.kind, CMD_ESTOP);
        CHECK_EQ(c.u.estop_engage, num(tok, ntok, "engage"));
        break;
    case MSG_REQUEST:
        CHECK_EQ(c.kind, CMD_REQUEST);
        CHECK_EQ(c.u.request_what, num(tok, ntok, "what"));
        break;
    case MSG_HEARTBEAT:
        CHECK_EQ(c.kind, CMD_HEARTBEAT);
        break;
    case MSG_ERROR:
        CHECK_EQ(c.kind, CMD_ERROR);
        break;
    default:                           /* uplink types are not commands */
        CHECK_EQ(c.kind, CMD_REJECTED);
        CHECK_EQ(c.error_code, ERR_UNKNOWN_TYPE);
        break;
    }
}

static void vector_frame(char **tok, int ntok)
{
    static unsigned char want[512], payload[512];
    const char *name = tok[1];
    int seq = atoi(tok[2]), type = atoi(tok[3]), secure = atoi(tok[4]);
    int np = hex_decode(tok[5], payload, sizeof payload);
    int nf = hex_decode(tok[6], want, sizeof want);
    wire_encoder e;
    wire_decoder d;
    wire_frame f;
    int i, got = 0;
    long before = t_failures;

    CHECK(np >= 0 && nf > 0);
    if (!secure) {
        /* plain streaming encoder */
        wire_encoder_init(&e, cap_put);
        e.seq = (uint8_t)seq;
        cap_n = 0;
        wire_begin(&e, (uint8_t)type, (uint8_t)np);
        wire_bytes(&e, payload, (uint8_t)np);
        wire_end(&e);
        CHECK_EQ(cap_n, nf);
        CHECK(memcmp(cap, want, (size_t)nf) == 0);
        /* the typed writer of the firmware */
        e.seq = (uint8_t)seq;
        cap_n = 0;
        if (typed_encode(&e, type, tok + 7, ntok - 7)) {
            CHECK_EQ(cap_n, nf);
            CHECK(memcmp(cap, want, (size_t)nf) == 0);
        }
    }
    /* decoding, in a buffer large enough for any frame */
    wire_decoder_init(&d, big_buf, sizeof big_buf);
    for (i = 0; i < nf; i++) {
        wire_decoder_put(&d, want[i]);
        while (wire_decoder_next(&d, &f)) {
            got++;
            CHECK_EQ(f.type, type);
            CHECK_EQ(f.seq, seq);
            CHECK_EQ(f.secure, secure);
            CHECK_EQ(f.len, np);
            CHECK(memcmp(f.payload, payload, (size_t)np) == 0);
            if (secure) {
                command c;
                command_parse(&f, &c);
                CHECK_EQ(c.kind, CMD_SECURE);
            } else {
                CHECK_EQ(wire_length_ok(f.type, f.len), 1);
                check_command(&f, tok + 7, ntok - 7);
            }
        }
    }
    CHECK_EQ(got, 1);
    if (t_failures != before)
        printf("  in vector frame %s\n", name);
}

static void vector_stream(char **tok, int ntok)
{
    static unsigned char bytes[2048], want[512];
    int n = hex_decode(tok[2], bytes, sizeof bytes);
    wire_decoder d;
    wire_frame f;
    long frames = 0, unknown = 0, bad_length = 0, secure = 0;
    long before = t_failures;
    const char *payloads = field(tok, ntok, "payloads");
    char list[4096], *item, *save = 0;
    int expected = 0, i;

    CHECK(n > 0);
    strncpy(list, payloads, sizeof list - 1);
    list[sizeof list - 1] = 0;
    wire_decoder_init(&d, big_buf, sizeof big_buf);
    item = strcmp(list, "-") ? strtok_r(list, ",", &save) : 0;
    for (i = 0; i < n; i++) {
        wire_decoder_put(&d, bytes[i]);
        while (wire_decoder_next(&d, &f)) {
            int8_t fits = wire_length_ok(f.type, f.len);
            if (f.secure) {
                secure++;
            } else if (fits < 0) {
                unknown++;
            } else if (fits == 0) {
                bad_length++;
            } else {
                frames++;
                /* the next expected payload, "type:hex" */
                CHECK(item != 0);
                if (item) {
                    int np = hex_decode(strchr(item, ':') + 1, want, sizeof want);
                    CHECK_EQ(f.type, atoi(item));
                    CHECK_EQ(f.len, np);
                    CHECK(np >= 0 && memcmp(f.payload, want, (size_t)np) == 0);
                    expected++;
                    item = strtok_r(0, ",", &save);
                }
            }
        }
    }
    CHECK(item == 0);                  /* every expected payload came */
    CHECK_EQ(frames, num(tok, ntok, "frames"));
    CHECK_EQ(d.bad_frames + bad_length, num(tok, ntok, "bad_frames"));
    CHECK_EQ(d.discarded_bytes, num(tok, ntok, "discarded_bytes"));
    CHECK_EQ(unknown, num(tok, ntok, "unknown_frames"));
    CHECK_EQ(d.lost_frames, num(tok, ntok, "lost_frames"));
    CHECK_EQ(secure, num(tok, ntok, "secure"));
    CHECK_EQ(d.n, num(tok, ntok, "pending"));
    (void)expected;
    if (t_failures != before)
        printf("  in vector stream %s\n", tok[1]);
}

void test_vectors(const char *path, int *frames, int *streams)
{
    static char line[16384];
    FILE *fp = fopen(path, "r");
    *frames = *streams = 0;
    if (!fp) {
        printf("FAIL vectors: cannot open %s\n", path);
        t_failures++;
        return;
    }
    while (fgets(line, sizeof line, fp)) {
        char *tok[MAX_TOKENS], *save = 0, *p;
        int ntok = 0;
        line[strcspn(line, "\r\n")] = 0;
        for (p = strtok_r(line, " ", &save); p && ntok < MAX_TOKENS; p = strtok_r(0, " ", &save))
            tok[ntok++] = p;
        if (ntok == 0)
            continue;
        if (strcmp(tok[0], "crc") == 0 && ntok == 3) {
            unsigned char in[64];
            int n = hex_decode(tok[1], in, sizeof in);
            CHECK(n > 0);
            CHECK_EQ(wire_crc(in, (uint16_t)n), strtol(tok[2], 0, 16));
        } else if (strcmp(tok[0], "frame") == 0 && ntok >= 7) {
            vector_frame(tok, ntok);
            (*frames)++;
        } else if (strcmp(tok[0], "stream") == 0 && ntok >= 3) {
            vector_stream(tok, ntok);
            (*streams)++;
        } else {
            printf("FAIL vectors: bad line: %.40s\n", tok[0]);
            t_failures++;
        }
    }
    fclose(fp);
}
