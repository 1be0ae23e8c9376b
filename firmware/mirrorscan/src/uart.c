/* uart.c — see uart.h. Compiled only for the AVR. */
#ifdef __AVR__
#include "uart.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "board.h"

static volatile uint8_t rx_buf[UART_RX_RING];
static volatile uint8_t rx_head, rx_tail;   /* head written by the ISR */
static volatile uint16_t rx_lost;
static volatile uint8_t tx_buf[UART_TX_RING];
static volatile uint8_t tx_head, tx_tail;   /* tail advanced by the ISR */

void uart_init(uint32_t baud)
{
    /* double speed: 115200 -> UBRR 16 (+2.1 %), the setting the Arduino core uses */
    uint16_t ubrr = (uint16_t)((F_CPU / 4u / baud - 1u) / 2u);
    UCSR0A = _BV(U2X0);
    UBRR0H = (uint8_t)(ubrr >> 8);
    UBRR0L = (uint8_t)ubrr;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);            /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

/* The soft UART samples the gateway's bits from its INT0 ISR, timed from the moment that
 * ISR starts: every cycle another ISR holds interrupts off shifts its samples (a bit is
 * 139 cycles at 115200). This ISR is short (~50 cycles) and runs with interrupts off:
 * letting them in (as it once did, for INT0) let the timer's ISR nest in it, and INT0 then
 * waited for the rest of that and for this ISR's tail: ~125 cycles, enough to misread a bit
 * (measured on simavr, docs/security.md "Line errors"). */
ISR(USART_RX_vect)
{
    uint8_t overrun = UCSR0A & _BV(DOR0);          /* read before UDR0 */
    uint8_t byte = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1u) & (UART_RX_RING - 1u));
    if (overrun)
        rx_lost++;
    if (next == rx_tail) {
        rx_lost++;
    } else {
        rx_buf[rx_head] = byte;
        rx_head = next;
    }
}

ISR(USART_UDRE_vect)
{
    if (tx_head == tx_tail) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)((tx_tail + 1u) & (UART_TX_RING - 1u));
}

int16_t uart_read(void)
{
    uint8_t byte;
    if (rx_head == rx_tail)
        return -1;
    byte = rx_buf[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1u) & (UART_RX_RING - 1u));
    return byte;
}

uint16_t uart_rx_lost(void)
{
    uint16_t n;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { n = rx_lost; }
    return n;
}

uint8_t uart_tx_free(void)
{
    /* one slot stays empty to tell full from empty */
    return (uint8_t)((tx_tail - tx_head - 1u) & (UART_TX_RING - 1u));
}

void uart_put(uint8_t byte)
{
    uint8_t next = (uint8_t)((tx_head + 1u) & (UART_TX_RING - 1u));
    while (next == tx_tail) {
        /* callers check uart_tx_free(); never spin with interrupts off */
    }
    tx_buf[tx_head] = byte;
    tx_head = next;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {   /* the UDRE ISR also rewrites UCSR0B */
        UCSR0B |= _BV(UDRIE0);
    }
}
#endif /* __AVR__ */
