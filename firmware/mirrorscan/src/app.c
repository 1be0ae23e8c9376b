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
    WANT_CONFIG_APPLIED = 0x08
};

#define LIDAR_BYTES_PER_PASS   160   /* more than the RX ring holds: drain it fully */
#define GATEWAY_BYTES_PER_PASS  64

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

static void handle_frame(app *a, const wire_frame *f, uint32_t now_ms)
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

static void receive_commands(app *a, uint32_t now_ms)
{
    uint8_t budget = GATEWAY_BYTES_PER_PASS;
    int16_t c;
    wire_frame f;
    while (budget-- && (c = hal_gateway_read()) >= 0) {
        wire_decoder_put(&a->dec, (uint8_t)c);
        while (wire_decoder_next(&a->dec, &f))
            handle_frame(a, &f, now_ms);
    }
}

/* bad frames as the doc counts them: bad header or CRC, and good CRC with a bad length */
static uint16_t bad_frames(const app *a)
{
    return (uint16_t)(a->dec.bad_frames + a->rx_bad_length);
}

/* ---- LIDAR --------------------------------------------------------------- */

static void receive_lidar(app *a, uint32_t now_ms)
{
    uint8_t budget = LIDAR_BYTES_PER_PASS;
    int16_t c;
    rplidar_sample s;
    while (budget-- && (c = hal_lidar_read()) >= 0) {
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

static void send_telemetry(app *a, uint32_t now_ms)
{
    telemetry_msg t;
    t.uptime_ms = now_ms;
    t.battery_mv = hal_battery_mv();
    t.loop_us_max = a->loop_us_max;
    t.rotations = a->scan.rotation;
    t.lidar_bytes_lost = app_lidar_bytes_lost();
    t.lidar_resyncs = a->lidar.restarts;
    t.rx_ok = a->rx_ok;
    t.rx_bad = (uint16_t)(bad_frames(a) + a->dec.discarded_bytes + a->rx_secure);
    t.motor_left = a->mot.left_pwm;
    t.motor_right = a->mot.right_pwm;
    t.state = app_state_bits(now_ms);
    msg_telemetry(&a->enc, &t);
    a->loop_us_max = 0;
}

/* Every small message that is due and fits the TX ring now, most urgent first
 * (CONFIG_APPLIED before ERROR: at boot the config comes first, then ERROR RESET). */
static void send_small(app *a, uint32_t now_ms)
{
    wire_encoder *e = &a->enc;
    for (;;) {
        uint8_t room = hal_link_tx_free();
        if ((a->want & WANT_CONFIG_APPLIED) && room >= WIRE_OVERHEAD + LEN_CONFIG_APPLIED) {
            msg_config_applied(e, a->config_id, &a->config, a->config_clamped);
            a->want &= (uint8_t)~WANT_CONFIG_APPLIED;
        } else if (a->n_errors && room >= WIRE_OVERHEAD + LEN_ERROR) {
            uint8_t i;
            msg_error(e, a->errors[0].code, a->errors[0].detail);
            for (i = 1; i < a->n_errors; i++)
                a->errors[i - 1] = a->errors[i];
            a->n_errors--;
        } else if ((a->want & WANT_HEARTBEAT) && room >= WIRE_OVERHEAD + LEN_HEARTBEAT) {
            msg_heartbeat(e, now_ms, app_state_bits(now_ms));
            a->want &= (uint8_t)~WANT_HEARTBEAT;
        } else if ((a->want & WANT_TELEMETRY) && room >= WIRE_OVERHEAD + LEN_TELEMETRY) {
            send_telemetry(a, now_ms);
            a->want &= (uint8_t)~WANT_TELEMETRY;
        } else if ((a->want & WANT_ODOMETRY) && room >= WIRE_OVERHEAD + LEN_ODOMETRY) {
            msg_odometry(e, now_ms, (int32_t)a->mot.x_mm, (int32_t)a->mot.y_mm,
                         motors_heading_mrad(&a->mot));
            a->want &= (uint8_t)~WANT_ODOMETRY;
        } else {
            return;                   /* nothing due, or no room for it yet */
        }
    }
}

/* Stream the block on the wire as far as the TX ring allows; 1 when it is complete. */
static uint8_t send_block(app *a)
{
    wire_encoder *e = &a->enc;
    scan_block *b = a->sending;
    uint8_t total = (uint8_t)(3 * b->n);
    uint8_t room = hal_link_tx_free();
    if (a->sending_done == 0xFF) {                       /* header not out yet */
        uint8_t header[LEN_SLICE_HEADER];
        uint8_t n = scan_block_header(b, header);
        if (room < WIRE_HEADER_LEN + n)
            return 0;
        wire_begin(e, b->type, scan_block_payload_len(b));
        wire_bytes(e, header, n);
        room = (uint8_t)(room - WIRE_HEADER_LEN - n);
        a->sending_done = 0;
    }
    while (a->sending_done < total && room) {
        wire_u8(e, b->samples[a->sending_done++]);
        room--;
    }
    if (a->sending_done < total || room < WIRE_CRC_LEN)
        return 0;
    wire_end(e);
    return 1;
}

static void send_output(app *a, uint32_t now_ms)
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

void app_init(uint32_t now_ms, uint32_t now_us, uint8_t reset_flags)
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
    scan_init(&a->scan, &a->config, now_ms);
    hal_lidar_motor(1);
    rplidar_init(&a->lidar, lidar_send, now_ms);
    /* boot: the config in force, then why we booted */
    a->want = WANT_CONFIG_APPLIED;
    push_error(a, ERR_RESET, reset_flags);
}

void app_poll(uint32_t now_ms, uint32_t now_us)
{
    app *a = &the_app;
    uint32_t pass_us = now_us - a->prev_loop_us;
    a->prev_loop_us = now_us;
    if (pass_us > a->loop_us_max)
        a->loop_us_max = pass_us > 0xFFFFu ? 0xFFFFu : (uint16_t)pass_us;

    receive_lidar(a, now_ms);
    receive_commands(a, now_ms);
    if (motors_poll(&a->mot, now_ms))
        push_error(a, ERR_DRIVE_TIMEOUT, 0);
    schedule(a, now_ms);
    send_output(a, now_ms);
    hal_watchdog_kick();
}
