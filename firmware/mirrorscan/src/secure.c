/* secure.c — see secure.h. */
#include "secure.h"

#include <string.h>

#include "hal.h"

static uint32_t ee_u32(uint16_t addr)
{
    uint32_t v = 0;
    uint8_t i;
    for (i = 4; i--;)
        v = (v << 8) | hal_eeprom_read((uint16_t)(addr + i));
    return v;
}

/* most significant byte first: every intermediate value is >= the old one */
static void ee_put_u32(uint16_t addr, uint32_t v)
{
    uint8_t i;
    for (i = 4; i--;)
        hal_eeprom_write((uint16_t)(addr + i), (uint8_t)(v >> (8 * i)));
}

static void reset_link(secure_link *s)
{
    s->up_frame = 0;
    s->win_top = 0;
    s->win_bits = 0;
    s->accepted = s->bad_tag = s->replayed = s->too_old = s->unsecured = 0;
}

/* this boot's (or this new) epoch: the stored next one; store it + 1 before any use */
static void take_epoch(secure_link *s)
{
    uint32_t next = ee_u32(SECURE_EE_EPOCH);
    if (next == 0xFFFFFFFFu)         /* blank EEPROM (or the counter used up: never) */
        next = 0;
    ee_put_u32(SECURE_EE_EPOCH, next + 1);
    s->epoch = next;
}

void secure_boot(secure_link *s)
{
    uint8_t i;
    memset(s, 0, sizeof *s);
    s->keyed = hal_eeprom_read(SECURE_EE_BASE) == 'M' && hal_eeprom_read(SECURE_EE_BASE + 1) == 'K'
               && hal_eeprom_read(SECURE_EE_BASE + 2) == 1 && hal_eeprom_read(SECURE_EE_BASE + 3) == 1;
    (void)i;
    if (s->keyed) {
        take_epoch(s);               /* an unkeyed robot never wears its EEPROM */
    }
    reset_link(s);
}

void secure_set_key(secure_link *s, const uint8_t *key)
{
    uint8_t i, keyed = 0, same = 1;
    for (i = 0; i < AEAD_KEY_LEN; i++) {
        keyed |= key[i];
        same &= (uint8_t)(hal_eeprom_read((uint16_t)(SECURE_EE_KEY + i)) == key[i]);
    }
    keyed = keyed ? 1 : 0;
    if (same && s->keyed == keyed)   /* the pairing tool repeats itself: no new epoch */
        return;
    hal_eeprom_write(SECURE_EE_BASE + 3, 0);   /* not keyed while the key is half written */
    hal_eeprom_write(SECURE_EE_BASE, 'M');
    hal_eeprom_write(SECURE_EE_BASE + 1, 'K');
    hal_eeprom_write(SECURE_EE_BASE + 2, 1);
    for (i = 0; i < AEAD_KEY_LEN; i++)
        hal_eeprom_write((uint16_t)(SECURE_EE_KEY + i), key[i]);
    hal_eeprom_write(SECURE_EE_BASE + 3, keyed);
    s->keyed = keyed;
    if (keyed)
        take_epoch(s);               /* the epoch keeps counting up across keys */
    reset_link(s);
}

__attribute__((noinline)) void secure_set_staged_key(secure_link *s)
{
    uint8_t key[AEAD_KEY_LEN];        /* only while pairing: never under the crypto */
    uint8_t i;
    for (i = 0; i < AEAD_KEY_LEN; i++)
        key[i] = hal_eeprom_read((uint16_t)(SECURE_EE_STAGE + i));
    secure_set_key(s, key);
}

/* The key stays in EEPROM and is read (32 × 4 cycles) only for the frame at hand: 32 bytes
 * of RAM for the soft UART's ring instead (docs/security.md). */
#ifdef __AVR__
#define KEY_BUFFER crypto_scratch    /* poly1305.h: free between blocks, 32 B off the stack */
#else
#define KEY_BUFFER local
#endif

static void load_key(uint8_t *key)
{
    uint8_t i;
    for (i = 0; i < AEAD_KEY_LEN; i++)
        key[i] = hal_eeprom_read((uint16_t)(SECURE_EE_KEY + i));
}

static void make_nonce(uint8_t *n, uint8_t dir, uint32_t epoch, uint32_t counter)
{
    uint8_t i;
    n[0] = dir;
    n[1] = n[2] = n[3] = 0;
    for (i = 0; i < 4; i++) {
        n[4 + i] = (uint8_t)(epoch >> (8 * i));
        n[8 + i] = (uint8_t)(counter >> (8 * i));
    }
}

/* noinline (also below): with LTO the crypto frames would join the main loop's, which
 * is on the stack all the time */
__attribute__((noinline)) uint8_t secure_open(secure_link *s, wire_frame *f, poly1305 *work)
{
    uint8_t nonce[AEAD_NONCE_LEN];
#ifndef __AVR__
    uint8_t local[AEAD_KEY_LEN];
#endif
    uint8_t *key = KEY_BUFFER;
    /* the frame as the decoder holds it: 4D 53 | ver type seq len | counter | ct | tag */
    uint8_t *ct = (uint8_t *)f->payload;
    const uint8_t *aad = ct - 8;
    uint32_t counter = wire_get_u32(ct - 4);
    uint32_t off;
    make_nonce(nonce, SECURE_DIR_DOWNLINK, s->epoch, counter);
    load_key(key);
    /* as aead_open: authenticate first, decrypt only a frame that does (the key is read
     * again: its buffer held a block's product meanwhile) */
    aead_tag_in(work, key, nonce, aad, 8, ct, f->len, work->buf);
    if (!crypto_equal(work->buf, ct + f->len, AEAD_TAG_LEN)) {
        s->bad_tag++;
        return SEC_BAD_TAG;
    }
    /* the window moves only for frames that authenticate (they are decrypted already,
     * but a refused one is never acted on) */
    if (s->win_bits && counter <= s->win_top) {
        off = s->win_top - counter;
        if (off >= SECURE_WINDOW) {
            s->too_old++;
            return SEC_TOO_OLD;
        }
        if ((s->win_bits >> off) & 1u) {
            s->replayed++;
            return SEC_REPLAYED;
        }
        s->win_bits |= (uint64_t)1 << off;
    } else {
        off = s->win_bits ? counter - s->win_top : SECURE_WINDOW;
        s->win_bits = off < SECURE_WINDOW ? (s->win_bits << off) | 1u : 1u;
        s->win_top = counter;
    }
    load_key(key);
    chacha20_xor_in((uint8_t *)work, key, 1, nonce, ct, f->len);
    f->secure = 0;                   /* a plain command now */
    s->accepted++;
    return SEC_OK;
}

__attribute__((noinline)) uint32_t secure_uplink_begin(secure_link *s, poly1305 *mac)
{
    uint8_t nonce[AEAD_NONCE_LEN];
#ifndef __AVR__
    uint8_t local[AEAD_KEY_LEN];
#endif
    uint8_t *key = KEY_BUFFER;
    uint32_t counter;
    if (s->up_frame >= (1ul << SECURE_FRAME_BITS)) {   /* ~5 h of frames: a new epoch */
        take_epoch(s);
        s->up_frame = 0;
    }
    counter = ((s->epoch & 0xFFFu) << SECURE_FRAME_BITS) | s->up_frame++;
    make_nonce(nonce, SECURE_DIR_UPLINK, s->epoch, counter);
    load_key(key);
    aead_mac_begin(mac, key, nonce);
    return counter;
}

uint16_t secure_rejected(const secure_link *s)
{
    return (uint16_t)(s->bad_tag + s->replayed + s->too_old + s->unsecured);
}
