/* app.c — see app.h. */
#include "app.h"

#include "board.h"
#include "commands.h"
#include "hal.h"
#include "messages.h"

enum {
    WANT_HEARTBEAT = 0x01,
    WANT_TELEMETRY = 0x02,
    WANT_ODOMETRY = 0x04,
    WANT_CONFIG_APPLIED = 0x08,
    WANT_SECURITY = 0x10
};

#define LIDAR_BYTES_PER_PASS   160   /* more than the RX ring holds: drain it fully */
#define GATEWAY_BYTES_PER_PASS  64
#define DOWNLINK_QUIET_US     3000   /* a byte this recent: a frame may be arriving */

app the_app;

/* ---- small helpers ---------------------------------------------------- */

static void push_error(app *a, uint8_t code, uint16_t detail)
{
    uint8_t i;
    for (i = 0; i < a->n_errors; i++) {
        if (a->errors[i].code == code) {     /* coalesce: one pending per code */
            a->errors[i].detail = detail;
            return;
        }
    }
    if (a->n_errors == APP_ERROR_QUEUE) {
        a->errors_dropped++;
        return;
    }
    a->errors[a->n_errors].code = code;
    a->errors[a->n_errors].detail = detail;
    a->n_errors++;
}


uint16_t app_lidar_bytes_lost(void)
{
    return (uint16_t)(the_app.lidar.parser.lost + hal_lidar_overruns());
}

uint8_t app_state_bits(uint32_t now_ms)
{
    const app *a = &the_app;
    uint8_t s = 0;
    if (a->mot.estop) s |= STATE_ESTOP;
    if (a->mot.enabled) s |= STATE_MOTORS_ENABLED;
    if (now_ms - a->last_rx_ms >= GATEWAY_LOST_MS) s |= STATE_LINK_LOST;
    if (a->scan.sw.n > 1) s |= STATE_SWEEPING;     /* the mirror has somewhere to go */
    return s;
}

/* ---- commands ------------------------------------------------------------ */

static void apply_config(app *a, uint8_t id, const scan_config *requested, uint32_t now_ms)
{
    a->config_clamped = config_clamp(requested, &a->config);
    a->config_id = id;
    scan_configure(&a->scan, &a->config, now_ms);
    a->want |= WANT_CONFIG_APPLIED;
}

static void handle_request(app *a, uint8_t what)
{
    switch (what) {
    case MSG_HEARTBEAT:      a->want |= WANT_HEARTBEAT; break;
    case MSG_CONFIG_APPLIED: a->want |= WANT_CONFIG_APPLIED; break;
    case MSG_TELEMETRY:      a->want |= WANT_TELEMETRY; break;
    case MSG_ODOMETRY:       a->want |= WANT_ODOMETRY; break;
    default:                 push_error(a, ERR_UNKNOWN_TYPE, what); break;
    }
}

/* With a key (docs/security.md "Policy"): a SECURE frame must open and be fresh; the only
 * plain frame acted on is ESTOP engage (anyone may stop the robot, nobody unauthenticated
 * may release it, drive it, configure it, or keep its link alive). */
enum { REFUSE, ADMIT, STOP_ONLY };

static uint8_t admit(app *a, wire_frame *f, poly1305 *work)
{
    if (!a->sec.keyed)
        return ADMIT;
    if (f->secure)
        return secure_open(&a->sec, f, work) == SEC_OK ? ADMIT : REFUSE;
    if (f->type == MSG_ESTOP && f->len == LEN_ESTOP && f->payload[0])
        return STOP_ONLY;
    a->sec.unsecured++;
    return REFUSE;
}

/* noinline here and on the other steps of a pass: each one's locals are on the stack only
 * while it runs, not under the downlink's crypto (docs: the deepest stack) */
__attribute__((noinline)) static void act(app *a, wire_frame *f, uint32_t now_ms);

static void handle_frame(app *a, wire_frame *f, poly1305 *work, uint32_t now_ms)
{
    uint8_t verdict = admit(a, f, work);
    if (verdict == STOP_ONLY) {       /* latch it; not a sign of our gateway's life */
        motors_estop(&a->mot, 1);
        return;
    }
    if (verdict == REFUSE)
        return;
    act(a, f, now_ms);
}

