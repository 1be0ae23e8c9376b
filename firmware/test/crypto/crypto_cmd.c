/* crypto_cmd.c — see crypto_cmd.h. */
#include "crypto_cmd.h"

#include <string.h>

#include "aead.h"

static uint16_t get16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static uint32_t get32(const uint8_t *p) { return get16(p) | ((uint32_t)get16(p + 2) << 16); }

uint16_t crypto_cmd(uint8_t op, uint8_t *body, uint16_t len, uint8_t *out, uint8_t *op_out,
                    crypto_clock_fn clock, uint32_t *cycles)
{
    const uint8_t *key = body, *nonce = body + 32;
    uint32_t t0;
    uint16_t n = 0, aad_len, i;
    uint8_t ok = 1;
    poly1305 mac;

    *op_out = op;
    t0 = clock();
    switch (op) {
    case 'B':
        if (len != 48) { ok = 0; break; }
        chacha20_block(key, get32(body + 44), nonce, out);
        n = 64;
        break;
    case 'X':
        if (len < 48) { ok = 0; break; }
        n = (uint16_t)(len - 48);
        memcpy(out, body + 48, n);
        t0 = clock();
        chacha20_xor(key, get32(body + 44), nonce, out, n);
        break;
    case 'M':
        if (len < 32) { ok = 0; break; }
        poly1305_init(&mac, key);
        poly1305_update(&mac, body + 32, (uint16_t)(len - 32));
        poly1305_finish(&mac, out);
        n = 16;
        break;
    case 'K':
        if (len != 44) { ok = 0; break; }
        chacha20_block(key, 0, nonce, out);
        n = 32;
        break;
    case 'S':
        if (len < 46 || (aad_len = get16(body + 44)) > len - 46) { ok = 0; break; }
        n = (uint16_t)(len - 46 - aad_len);
        memcpy(out, body + 46 + aad_len, n);
        t0 = clock();
        aead_seal(key, nonce, body + 46, aad_len, out, n, out + n);
        n = (uint16_t)(n + 16);
        break;
    case 'O':
        if (len < 62 || (aad_len = get16(body + 44)) > len - 62) { ok = 0; break; }
        n = (uint16_t)(len - 62 - aad_len);
        memcpy(out + 1, body + 46 + aad_len, n);
        t0 = clock();
        out[0] = aead_open(key, nonce, body + 46, aad_len, out + 1, n, body + 46 + aad_len + n);
        n = (uint16_t)(n + 1);
        break;
    case 'A':
        if (len < 44) { ok = 0; break; }
        aead_mac_begin(&mac, key, nonce);
        for (i = 44; i < len; i++)
            aead_mac_byte(&mac, body[i]);
        aead_mac_end(&mac, (uint16_t)(len - 44), out);
        n = 16;
        break;
    case 'E':
        if (len & 1 || len > 510) { ok = 0; break; }
        out[0] = crypto_equal(body, body + len / 2, (uint8_t)(len / 2));
        n = 1;
        break;
    default:
        ok = 0;
        break;
    }
    *cycles = clock() - t0;
    if (!ok) {
        *op_out = '?';
        *cycles = 0;
    }
    return n;
}
