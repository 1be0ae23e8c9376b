/* app.h — the robot: wires the modules together and runs one main-loop pass.
 *
 * Data flows one way per pass: UART bytes -> rplidar -> scanner blocks; soft UART
 * bytes -> wire decoder -> commands -> config / motors; then the periodic messages and
 * the blocks go out through one streaming encoder, never more bytes than the UART's TX
 * ring takes right now (the loop never blocks on the link, so the A1's bytes keep
 * being drained while a long chunk is on the wire).
 * Portable: all I/O is hal.h, time comes in as arguments.
 */
#ifndef MIRRORSCAN_APP_H
#define MIRRORSCAN_APP_H

#include <stdint.h>

#include "config.h"
#include "motors.h"
#include "rplidar.h"
#include "scan.h"
#include "secure.h"
#include "wire.h"

#ifdef __cplusplus
extern "C" {
#endif

#define APP_ERROR_QUEUE 4
#define PAIR_WINDOW_MS 5000          /* after boot: PAIR accepted on the UART RX      */
/* scan slices and planar chunks authenticated too (docs/security.md: the cost) */
#ifndef SECURE_SCANS
#define SECURE_SCANS 0
#endif

enum {                               /* HEARTBEAT / TELEMETRY state bits */
    STATE_ESTOP = 0x01,
    STATE_MOTORS_ENABLED = 0x02,
    STATE_LINK_LOST = 0x04,
    STATE_SWEEPING = 0x08
};

typedef struct {
    uint8_t code;
    uint16_t detail;
} app_error;

typedef struct {
    wire_encoder enc;
    wire_decoder dec;
    uint8_t rx_buf[WIRE_RX_ROBOT_BUFFER];
    rplidar lidar;
    scanner scan;
    motors mot;
    scan_config config;              /* as applied                                */
    uint8_t config_id;               /* of the last CONFIG_SET (0 at boot)        */
    uint8_t config_clamped;
    uint8_t want;                    /* small messages due (WANT_* in app.c)      */
    uint8_t n_errors;
    app_error errors[APP_ERROR_QUEUE];
    uint16_t errors_dropped;
    uint32_t last_rx_ms;             /* last good frame from the gateway          */
    uint32_t heartbeat_ms, telemetry_ms, odometry_ms;   /* last due times         */
    uint32_t prev_loop_us;
    uint16_t loop_us_max;
    uint16_t rx_ok;                  /* good frames (commands and unknown types)  */
    uint16_t rx_bad_length;          /* good CRC, length not fitting the type     */
    uint16_t rx_secure;              /* SECURE frames (no key here: skipped)      */
    uint16_t bad_reported;           /* bad-frame count in the last BAD_FRAME     */
    uint8_t lidar_timeout_reported;  /* LIDAR_TIMEOUT once per outage             */
    scan_block *sending;             /* block on the wire, 0 if none              */
    uint8_t sending_done;            /* samples bytes of it written               */
    secure_link sec;                 /* key, epoch, downlink window, counts       */
    poly1305 mac;                    /* of the SECURE uplink frame being written;
                                        between frames secure_open() computes in it
                                        (app.c open_space(): or in a block's sent part) */
    uint8_t held;                    /* a SECURE frame in the decoder waits for that   */
    uint8_t pairing;                 /* still in the boot's pairing window        */
    uint32_t boot_ms;
    uint16_t now_us, last_byte_us;   /* low bits of the pass's time, of the last downlink byte */
    uint8_t pair_pos;                /* bytes of a PAIR frame matched so far      */
    uint16_t pair_crc;
} app;

extern app the_app;

void app_init(uint32_t now_ms, uint32_t now_us, uint8_t reset_flags);
void app_poll(uint32_t now_ms, uint32_t now_us);
uint8_t app_state_bits(uint32_t now_ms);
uint16_t app_lidar_bytes_lost(void);

#ifdef __cplusplus
}
#endif
#endif /* MIRRORSCAN_APP_H */
