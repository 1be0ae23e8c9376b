/* rplidar.h — the RPLIDAR A1's serial protocol (Slamtec), robot side.
 *
 * Requests are `A5 cmd`; the MCU only sends STOP, RESET and SCAN. SCAN is answered by
 * the descriptor `A5 5A 05 00 00 40 81`, then 5-byte samples forever:
 *   byte0: bit0 S (new rotation), bit1 !S, bits 2-7 quality
 *   byte1-2: u16 LE, bit0 check bit C (= 1), angle_q6 = value >> 1
 *   byte3-4: u16 LE distance_q2 (mm * 4, 0 = no return)
 * The parser resynchronises on ((b0 ^ (b0 >> 1)) & 1) == 1, C == 1 and angle < 360 deg,
 * and counts every byte it has to drop (lost bytes: e.g. while the soft UART blocked
 * interrupts). The check bits cannot catch every misaligned sample, so the driver also
 * drops a sample whose angle does not follow the previous one (-1 .. +6 deg); three
 * samples in a row that follow each other but not the old angle are taken as the A1's
 * real position (after a gap) and the stream goes on from there. Dropped samples count
 * as 5 lost bytes each. The driver restarts a stalled scan and RESETs a silent A1.
 */
#ifndef MIRRORSCAN_RPLIDAR_H
#define MIRRORSCAN_RPLIDAR_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define RPLIDAR_SYNC        0xA5
#define RPLIDAR_SYNC2       0x5A
#define RPLIDAR_CMD_STOP    0x25
#define RPLIDAR_CMD_RESET   0x40
#define RPLIDAR_CMD_SCAN    0x20
#define RPLIDAR_ANGLE_Q6_FULL 23040u  /* 360 deg */

typedef struct {
    uint16_t angle_q6;     /* A1 angle, 1/64 deg, 0..23039 */
    uint16_t distance_q2;  /* 1/4 mm                        */
    uint8_t quality;       /* 0..63                         */
    uint8_t start;         /* S bit: first sample of an A1 rotation */
} rplidar_sample;

typedef struct {
    uint8_t buf[5];
    uint8_t n;
    uint16_t lost;         /* bytes dropped to resynchronise (mod 65536) */
} rplidar_parser;

void rplidar_parser_init(rplidar_parser *p);
/* 1 and *out filled when the byte completes a valid sample. */
uint8_t rplidar_parser_feed(rplidar_parser *p, uint8_t byte, rplidar_sample *out);

/* ---- driver ------------------------------------------------------------- */
typedef void (*rplidar_send_fn)(const uint8_t *bytes, uint8_t n);

enum {
    RPLIDAR_STOPPING,        /* STOP sent, waiting for the A1 to go quiet */
    RPLIDAR_WAIT_DESCRIPTOR, /* SCAN sent                                  */
    RPLIDAR_SCANNING,
    RPLIDAR_RESETTING        /* RESET sent, A1 rebooting                   */
};

enum {                       /* rplidar_poll() results */
    RPLIDAR_OK = 0,
    RPLIDAR_STALLED,         /* scan restarted (no valid sample for LIDAR_STALL_MS) */
    RPLIDAR_SILENT           /* no descriptor: A1 RESET                              */
};

typedef struct {
    rplidar_send_fn send;
    rplidar_parser parser;
    uint32_t since_ms;        /* entry into the current state    */
    uint32_t last_sample_ms;
    uint8_t state;
    uint8_t desc_n;           /* descriptor bytes matched so far */
    uint16_t restarts;        /* stalls + resets (mod 65536)     */
    /* angle plausibility */
    uint8_t have_angle;
    uint16_t last_angle_q6;   /* of the last sample handed out   */
    uint16_t cand_angle_q6;   /* a run of samples off the track  */
    uint8_t cand_n;
} rplidar;

void rplidar_init(rplidar *l, rplidar_send_fn send, uint32_t now_ms);
/* Feed one byte from the A1; 1 and *out filled on a sample. */
uint8_t rplidar_feed(rplidar *l, uint8_t byte, uint32_t now_ms, rplidar_sample *out);
/* Timeouts and the request sequence; call every loop pass. */
uint8_t rplidar_poll(rplidar *l, uint32_t now_ms);

#ifdef __cplusplus
}
#endif
#endif /* MIRRORSCAN_RPLIDAR_H */
