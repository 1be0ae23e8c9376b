/* wire.c — see wire.h. */
#include "wire.h"

#include <string.h>

#include "aead.h"

#ifdef __AVR__
#include <util/crc16.h>
#endif

uint16_t wire_crc_update(uint16_t crc, uint8_t byte)
{
#ifdef __AVR__
    return _crc_ccitt_update(crc, byte);
#else
    /* reflected poly 0x1021 = 0x8408, bit by bit: the same function as avr-libc's */
    uint8_t bit;
    crc ^= byte;
    for (bit = 0; bit < 8; bit++)
        crc = (crc & 1u) ? (uint16_t)((crc >> 1) ^ 0x8408u) : (uint16_t)(crc >> 1);
    return crc;
#endif
}

uint16_t wire_crc(const uint8_t *data, uint16_t n)
{
    uint16_t crc = 0xFFFF;
    while (n--)
        crc = wire_crc_update(crc, *data++);
    return crc;
}

/* ---- encoder ------------------------------------------------------------ */

void wire_encoder_init(wire_encoder *e, wire_put_fn put)
{
    e->put = put;
    e->crc = 0xFFFF;
    e->seq = 0;
    e->len = 0;
    e->armed = e->secure = 0;
    e->counter = 0;
    e->mac = 0;
}

void wire_u8(wire_encoder *e, uint8_t v)
{
    e->crc = wire_crc_update(e->crc, v);
    if (e->secure)
        aead_mac_byte(e->mac, v);
    e->put(v);
}

void wire_arm(wire_encoder *e, poly1305 *mac, uint32_t counter)
{
    e->mac = mac;
    e->counter = counter;
    e->armed = 1;
}

void wire_begin(wire_encoder *e, uint8_t type, uint8_t len)
{
    e->put(WIRE_MAGIC0);       /* the magic is not covered by the CRC (nor the MAC) */
    e->put(WIRE_MAGIC1);
    e->crc = 0xFFFF;
    e->secure = e->armed;
    e->armed = 0;
    e->len = len;
    wire_u8(e, (uint8_t)(WIRE_VERSION << 4 | (e->secure ? WIRE_FLAG_SECURE : 0)));
    wire_u8(e, type);
    wire_u8(e, e->seq++);
    wire_u8(e, len);
    if (e->secure)
        wire_u32(e, e->counter);
}

void wire_u16(wire_encoder *e, uint16_t v)
{
    wire_u8(e, (uint8_t)v);
    wire_u8(e, (uint8_t)(v >> 8));
}

void wire_u32(wire_encoder *e, uint32_t v)
{
    wire_u16(e, (uint16_t)v);
    wire_u16(e, (uint16_t)(v >> 16));
}

void wire_bytes(wire_encoder *e, const uint8_t *p, uint8_t n)
{
    while (n--)
        wire_u8(e, *p++);
}

void wire_end(wire_encoder *e)
{
    uint16_t crc;
    if (e->secure) {           /* AAD = bytes 2..9 and the payload, empty plaintext */
        e->secure = 0;
        aead_mac_end(e->mac, (uint16_t)(8u + e->len), e->mac->buf);  /* no stack buffer */
        wire_bytes(e, e->mac->buf, AEAD_TAG_LEN);
    }
    crc = e->crc;   /* the CRC bytes themselves are not covered */
    e->put((uint8_t)crc);
    e->put((uint8_t)(crc >> 8));
}

/* ---- decoder ------------------------------------------------------------ */

uint16_t wire_get_u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | ((uint16_t)p[1] << 8));
}

uint32_t wire_get_u32(const uint8_t *p)
{
    return wire_get_u16(p) | ((uint32_t)wire_get_u16(p + 2) << 16);
}

void wire_decoder_init(wire_decoder *d, uint8_t *buf, uint16_t cap)
{
    memset(d, 0, sizeof *d);
    d->buf = buf;
    d->cap = cap;
}

static void drop_front(wire_decoder *d, uint16_t k)
{
    if (k >= d->n) {
        d->n = 0;
        return;
    }
    memmove(d->buf, d->buf + k, (size_t)(d->n - k));
    d->n = (uint16_t)(d->n - k);
}

