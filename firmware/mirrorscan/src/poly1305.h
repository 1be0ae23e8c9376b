/* poly1305.h — the Poly1305 one-time authenticator of RFC 8439 §2.5, incremental.
 *
 * Radix 2^8: the accumulator is 17 bytes and a block's multiplication is 17 × 16
 * byte products (the AVR's 2-cycle `mul`), summed column by column so only one 32-bit
 * accumulator and the 34-byte product live on the stack. Every path has a fixed number
 * of steps whatever the data (no secret-dependent branch or index), and the final
 * reduction selects with a mask.
 */
#ifndef MIRRORSCAN_POLY1305_H
#define MIRRORSCAN_POLY1305_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define POLY1305_KEY_LEN 32
#define POLY1305_TAG_LEN 16

typedef struct {
    uint8_t r[16];      /* clamped                          */
    uint8_t s[16];
    uint8_t h[17];      /* accumulator, partially reduced    */
    uint8_t buf[16];    /* a block not complete yet          */
    uint8_t nbuf;
} poly1305;

#ifdef __AVR__
/* A block's 34-byte product lives here, not on the stack; between blocks it is free for the
 * caller (secure.c keeps the key read from EEPROM in it while ChaCha20 runs). No interrupt
 * handler uses it. */
#define CRYPTO_SCRATCH_LEN 34
extern uint8_t crypto_scratch[CRYPTO_SCRATCH_LEN];
#endif

void poly1305_init(poly1305 *p, const uint8_t key[POLY1305_KEY_LEN]);
void poly1305_update(poly1305 *p, const uint8_t *data, uint16_t n);
void poly1305_byte(poly1305 *p, uint8_t byte);            /* one byte: for streaming */
/* pad with zeros to a 16-byte boundary (the AEAD's pad16, §2.8) */
void poly1305_pad16(poly1305 *p);
/* the AEAD's last block, le64(a) || le64(b) (§2.8); only right after poly1305_pad16() */
void poly1305_lengths(poly1305 *p, uint16_t a, uint16_t b);
/* tag = the MAC */
void poly1305_finish(poly1305 *p, uint8_t tag[POLY1305_TAG_LEN]);

#ifdef __cplusplus
}
#endif
#endif /* MIRRORSCAN_POLY1305_H */