static void act(app *a, wire_frame *f, uint32_t now_ms)
{
    command c;
    command_parse(f, &c);
    if (c.kind == CMD_SECURE) {
        a->rx_secure++;
        return;
    }
    if (c.kind == CMD_REJECTED && c.error_code == ERR_BAD_LENGTH) {
        a->rx_bad_length++;           /* a bad frame (docs §1 step 4), not a sign of life */
        push_error(a, ERR_BAD_LENGTH, c.error_detail);
        return;
    }
    a->rx_ok++;
    a->last_rx_ms = now_ms;           /* the gateway is alive */
    switch (c.kind) {
    case CMD_REJECTED:
        push_error(a, c.error_code, c.error_detail);
        break;
    case CMD_CONFIG_SET:
        apply_config(a, c.u.config_set.id, &c.u.config_set.config, now_ms);
        break;
    case CMD_DRIVE:
        motors_drive(&a->mot, c.u.drive.speed_mm_s, c.u.drive.turn_mrad_s, now_ms);
        break;
    case CMD_ESTOP:
        motors_estop(&a->mot, c.u.estop_engage);
        break;
    case CMD_REQUEST:
        handle_request(a, c.u.request_what);
        break;
    default:                          /* HEARTBEAT, gateway ERROR: nothing to do */
        break;
    }
}

typedef char samples_hold_a_mac[sizeof(((scan_block *)0)->samples) >= sizeof(poly1305) ? 1 : -1];

/* Where a SECURE downlink frame is opened (66 bytes; docs/security.md "RAM"): in the uplink
 * MAC between frames. A SECURE scan block streams over many passes with its MAC in `mac`;
 * then in the block's samples already on the wire (dead until scan_release()), once there
 * are enough of them; until then 0, and the frame waits in the decoder (`held`). */
static poly1305 *open_space(app *a)
{
    if (!(SECURE_SCANS && a->enc.secure))
        return &a->mac;
    if (a->sending_done >= sizeof(poly1305))   /* the header is out: not 0xFF */
        return (poly1305 *)a->sending->samples;
    return 0;
}

/* A SECURE frame takes ~2 ms to open, and receiving a byte takes ~93 % of the CPU: so at
 * most one is opened per call, and this is called several times a pass (app_poll); the
 * bytes behind it wait in the soft UART's 64-byte ring for the next call. */
static void receive_commands(app *a, uint32_t now_ms)
{
    uint8_t budget = GATEWAY_BYTES_PER_PASS;
    int16_t c;
    wire_frame f;
    poly1305 *work = open_space(a);
    if (a->held) {                    /* a SECURE frame waiting for room to be opened in */
        if (!work)
            return;
        a->held = 0;
        wire_decoder_again(&a->dec, &f);
        handle_frame(a, &f, work, now_ms);
        return;
    }
    while (budget-- && (c = hal_gateway_read()) >= 0) {
        a->last_byte_us = a->now_us;
        wire_decoder_put(&a->dec, (uint8_t)c);
        while (wire_decoder_next(&a->dec, &f)) {
            uint8_t costly = a->sec.keyed && f.secure;
            if (costly && !work) {    /* kept in the decoder; the ring fills behind it */
                a->held = 1;
                return;
            }
            handle_frame(a, &f, work, now_ms);
            if (costly)
                return;
        }
    }
}

/* bad frames as the doc counts them: bad header or CRC, and good CRC with a bad length */
static uint16_t bad_frames(const app *a)
{
    return (uint16_t)(a->dec.bad_frames + a->rx_bad_length);
}

/* ---- pairing (docs/security.md "Keys") ------------------------------------ */

/* The UART RX is the A1's line; with the A1 unplugged it is the Uno's USB serial, which
 * only someone holding the robot can reach: PAIR is accepted there, in the boot's window,
 * and never from the radio link (there it is an unknown type). */
static const uint8_t pair_header[WIRE_HEADER_LEN] = {
    WIRE_MAGIC0, WIRE_MAGIC1, WIRE_VERSION << 4, MSG_PAIR, 0 /* seq: any */, LEN_PAIR
};

/* Matched as it streams, the key staged in EEPROM (no 40-byte buffer in RAM); a byte that
 * does not fit restarts the match (the pairing tool repeats the frame). */
