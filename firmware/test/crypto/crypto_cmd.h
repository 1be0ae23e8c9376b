/* crypto_cmd.h — one request/response exchange with the firmware's crypto, the same on
 * the host (crypto_host.c: stdin/stdout) and on the ATmega328P under simavr (crypto_avr.c:
 * the UART), so tests/test_crypto.py checks both against RFC 8439 and pyca cryptography.
 *
 * Request:  op u8, len u16 LE, body[len].   Response: op u8, len u16 LE, body, cycles u32
 * (cycles of the crypto call alone, counted by Timer1 on the AVR, 0 on the host).
 *   'B' key32 nonce12 counter32         -> block64              (chacha20_block)
 *   'X' key32 nonce12 counter32 data    -> data ^ keystream     (chacha20_xor)
 *   'M' key32 msg                       -> tag16                (poly1305)
 *   'K' key32 nonce12                   -> otk32                (Poly1305 key generation)
 *   'S' key32 nonce12 aadlen16 aad pt   -> ct tag16             (aead_seal)
 *   'O' key32 nonce12 aadlen16 aad ct tag16 -> ok8 data         (aead_open; data = pt or ct)
 *   'A' key32 nonce12 aad               -> tag16                (aead_mac_*, byte by byte)
 *   'E' a[n] b[n]                       -> equal8               (crypto_equal)
 * An unknown op or a short body answers op '?' with an empty body.
 */
#ifndef MIRRORSCAN_CRYPTO_CMD_H
#define MIRRORSCAN_CRYPTO_CMD_H

#include <stdint.h>

#define CRYPTO_CMD_MAX 448

typedef uint32_t (*crypto_clock_fn)(void);

/* handles body[0..len) for op; writes the response body to out, returns its length and
 * the op to answer with in *op_out */
uint16_t crypto_cmd(uint8_t op, uint8_t *body, uint16_t len, uint8_t *out, uint8_t *op_out,
                    crypto_clock_fn clock, uint32_t *cycles);

#endif
