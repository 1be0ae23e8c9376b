/* messages.c — see messages.h. */
#include "messages.h"

void msg_heartbeat(wire_encoder *e, uint32_t time_ms, uint8_t state)
{
    wire_begin(e, MSG_HEARTBEAT, LEN_HEARTBEAT);
    wire_u32(e, time_ms);
    wire_u8(e, state);
    wire_end(e);
}

void msg_config_applied(wire_encoder *e, uint8_t config_id, const scan_config *c, uint8_t clamped)
{
    uint8_t block[LEN_CONFIG_BLOCK];
    config_pack(c, block);
    wire_begin(e, MSG_CONFIG_APPLIED, LEN_CONFIG_APPLIED);
    wire_u8(e, config_id);
    wire_bytes(e, block, LEN_CONFIG_BLOCK);
    wire_u8(e, clamped);
    wire_end(e);
}

void msg_telemetry(wire_encoder *e, const telemetry_msg *t)
{
    wire_begin(e, MSG_TELEMETRY, LEN_TELEMETRY);
    wire_u32(e, t->uptime_ms);
    wire_u16(e, t->battery_mv);
    wire_u16(e, t->loop_us_max);
    wire_u16(e, t->rotations);
    wire_u16(e, t->lidar_bytes_lost);
    wire_u16(e, t->lidar_resyncs);
    wire_u16(e, t->rx_ok);
    wire_u16(e, t->rx_bad);
    wire_i16(e, t->motor_left);
    wire_i16(e, t->motor_right);
    wire_u8(e, t->state);
    wire_end(e);
}

void msg_odometry(wire_encoder *e, uint32_t time_ms, int32_t x_mm, int32_t y_mm, int16_t heading_mrad)
{
    wire_begin(e, MSG_ODOMETRY, LEN_ODOMETRY);
    wire_u32(e, time_ms);
    wire_i32(e, x_mm);
    wire_i32(e, y_mm);
    wire_i16(e, heading_mrad);
    wire_end(e);
}

void msg_error(wire_encoder *e, uint8_t code, uint16_t detail)
{
    wire_begin(e, MSG_ERROR, LEN_ERROR);
    wire_u8(e, code);
    wire_u16(e, detail);
    wire_end(e);
}

void msg_link_security(wire_encoder *e, uint8_t keyed, uint32_t epoch, const uint16_t counts[5])
{
    uint8_t i;
    wire_begin(e, MSG_LINK_SECURITY, LEN_LINK_SECURITY);
    wire_u8(e, keyed);
    wire_u32(e, epoch);
    for (i = 0; i < 5; i++)
        wire_u16(e, counts[i]);
    wire_end(e);
}