static void pair_feed(app *a, uint8_t byte)
{
    uint8_t pos = a->pair_pos;
    if (pos < WIRE_HEADER_LEN) {
        if (pos != 4 && byte != pair_header[pos]) {
            a->pair_pos = byte == WIRE_MAGIC0 ? 1 : 0;
            return;
        }
        if (pos == 2)
            a->pair_crc = 0xFFFF;
    } else if (pos < WIRE_HEADER_LEN + LEN_PAIR) {
        hal_eeprom_write((uint16_t)(SECURE_EE_STAGE + pos - WIRE_HEADER_LEN), byte);
    } else {
        uint8_t want = pos == WIRE_HEADER_LEN + LEN_PAIR ? (uint8_t)a->pair_crc
                                                         : (uint8_t)(a->pair_crc >> 8);
        if (byte != want) {
            a->pair_pos = byte == WIRE_MAGIC0 ? 1 : 0;
            return;
        }
        if (pos == WIRE_HEADER_LEN + LEN_PAIR) {
            a->pair_pos++;
            return;
        }
        a->pair_pos = 0;
        secure_set_staged_key(&a->sec);
        a->want |= WANT_CONFIG_APPLIED | WANT_HEARTBEAT | (a->sec.keyed ? WANT_SECURITY : 0);
        return;
    }
    if (pos >= 2)
        a->pair_crc = wire_crc_update(a->pair_crc, byte);
    a->pair_pos = (uint8_t)(pos + 1);
}

/* ---- LIDAR --------------------------------------------------------------- */

__attribute__((noinline)) static void receive_lidar(app *a, uint32_t now_ms)
{
    uint8_t budget = LIDAR_BYTES_PER_PASS;
    int16_t c;
    rplidar_sample s;
    while (budget-- && (c = hal_lidar_read()) >= 0) {
        if (a->pairing)
            pair_feed(a, (uint8_t)c);
        if (rplidar_feed(&a->lidar, (uint8_t)c, now_ms, &s)) {
            scan_feed(&a->scan, &s, now_ms);
            a->lidar_timeout_reported = 0;    /* samples again: the next outage is news */
        }
    }
    if (rplidar_poll(&a->lidar, now_ms) != RPLIDAR_OK && !a->lidar_timeout_reported) {
        a->lidar_timeout_reported = 1;
        push_error(a, ERR_LIDAR_TIMEOUT, 0);
    }
}

/* ---- output ---------------------------------------------------------------- */

/* noinline: these locals are on the stack only while the message is built, not in
 * send_output()'s frame under the uplink MAC's crypto (docs: the deepest stack) */
__attribute__((noinline)) static void send_telemetry(app *a, uint32_t now_ms)
{
    telemetry_msg t;
    t.uptime_ms = now_ms;
    t.battery_mv = hal_battery_mv();
    t.loop_us_max = a->loop_us_max;
    t.rotations = a->scan.rotation;
    t.lidar_bytes_lost = app_lidar_bytes_lost();
    t.lidar_resyncs = a->lidar.restarts;
    t.rx_ok = a->rx_ok;
    t.rx_bad = (uint16_t)(bad_frames(a) + a->dec.discarded_bytes + a->rx_secure
                          + secure_rejected(&a->sec));
    t.motor_left = a->mot.left_pwm;
    t.motor_right = a->mot.right_pwm;
    t.state = app_state_bits(now_ms);
    msg_telemetry(&a->enc, &t);
    a->loop_us_max = 0;
}

/* bytes a frame costs besides its payload: 28 when SECURE */
static uint8_t overhead(const app *a)
{
    return (uint8_t)(WIRE_OVERHEAD + (a->sec.keyed ? WIRE_SECURE_EXTRA : 0));
}

/* with a key, the next frame goes out authenticated */
static void arm(app *a)
{
    if (a->sec.keyed)
        wire_arm(&a->enc, &a->mac, secure_uplink_begin(&a->sec, &a->mac));
}

__attribute__((noinline)) static void send_security(app *a)
{
    const secure_link *s = &a->sec;
    uint16_t counts[5];
    counts[0] = s->accepted;
    counts[1] = s->bad_tag;
    counts[2] = s->replayed;
    counts[3] = s->too_old;
    counts[4] = s->unsecured;
    msg_link_security(&a->enc, s->keyed, s->epoch, counts);
}

/* Every small message that is due and fits the TX ring now, most urgent first
 * (CONFIG_APPLIED before ERROR: at boot the config comes first, then ERROR RESET). */
