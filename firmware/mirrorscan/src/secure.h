/* secure.h — the robot's end of the keyed link (docs/security.md).
 *
 * The key and the boot counter ("epoch") live in EEPROM (layout below). At boot
 * secure_boot() takes the stored epoch for this boot and writes epoch + 1 back before any
 * nonce is used, most significant byte first, so a write torn by a power loss leaves a
 * value above every epoch already used: no nonce repeats across resets or power loss.
 * One EEPROM write per boot (a byte or, on a carry, a few): the ATmega328P's EEPROM is
 * rated for 100 000 writes a cell, i.e. 100 000 boots.
 *
 * Nonce = direction (1 B) ‖ 3 zero bytes ‖ epoch u32 LE ‖ counter u32 LE.
 * Downlink (gateway -> robot, direction 2): `counter` is the gateway's, the frame is
 *   encrypted, AAD = frame bytes 2..9; secure_open() authenticates, checks the 64-frame
 *   replay window (as backend/security.py's ReplayWindow) and decrypts in place.
 * Uplink (robot -> gateway, direction 1): counter = epoch's low 12 bits << 20 | frame
 *   number; secure_uplink_begin() starts the frame's MAC (the encoder streams every byte
 *   from ver_flags on through it: authenticated, not encrypted).
 *
 * EEPROM layout (SECURE_EE_BASE): 'M' 'K' version=1 keyed(0/1) | next epoch u32 LE | key[32]
 * | a PAIR frame's key as it arrives [32] (SECURE_EE_STAGE: no RAM buffer for it).
 */
#ifndef MIRRORSCAN_SECURE_H
#define MIRRORSCAN_SECURE_H

#include <stdint.h>

#include "aead.h"
#include "wire.h"

#ifdef __cplusplus
extern "C" {
#endif

#define SECURE_EE_BASE      0
#define SECURE_EE_EPOCH     (SECURE_EE_BASE + 4)
#define SECURE_EE_KEY       (SECURE_EE_BASE + 8)
#define SECURE_EE_STAGE     (SECURE_EE_BASE + 40)
#define SECURE_EE_LEN       72
#define SECURE_DIR_UPLINK   0x01
#define SECURE_DIR_DOWNLINK 0x02
#define SECURE_FRAME_BITS   20
#define SECURE_WINDOW       64

enum {                               /* why secure_open() refused a frame */
    SEC_OK = 0,
    SEC_BAD_TAG,                     /* forged, bit-flipped, truncated, wrong key, old boot, reflected */
    SEC_REPLAYED,
    SEC_TOO_OLD                      /* below the window */
};

typedef struct {
    uint8_t keyed;                   /* the key itself stays in EEPROM (secure.c) */
    uint32_t epoch;                  /* this boot's                                  */
    uint32_t up_frame;               /* next uplink frame number in the epoch        */
    uint32_t win_top;                /* highest downlink counter accepted            */
    uint64_t win_bits;               /* bit i: win_top - i accepted (0: none yet)    */
    uint16_t accepted;
    uint16_t bad_tag, replayed, too_old;
    uint16_t unsecured;              /* plain frames the policy refused (app.c)      */
} secure_link;

/* Load key and flag, take this boot's epoch (one EEPROM write). */
void secure_boot(secure_link *s);
/* Store a new key (or forget it: key = 0) and start a new epoch; counters reset. */
void secure_set_key(secure_link *s, const uint8_t *key);
/* Take the key staged at SECURE_EE_STAGE (a PAIR frame checked whole): secure_set_key(). */
void secure_set_staged_key(secure_link *s);
/* A SECURE downlink frame from wire_decoder_next(): SEC_OK and f's payload decrypted in
 * place, or the reason (counted; the payload untouched). `work`: a MAC state to compute
 * in (clobbered). */
uint8_t secure_open(secure_link *s, wire_frame *f, poly1305 *work);
/* Start the MAC of the next uplink frame; returns its counter field. */
uint32_t secure_uplink_begin(secure_link *s, poly1305 *mac);
uint16_t secure_rejected(const secure_link *s);

#ifdef __cplusplus
}
#endif
#endif /* MIRRORSCAN_SECURE_H */
