/* crypto_host.c — crypto_cmd over stdin/stdout on the host, one request after another. */
#include <stdio.h>

#include "crypto_cmd.h"

static uint32_t no_clock(void) { return 0; }

int main(void)
{
    static uint8_t body[CRYPTO_CMD_MAX], out[CRYPTO_CMD_MAX + 32];
    int op;
    while ((op = getchar()) != EOF) {
        int lo = getchar(), hi = getchar();
        uint16_t len, n;
        uint8_t op_out, hdr[3], tail[4] = {0, 0, 0, 0};
        uint32_t cycles;
        if (lo == EOF || hi == EOF) return 2;
        len = (uint16_t)(lo | (hi << 8));
        if (len > CRYPTO_CMD_MAX || fread(body, 1, len, stdin) != len) return 2;
        n = crypto_cmd((uint8_t)op, body, len, out, &op_out, no_clock, &cycles);
        hdr[0] = op_out; hdr[1] = (uint8_t)n; hdr[2] = (uint8_t)(n >> 8);
        fwrite(hdr, 1, 3, stdout);
        fwrite(out, 1, n, stdout);
        fwrite(tail, 1, 4, stdout);
    }
    return 0;
}