static void send_small(app *a, uint32_t now_ms)
{
    wire_encoder *e = &a->enc;
    uint8_t ov = overhead(a);
    uint8_t sent = 0;
    for (;;) {
        uint8_t room = hal_link_tx_free();
        if (a->sec.keyed && (sent || (uint16_t)(a->now_us - a->last_byte_us) < DOWNLINK_QUIET_US))
            return;                   /* ~1.1 ms of MAC each: one a pass, never while a
                                         downlink frame arrives (see receive_commands) */
        sent = 1;
        if ((a->want & WANT_CONFIG_APPLIED) && room >= ov + LEN_CONFIG_APPLIED) {
            arm(a);
            msg_config_applied(e, a->config_id, &a->config, a->config_clamped);
            a->want &= (uint8_t)~WANT_CONFIG_APPLIED;
        } else if (a->n_errors && room >= ov + LEN_ERROR) {
            uint8_t i;
            arm(a);
            msg_error(e, a->errors[0].code, a->errors[0].detail);
            for (i = 1; i < a->n_errors; i++)
                a->errors[i - 1] = a->errors[i];
            a->n_errors--;
        } else if ((a->want & WANT_HEARTBEAT) && room >= ov + LEN_HEARTBEAT) {
            arm(a);
            msg_heartbeat(e, now_ms, app_state_bits(now_ms));
            a->want &= (uint8_t)~WANT_HEARTBEAT;
        } else if ((a->want & WANT_TELEMETRY) && room >= ov + LEN_TELEMETRY) {
            arm(a);
            send_telemetry(a, now_ms);
            a->want &= (uint8_t)~WANT_TELEMETRY;
        } else if ((a->want & WANT_SECURITY) && room >= ov + LEN_LINK_SECURITY) {
            arm(a);
            send_security(a);
            a->want &= (uint8_t)~WANT_SECURITY;
        } else if ((a->want & WANT_ODOMETRY) && room >= ov + LEN_ODOMETRY) {
            arm(a);
            msg_odometry(e, now_ms, (int32_t)a->mot.x_mm, (int32_t)a->mot.y_mm,
                         motors_heading_mrad(&a->mot));
            a->want &= (uint8_t)~WANT_ODOMETRY;
        } else {
            return;                   /* nothing due, or no room for it yet */
        }
    }
}

__attribute__((noinline)) static void begin_block(wire_encoder *e, const scan_block *b)
{
    uint8_t header[LEN_SLICE_HEADER];
    uint8_t n = scan_block_header(b, header);
    wire_begin(e, b->type, scan_block_payload_len(b));
    wire_bytes(e, header, n);
}

/* Stream the block on the wire as far as the TX ring allows; 1 when it is complete. */
static uint8_t send_block(app *a)
{
    wire_encoder *e = &a->enc;
    scan_block *b = a->sending;
    uint8_t total = (uint8_t)(3 * b->n);
    uint8_t room = hal_link_tx_free();
    uint8_t secure = SECURE_SCANS && a->sec.keyed;
    if (a->sending_done == 0xFF) {                       /* header not out yet */
        uint8_t n = b->type == MSG_SCAN_SLICE ? LEN_SLICE_HEADER : LEN_PLANAR_HEADER;
        uint8_t head = (uint8_t)(WIRE_HEADER_LEN + n + (secure ? 4 : 0));
        if (room < head)
            return 0;
        if (secure)
            arm(a);
        begin_block(e, b);
        room = (uint8_t)(room - head);
        a->sending_done = 0;
    }
    while (a->sending_done < total && room) {
        wire_u8(e, b->samples[a->sending_done++]);
        room--;
    }
    if (a->sending_done < total || room < WIRE_CRC_LEN + (secure ? AEAD_TAG_LEN : 0))
        return 0;
    wire_end(e);
    return 1;
}

__attribute__((noinline)) static void send_output(app *a, uint32_t now_ms)
{
    for (;;) {
        if (a->sending) {
            if (!send_block(a))
                return;                /* a frame is half out: nothing may interleave */
            scan_release(&a->scan, a->sending);
            a->sending = 0;
        }
        send_small(a, now_ms);
        if (a->want || a->n_errors)
            return;                    /* small messages first: wait for room */
        a->sending = scan_take_ready(&a->scan);
        if (!a->sending)
            return;
        a->sending_done = 0xFF;
    }
}

