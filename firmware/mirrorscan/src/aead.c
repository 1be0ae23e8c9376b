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

typedef char poly1305_holds_a_block[sizeof(poly1305) >= CHACHA20_BLOCK_LEN ? 1 : -1];

/* the one-time Poly1305 key: the first half of block 0 (§2.6). The block is computed in
 * the MAC's own state (init clamps it in place): 64 bytes less stack on the MCU. */
static void mac_key(poly1305 *mac, const uint8_t *key, const uint8_t *nonce)
{
    uint8_t *block0 = (uint8_t *)mac;
    chacha20_block(key, 0, nonce, block0);
    poly1305_init(mac, block0);
}

/* tag over aad and ciphertext, §2.8, computed in *mac (tag may be mac->buf) */
void aead_tag_in(poly1305 *mac, const uint8_t key[AEAD_KEY_LEN], const uint8_t nonce[AEAD_NONCE_LEN],
                 const uint8_t *aad, uint16_t aad_len, const uint8_t *ct, uint16_t n,
                 uint8_t tag[AEAD_TAG_LEN])
{
    mac_key(mac, key, nonce);
    poly1305_update(mac, aad, aad_len);
    poly1305_pad16(mac);
    poly1305_update(mac, ct, n);
    poly1305_pad16(mac);
    poly1305_lengths(mac, aad_len, n);
    poly1305_finish(mac, tag);
}

void aead_seal(const uint8_t key[AEAD_KEY_LEN], const uint8_t nonce[AEAD_NONCE_LEN],
               const uint8_t *aad, uint16_t aad_len, uint8_t *data, uint16_t n,
               uint8_t tag[AEAD_TAG_LEN])
{
    poly1305 mac;
    chacha20_xor(key, 1, nonce, data, n);
    aead_tag_in(&mac, key, nonce, aad, aad_len, data, n, tag);
}

uint8_t aead_open_in(poly1305 *work, const uint8_t key[AEAD_KEY_LEN],
                     const uint8_t nonce[AEAD_NONCE_LEN], const uint8_t *aad, uint16_t aad_len,
                     uint8_t *data, uint16_t n, const uint8_t tag[AEAD_TAG_LEN])
{
    uint8_t ok;
    aead_tag_in(work, key, nonce, aad, aad_len, data, n, work->buf);   /* the expected tag */
    ok = crypto_equal(work->buf, tag, AEAD_TAG_LEN);
    if (ok)                            /* the MAC is done: its state holds the keystream */
        chacha20_xor_in((uint8_t *)work, key, 1, nonce, data, n);
    return ok;
}

uint8_t aead_open(const uint8_t key[AEAD_KEY_LEN], const uint8_t nonce[AEAD_NONCE_LEN],
                  const uint8_t *aad, uint16_t aad_len, uint8_t *data, uint16_t n,
                  const uint8_t tag[AEAD_TAG_LEN])
{
    poly1305 work;
    return aead_open_in(&work, key, nonce, aad, aad_len, data, n, tag);
}

void aead_mac_begin(poly1305 *mac, const uint8_t key[AEAD_KEY_LEN],
                    const uint8_t nonce[AEAD_NONCE_LEN])
{
    mac_key(mac, key, nonce);
}

void aead_mac_end(poly1305 *mac, uint16_t aad_len, uint8_t tag[AEAD_TAG_LEN])
{
    poly1305_pad16(mac);       /* the empty ciphertext adds nothing, not even padding */
    poly1305_lengths(mac, aad_len, 0);
    poly1305_finish(mac, tag);
}