void wire_decoder_put(wire_decoder *d, uint8_t byte)
{
    if (d->consumed) {             /* the frame handed out last is done with */
        drop_front(d, d->consumed);
        d->consumed = 0;
    }
    if (d->n >= d->cap) {          /* only if next() was not drained: stay safe */
        drop_front(d, 1);
        d->discarded_bytes++;
    }
    d->buf[d->n++] = byte;
}

uint8_t wire_decoder_next(wire_decoder *d, wire_frame *out)
{
    if (d->consumed) {
        drop_front(d, d->consumed);
        d->consumed = 0;
    }
    /* every pass either returns (needs more bytes / frame ready) or drops >= 1 byte */
    while (d->n > 0) {
        uint8_t len, flags;
        uint16_t total, crc;
        if (d->buf[0] != WIRE_MAGIC0 || (d->n >= 2 && d->buf[1] != WIRE_MAGIC1)) {
            drop_front(d, 1);
            d->discarded_bytes++;
            continue;
        }
        if (d->n < WIRE_HEADER_LEN)
            return 0;
        len = d->buf[5];
        flags = d->buf[2] & 0x0Fu;
        total = (uint16_t)(WIRE_OVERHEAD + len + ((flags & WIRE_FLAG_SECURE) ? WIRE_SECURE_EXTRA : 0));
        if ((d->buf[2] >> 4) != WIRE_VERSION || (flags & WIRE_FLAGS_RESERVED) || total > d->cap) {
            d->bad_frames++;
            drop_front(d, 1);      /* only the 4D: a frame may start inside */
            continue;
        }
        if (d->n < total)
            return 0;
        crc = wire_crc(d->buf + 2, (uint16_t)(total - 4));
        if (wire_get_u16(d->buf + total - 2) != crc) {
            d->bad_frames++;
            drop_front(d, 1);
            continue;
        }
        d->consumed = total;
        wire_decoder_again(d, out);
        if (d->have_seq)
            d->lost_frames = (uint16_t)(d->lost_frames + (uint8_t)(out->seq - d->last_seq - 1));
        d->have_seq = 1;
        d->last_seq = out->seq;
        d->frames++;
        return 1;
    }
    return 0;
}

uint8_t wire_decoder_again(const wire_decoder *d, wire_frame *out)
{
    if (!d->consumed)
        return 0;
    out->type = d->buf[3];
    out->seq = d->buf[4];
    out->len = d->buf[5];
    out->secure = d->buf[2] & WIRE_FLAG_SECURE;
    out->payload = d->buf + WIRE_HEADER_LEN + (out->secure ? 4 : 0);
    return 1;
}

int8_t wire_length_ok(uint8_t type, uint8_t len)
{
    switch (type) {
    case MSG_HEARTBEAT:      return len == LEN_HEARTBEAT;
    case MSG_SCAN_SLICE:     return len >= LEN_SLICE_HEADER && (len - LEN_SLICE_HEADER) % 3 == 0;
    case MSG_PLANAR_SCAN:    return len >= LEN_PLANAR_HEADER && (len - LEN_PLANAR_HEADER) % 3 == 0;
    case MSG_CONFIG_APPLIED: return len == LEN_CONFIG_APPLIED;
    case MSG_TELEMETRY:      return len == LEN_TELEMETRY;
    case MSG_ODOMETRY:       return len == LEN_ODOMETRY;
    case MSG_LINK_SECURITY:  return len == LEN_LINK_SECURITY;
    case MSG_PAIR:           return len == LEN_PAIR;
    case MSG_ERROR:          return len == LEN_ERROR;
    case MSG_CONFIG_SET:     return len == LEN_CONFIG_SET;
    case MSG_DRIVE:          return len == LEN_DRIVE;
    case MSG_ESTOP:          return len == LEN_ESTOP;
    case MSG_REQUEST:        return len == LEN_REQUEST;
    default:                 return -1;
    }
}
