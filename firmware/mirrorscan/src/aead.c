/* aead.c — see aead.h. */
#include "aead.h"

#include <string.h>

uint8_t crypto_equal(const uint8_t *a, const uint8_t *b, uint8_t n)
{
    uint8_t diff = 0;
    while (n--)
        diff |= (uint8_t)(*a++ ^ *b++);
    /* 1 iff diff == 0, without a branch on it */
    return (uint8_t)(1u & ((uint16_t)(diff - 1u) >> 8));
}

/* the one-time Poly1305 key: the first half of block 0 (§2.6) */
static void mac_key(poly1305 *mac, const uint8_t *key, const uint8_t *nonce)
{
    uint8_t block0[CHACHA20_BLOCK_LEN];
    chacha20_block(key, 0, nonce, block0);
    poly1305_init(mac, block0);
}

/* the last block of the MAC input: le64(aad_len) || le64(ct_len) */
static void put_lengths(poly1305 *mac, uint16_t aad_len, uint16_t n)
{
    uint8_t lengths[16] = {0};
    lengths[0] = (uint8_t)aad_len;
    lengths[1] = (uint8_t)(aad_len >> 8);
    lengths[8] = (uint8_t)n;
    lengths[9] = (uint8_t)(n >> 8);
    poly1305_update(mac, lengths, 16);
}

/* tag over aad and ciphertext, §2.8 */
static void tag_of(const uint8_t *key, const uint8_t *nonce, const uint8_t *aad, uint16_t aad_len,
                   const uint8_t *ct, uint16_t n, uint8_t *tag)
{
    poly1305 mac;
    mac_key(&mac, key, nonce);
    poly1305_update(&mac, aad, aad_len);
    poly1305_pad16(&mac);
    poly1305_update(&mac, ct, n);
    poly1305_pad16(&mac);
    put_lengths(&mac, aad_len, n);
    poly1305_finish(&mac, tag);
}

void aead_seal(const uint8_t key[AEAD_KEY_LEN], const uint8_t nonce[AEAD_NONCE_LEN],
               const uint8_t *aad, uint16_t aad_len, uint8_t *data, uint16_t n,
               uint8_t tag[AEAD_TAG_LEN])
{
    chacha20_xor(key, 1, nonce, data, n);
    tag_of(key, nonce, aad, aad_len, data, n, tag);
}

uint8_t aead_open(const uint8_t key[AEAD_KEY_LEN], const uint8_t nonce[AEAD_NONCE_LEN],
                  const uint8_t *aad, uint16_t aad_len, uint8_t *data, uint16_t n,
                  const uint8_t tag[AEAD_TAG_LEN])
{
    uint8_t expected[AEAD_TAG_LEN];
    uint8_t ok;
    tag_of(key, nonce, aad, aad_len, data, n, expected);
    ok = crypto_equal(expected, tag, AEAD_TAG_LEN);
    if (ok)
        chacha20_xor(key, 1, nonce, data, n);
    return ok;
}

void aead_mac_begin(poly1305 *mac, const uint8_t key[AEAD_KEY_LEN],
                    const uint8_t nonce[AEAD_NONCE_LEN])
{
    mac_key(mac, key, nonce);
}

void aead_mac_end(poly1305 *mac, uint16_t aad_len, uint8_t tag[AEAD_TAG_LEN])
{
    poly1305_pad16(mac);       /* the empty ciphertext adds nothing, not even padding */
    put_lengths(mac, aad_len, 0);
    poly1305_finish(mac, tag);
}