/* ---- the loop ------------------------------------------------------------ */

static void schedule(app *a, uint32_t now_ms)
{
    if (now_ms - a->heartbeat_ms >= HEARTBEAT_PERIOD_MS) {
        a->heartbeat_ms = now_ms;
        a->want |= WANT_HEARTBEAT;
        if (bad_frames(a) != a->bad_reported) {   /* at most one BAD_FRAME per period */
            a->bad_reported = bad_frames(a);
            push_error(a, ERR_BAD_FRAME, a->bad_reported);
        }
        hal_status_led(!(app_state_bits(now_ms) & STATE_LINK_LOST));  /* lit: gateway heard */
    }
    if (now_ms - a->telemetry_ms >= TELEMETRY_PERIOD_MS) {
        a->telemetry_ms = now_ms;
        a->want |= WANT_TELEMETRY;
        if (a->sec.keyed)
            a->want |= WANT_SECURITY;
    }
    if (now_ms - a->odometry_ms >= ODOMETRY_PERIOD_MS) {
        a->odometry_ms = now_ms;
        a->want |= WANT_ODOMETRY;
    }
}

static void link_put(uint8_t byte)
{
    hal_link_put(byte);
}

static void lidar_send(const uint8_t *bytes, uint8_t n)
{
    hal_lidar_send(bytes, n);
}

/* noinline: with -flto its locals would stay in main()'s frame for good */
__attribute__((noinline)) void app_init(uint32_t now_ms, uint32_t now_us, uint8_t reset_flags)
{
    app *a = &the_app;
    wire_encoder_init(&a->enc, link_put);
    wire_decoder_init(&a->dec, a->rx_buf, sizeof a->rx_buf);
    config_defaults(&a->config);
    a->config_id = 0;
    a->config_clamped = 0;
    a->n_errors = 0;
    a->errors_dropped = 0;
    a->rx_ok = a->rx_bad_length = a->rx_secure = 0;
    a->bad_reported = 0;
    a->lidar_timeout_reported = 0;
    a->sending = 0;
    a->sending_done = 0;
    a->last_rx_ms = now_ms - GATEWAY_LOST_MS;   /* no gateway yet: the link is lost */
    a->heartbeat_ms = a->telemetry_ms = a->odometry_ms = now_ms;
    a->prev_loop_us = now_us;
    a->loop_us_max = 0;
    motors_init(&a->mot, now_ms);
    secure_boot(&a->sec);
    a->pairing = 1;
    a->now_us = (uint16_t)now_us;
    a->last_byte_us = (uint16_t)(now_us - DOWNLINK_QUIET_US);
    a->boot_ms = now_ms;
    a->pair_pos = 0;
    a->held = 0;
    scan_init(&a->scan, &a->config, now_ms);
    hal_lidar_motor(1);
    rplidar_init(&a->lidar, lidar_send, now_ms);
    /* boot: the config in force, then why we booted */
    a->want = WANT_CONFIG_APPLIED;
    push_error(a, ERR_RESET, reset_flags);
}

/* noinline: the odometry's float temporaries would otherwise be main()'s frame, on the
 * stack under every other step of the pass (docs/security.md: the deepest stack) */
__attribute__((noinline)) static uint8_t poll_motors(app *a, uint32_t now_ms)
{
    return motors_poll(&a->mot, now_ms);
}

void app_poll(uint32_t now_ms, uint32_t now_us)
{
    app *a = &the_app;
    uint32_t pass_us = now_us - a->prev_loop_us;
    a->now_us = (uint16_t)now_us;
    a->prev_loop_us = now_us;
    if (pass_us > a->loop_us_max)
        a->loop_us_max = pass_us > 0xFFFFu ? 0xFFFFu : (uint16_t)pass_us;

    if (a->pairing && now_ms - a->boot_ms >= PAIR_WINDOW_MS)
        a->pairing = 0;
    if (a->sec.keyed)
        receive_commands(a, now_ms);  /* more often with a key: the ring never waits long */
    receive_lidar(a, now_ms);
    receive_commands(a, now_ms);
    if (poll_motors(a, now_ms))
        push_error(a, ERR_DRIVE_TIMEOUT, 0);
    schedule(a, now_ms);
    send_output(a, now_ms);
    if (a->sec.keyed)
        receive_commands(a, now_ms);
    hal_watchdog_kick();
}
