/* messages.h — the robot's fixed-size uplink messages (docs/protocol.md §3), each written
 * field by field through the streaming encoder. SCAN_SLICE / PLANAR_SCAN are streamed
 * from their blocks by app.c (header from scan_block_header()).
 * The caller makes sure the UART's TX ring has WIRE_OVERHEAD + LEN_x bytes free.
 */
#ifndef MIRRORSCAN_MESSAGES_H
#define MIRRORSCAN_MESSAGES_H

#include <stdint.h>

#include "config.h"
#include "wire.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    uint32_t uptime_ms;
    uint16_t battery_mv;
    uint16_t loop_us_max;
    uint16_t rotations;
    uint16_t lidar_bytes_lost;
    uint16_t lidar_resyncs;
    uint16_t rx_ok;
    uint16_t rx_bad;
    int16_t motor_left;
    int16_t motor_right;
    uint8_t state;
} telemetry_msg;

void msg_heartbeat(wire_encoder *e, uint32_t time_ms, uint8_t state);
void msg_config_applied(wire_encoder *e, uint8_t config_id, const scan_config *c, uint8_t clamped);
void msg_telemetry(wire_encoder *e, const telemetry_msg *t);
void msg_odometry(wire_encoder *e, uint32_t time_ms, int32_t x_mm, int32_t y_mm, int16_t heading_mrad);
/* keyed, epoch, and the downlink's accepted / refused frames by reason (secure.h) */
void msg_link_security(wire_encoder *e, uint8_t keyed, uint32_t epoch, const uint16_t counts[5]);
void msg_error(wire_encoder *e, uint8_t code, uint16_t detail);

#ifdef __cplusplus
}
#endif
#endif /* MIRRORSCAN_MESSAGES_H */
