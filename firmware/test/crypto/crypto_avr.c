/* crypto_avr.c — crypto_cmd on the ATmega328P: requests arrive on the UART (polled,
 * 115200 8N1), the answer goes back on it with the cycles Timer1 counted for the call.
 * Built by `make -C firmware crypto-avr`, run by tests/test_crypto.py on simavr. Also
 * reports the deepest stack seen: response op 'W' (body: lowest SP, u16) for request 'W'.
 */
#include <avr/interrupt.h>
#include <avr/io.h>

#include "crypto_cmd.h"

static volatile uint16_t overflows;

ISR(TIMER1_OVF_vect) { overflows++; }

static uint32_t cycles_now(void)
{
    uint16_t hi, lo;
    uint8_t sreg = SREG;
    cli();
    lo = TCNT1;
    hi = overflows;
    if ((TIFR1 & _BV(TOV1)) && lo < 0x8000) hi++;     /* overflow not serviced yet */
    SREG = sreg;
    return ((uint32_t)hi << 16) | lo;
}

static uint8_t rx(void)
{
    while (!(UCSR0A & _BV(RXC0)))
        ;
    return UDR0;
}

static void tx(uint8_t b)
{
    while (!(UCSR0A & _BV(UDRE0)))
        ;
    UDR0 = b;
}

extern uint8_t __heap_start;

/* paint the free RAM between the data and the stack: the lowest unpainted byte is the
 * deepest the stack has been */
static void paint_stack(void)
{
    uint8_t *p = &__heap_start;
    uint8_t *sp = (uint8_t *)SP;
    while (p < sp - 16)
        *p++ = 0xA5;
}

static uint16_t deepest(void)
{
    const uint8_t *p = &__heap_start;
    while (*p == 0xA5 && p < (const uint8_t *)RAMEND)
        p++;
    return (uint16_t)(uintptr_t)p;
}

static uint8_t body[CRYPTO_CMD_MAX], out[CRYPTO_CMD_MAX + 32];

int main(void)
{
    UCSR0A = _BV(U2X0);
    UBRR0 = 16;                        /* 115200 at 16 MHz with U2X (2.1 % off, as the core) */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    TCCR1A = 0;
    TCCR1B = _BV(CS10);                /* clk/1: one tick per cycle */
    TIMSK1 = _BV(TOIE1);
    sei();
    paint_stack();
    tx('R');                           /* ready */
    for (;;) {
        uint8_t op = rx(), op_out;
        uint16_t len = rx(), i, n;
        uint32_t cycles;
        len |= (uint16_t)rx() << 8;
        if (len > CRYPTO_CMD_MAX) len = CRYPTO_CMD_MAX;   /* a broken request: answer '?' */
        for (i = 0; i < len; i++)
            body[i] = rx();
        if (op == 'W') {
            uint16_t d = deepest();
            out[0] = (uint8_t)d; out[1] = (uint8_t)(d >> 8);
            n = 2; op_out = 'W'; cycles = 0;
        } else {
            n = crypto_cmd(op, body, len, out, &op_out, cycles_now, &cycles);
        }
        tx(op_out); tx((uint8_t)n); tx((uint8_t)(n >> 8));
        for (i = 0; i < n; i++)
            tx(out[i]);
        for (i = 0; i < 4; i++)
            tx((uint8_t)(cycles >> (8 * i)));
    }
}
