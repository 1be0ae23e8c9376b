/* wire.h — framing of the mirrorscan wire protocol v1 (docs/protocol.md §1).
 *
 * Uplink: a streaming encoder. wire_begin() writes the 6-byte header, the payload goes
 * out field by field, wire_end() appends the CRC; every byte goes straight to the sink
 * with a running CRC, so no frame is ever buffered whole.
 *
 * Downlink: a small decoder with the doc's resynchronisation (drop only the 0x4D after a
 * bad header or CRC and rescan what followed; that 4D counts as the bad frame, not as a
 * discarded byte). It works in a buffer the caller provides: the robot gives it
 * WIRE_RX_ROBOT_BUFFER bytes, enough for every gateway->robot message even when SECURE;
 * a frame that cannot fit is counted as bad and rescanned like garbage. SECURE frames are
 * framed and CRC-checked, then handed out flagged (secure.c opens them in place).
 *
 * A SECURE uplink frame: wire_arm() before wire_begin() (the caller has started `mac`,
 * see secure_uplink_begin()); every byte from ver_flags to the payload's last goes through
 * the MAC as it goes out, and wire_end() appends the tag before the CRC.
 */
#ifndef MIRRORSCAN_WIRE_H
#define MIRRORSCAN_WIRE_H

#include <stdint.h>

#include "poly1305.h"

#ifdef __cplusplus
extern "C" {
#endif

#define WIRE_MAGIC0        0x4D
#define WIRE_MAGIC1        0x53
#define WIRE_VERSION       1
#define WIRE_HEADER_LEN    6
#define WIRE_CRC_LEN       2
#define WIRE_OVERHEAD      (WIRE_HEADER_LEN + WIRE_CRC_LEN)
#define WIRE_SECURE_EXTRA  20   /* counter u32 + tag 16 */
#define WIRE_FLAG_SECURE   0x01
#define WIRE_FLAGS_RESERVED 0x0E
/* the longest downlink frame: a SECURE CONFIG_SET, 6 + 4 + 15 + 16 + 2 */
#define WIRE_RX_ROBOT_BUFFER 43

/* message types (docs/protocol.md §3) */
enum {
    MSG_HEARTBEAT      = 0x01,
    MSG_SCAN_SLICE     = 0x10,
    MSG_PLANAR_SCAN    = 0x11,
    MSG_CONFIG_APPLIED = 0x20,
    MSG_TELEMETRY      = 0x21,
    MSG_ODOMETRY       = 0x22,
    MSG_LINK_SECURITY  = 0x23,
    MSG_ERROR          = 0x2E,
    MSG_CONFIG_SET     = 0x40,
    MSG_DRIVE          = 0x41,
    MSG_ESTOP          = 0x42,
    MSG_REQUEST        = 0x43,
    MSG_PAIR           = 0x44    /* only on the UART RX (USB), never on the radio link */
};

/* payload lengths of the fixed-size messages */
enum {
    LEN_HEARTBEAT      = 5,
    LEN_CONFIG_BLOCK   = 14,
    LEN_CONFIG_APPLIED = 16,
    LEN_TELEMETRY      = 23,
    LEN_ODOMETRY       = 14,
    LEN_LINK_SECURITY  = 15,
    LEN_PAIR           = 32,
    LEN_ERROR          = 3,
    LEN_CONFIG_SET     = 15,
    LEN_DRIVE          = 5,
    LEN_ESTOP          = 1,
    LEN_REQUEST        = 1,
    LEN_SLICE_HEADER   = 10,
    LEN_PLANAR_HEADER  = 6
};

/* ERROR codes */
enum {
    ERR_BAD_FRAME       = 1,
    ERR_UNKNOWN_TYPE    = 2,
    ERR_BAD_LENGTH      = 3,
    ERR_LIDAR_TIMEOUT   = 4,
    ERR_LIDAR_HEALTH    = 5,
    ERR_CONFIG_REJECTED = 6,
    ERR_DRIVE_TIMEOUT   = 7,
    ERR_RESET           = 8
};

/* CRC-16/MCRF4XX, one byte: start at 0xFFFF (avr-libc's _crc_ccitt_update) */
uint16_t wire_crc_update(uint16_t crc, uint8_t byte);
uint16_t wire_crc(const uint8_t *data, uint16_t n);

/* ---- streaming encoder ------------------------------------------------ */
typedef void (*wire_put_fn)(uint8_t byte);

typedef struct {
    wire_put_fn put;
    uint16_t crc;
    uint8_t seq;    /* seq of the next frame */
    uint8_t len;    /* payload length of the frame being written */
    uint8_t armed;  /* the next frame is SECURE */
    uint8_t secure; /* the frame being written is SECURE: bytes go through *mac */
    uint32_t counter;
    poly1305 *mac;
} wire_encoder;

void wire_encoder_init(wire_encoder *e, wire_put_fn put);
void wire_begin(wire_encoder *e, uint8_t type, uint8_t len);
/* make the next frame SECURE with this counter, its MAC already begun in *mac */
void wire_arm(wire_encoder *e, poly1305 *mac, uint32_t counter);
void wire_u8(wire_encoder *e, uint8_t v);
void wire_u16(wire_encoder *e, uint16_t v);
void wire_u32(wire_encoder *e, uint32_t v);
void wire_bytes(wire_encoder *e, const uint8_t *p, uint8_t n);
void wire_end(wire_encoder *e);
#define wire_i16(e, v) wire_u16((e), (uint16_t)(int16_t)(v))
#define wire_i32(e, v) wire_u32((e), (uint32_t)(int32_t)(v))

/* ---- decoder ------------------------------------------------------------ */
typedef struct {
    uint8_t type;
    uint8_t seq;
    uint8_t len;
    uint8_t secure;           /* SECURE flag: payload is ciphertext            */
    const uint8_t *payload;   /* valid until the next wire_decoder_* call     */
} wire_frame;

typedef struct {
    uint8_t *buf;
    uint16_t cap;
    uint16_t n;               /* bytes held                                  */
    uint16_t consumed;        /* length of the frame handed out last, 0 none */
    uint8_t have_seq;
    uint8_t last_seq;
    uint16_t frames;          /* good frames                                 */
    uint16_t bad_frames;      /* bad header, bad CRC, oversize               */
    uint16_t discarded_bytes; /* bytes dropped while hunting for 4D 53       */
    uint16_t lost_frames;     /* from seq gaps                               */
} wire_decoder;

void wire_decoder_init(wire_decoder *d, uint8_t *buf, uint16_t cap);
/* Append one received byte; then call wire_decoder_next() until it returns 0. */
void wire_decoder_put(wire_decoder *d, uint8_t byte);
/* 1 and *out filled when a frame with a good CRC is ready, else 0. */
uint8_t wire_decoder_next(wire_decoder *d, wire_frame *out);

/* The frame wire_decoder_next() handed out last, again: 1 and *out filled, 0 if none (its
 * bytes stay in the buffer until the next wire_decoder_put() or _next()). */
uint8_t wire_decoder_again(const wire_decoder *d, wire_frame *out);
/* Does `len` fit message `type`? 1 yes, 0 bad length, -1 unknown type (docs §3). */
int8_t wire_length_ok(uint8_t type, uint8_t len);

/* little-endian field readers for payloads */
uint16_t wire_get_u16(const uint8_t *p);
uint32_t wire_get_u32(const uint8_t *p);
#define wire_get_i16(p) ((int16_t)wire_get_u16(p))

#ifdef __cplusplus
}
#endif
#endif /* MIRRORSCAN_WIRE_H */
