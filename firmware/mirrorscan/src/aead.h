/* aead.h — AEAD_CHACHA20_POLY1305 of RFC 8439 §2.8, and its constant-time helpers.
 *
 * aead_open() computes the tag over the ciphertext, compares it in constant time and
 * only then decrypts: a frame that does not authenticate leaves `data` untouched.
 * aead_mac_begin()/aead_mac_end() are the same construction with an empty plaintext
 * and the associated data fed byte by byte: the uplink streams a frame out through the
 * MAC as it is written (authenticated, not encrypted; see docs/security.md).
 *
 * Per-message values (the one-time Poly1305 key, keystream, expected tag) are not wiped
 * from the stack: they are worthless once their nonce is used, and anyone who can read
 * this MCU's RAM reads the long-term key there (and in EEPROM) anyway; wiping would cost
 * ~1 000 cycles a frame.
 */
#ifndef MIRRORSCAN_AEAD_H
#define MIRRORSCAN_AEAD_H

#include <stdint.h>

#include "chacha20.h"
#include "poly1305.h"

#ifdef __cplusplus
extern "C" {
#endif

#define AEAD_KEY_LEN   32
#define AEAD_NONCE_LEN 12
#define AEAD_TAG_LEN   16

/* encrypts data[0..n) in place and writes the tag */
void aead_seal(const uint8_t key[AEAD_KEY_LEN], const uint8_t nonce[AEAD_NONCE_LEN],
               const uint8_t *aad, uint16_t aad_len, uint8_t *data, uint16_t n,
               uint8_t tag[AEAD_TAG_LEN]);

/* 1 and data decrypted in place if the tag is right; 0 (data untouched) if not */
uint8_t aead_open(const uint8_t key[AEAD_KEY_LEN], const uint8_t nonce[AEAD_NONCE_LEN],
                  const uint8_t *aad, uint16_t aad_len, uint8_t *data, uint16_t n,
                  const uint8_t tag[AEAD_TAG_LEN]);

/* the same in a caller's workspace (the MCU lends it the idle uplink MAC: no stack) */
uint8_t aead_open_in(poly1305 *work, const uint8_t key[AEAD_KEY_LEN],
                     const uint8_t nonce[AEAD_NONCE_LEN], const uint8_t *aad, uint16_t aad_len,
                     uint8_t *data, uint16_t n, const uint8_t tag[AEAD_TAG_LEN]);

/* the tag of (aad, ciphertext) computed in *mac; `key` is needed only until the first
 * Poly1305 block (the MCU reuses its buffer); `tag` may be mac->buf */
void aead_tag_in(poly1305 *mac, const uint8_t key[AEAD_KEY_LEN], const uint8_t nonce[AEAD_NONCE_LEN],
                 const uint8_t *aad, uint16_t aad_len, const uint8_t *ct, uint16_t n,
                 uint8_t tag[AEAD_TAG_LEN]);

/* streaming, authentication only: begin, feed every AAD byte, end with the tag */
void aead_mac_begin(poly1305 *mac, const uint8_t key[AEAD_KEY_LEN],
                    const uint8_t nonce[AEAD_NONCE_LEN]);
#define aead_mac_byte(mac, b) poly1305_byte((mac), (b))
void aead_mac_end(poly1305 *mac, uint16_t aad_len, uint8_t tag[AEAD_TAG_LEN]);

/* 1 if a[0..n) == b[0..n); the time taken depends only on n */
uint8_t crypto_equal(const uint8_t *a, const uint8_t *b, uint8_t n);

#ifdef __cplusplus
}
#endif
#endif /* MIRRORSCAN_AEAD_H */
