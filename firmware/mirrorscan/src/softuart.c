/* softuart.c — see softuart.h. Cycle counts are for 16 MHz: one bit = 138.9 cycles. */
#ifdef __AVR__
#include "softuart.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "board.h"

#if F_CPU != 16000000UL || LINK_BAUD != 115200UL
#error "softuart.c: the timing loops are counted for 16 MHz and 115200 baud"
#endif

volatile uint8_t softuart_ring[SOFTUART_RX_RING];
volatile uint8_t softuart_head;    /* written by the ISR */
volatile uint8_t softuart_tail;
volatile uint16_t softuart_lost;

void softuart_init(void)
{
    DDRD &= (uint8_t)~_BV(DDD2);
    PORTD |= _BV(PORTD2);          /* pull-up: an unplugged HC-05 reads idle */
    PORTD |= _BV(PORTD3);          /* TX idles high */
    DDRD |= _BV(DDD3);
    EICRA = (uint8_t)((EICRA & ~(_BV(ISC01) | _BV(ISC00))) | _BV(ISC01));   /* falling edge */
    EIFR = _BV(INTF0);
    EIMSK |= _BV(INT0);
}

int16_t softuart_read(void)
{
    uint8_t byte;
    if (softuart_head == softuart_tail)
        return -1;
    byte = softuart_ring[softuart_tail];
    softuart_tail = (uint8_t)((softuart_tail + 1u) & (SOFTUART_RX_RING - 1u));
    return byte;
}

uint16_t softuart_rx_lost(void)
{
    uint16_t n;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { n = softuart_lost; }
    return n;
}

/* Start bit: falling edge at t = 0; the first instruction here runs at t ~ 8 (interrupt
 * response + vector jump) plus the latency L of whatever holds interrupts off: up to ~100
 * cycles (the Arduino core's timer 0 ISR, ~93 cycles, then maybe a short cli section).
 * Bit k (139k + 139 <= t < 139k + 278) is sampled at t = 24 + 3*PRE + 133 + 138*k + L:
 * bit 0 at 166 + L, bit 7 at 1132 + L, so every sample stays inside its bit for
 * L <= 112 (docs/security.md "Line errors": with PRE 10, 21 cycles later, a timer ISR
 * right at the start bit misread a bit). Then it waits for the stop bit, so every
 * falling edge inside the byte has passed when INTF0 is cleared (and a re-entry on one
 * would find the line high and leave): the next start bit is >= 1 bit away. */
#define RX_PRE    3   /* 3*PRE cycles before the bit loop                         */
#define RX_LOOP  44   /* 3*44 + 6 = 138 cycles a bit                              */

ISR(INT0_vect, ISR_NAKED)
{
    __asm__ __volatile__(
        "push r24                \n\t"
        "in   r24, __SREG__      \n\t"
        "push r24                \n\t"
        "push r25                \n\t"
        "push r26                \n\t"
        "push r30                \n\t"
        "push r31                \n\t"
        "sbic %[pind], 2         \n\t"   /* line high again: a glitch, not a start bit */
        "rjmp 9f                 \n\t"
        "ldi  r26, %[pre]        \n\t"
        "1: dec r26              \n\t"
        "brne 1b                 \n\t"
        "ldi  r25, 8             \n\t"
        "2: ldi r26, %[loop]     \n\t"   /* one bit per pass, LSB first */
        "3: dec r26              \n\t"
        "brne 3b                 \n\t"
        "lsr  r24                \n\t"
        "sbic %[pind], 2         \n\t"   /* the sample */
        "ori  r24, 0x80          \n\t"
        "dec  r25                \n\t"
        "brne 2b                 \n\t"
        "ldi  r26, 70            \n\t"   /* wait for the stop bit (line high), <= 3 bits */
        "4: sbis %[pind], 2      \n\t"
        "rjmp 5f                 \n\t"
        "rjmp 6f                 \n\t"
        "5: dec r26              \n\t"
        "brne 4b                 \n\t"
        "6: ldi r25, %[intf]     \n\t"   /* the data bits' falling edges set INTF0: clear */
        "out  %[eifr], r25       \n\t"
        "lds  r30, %[head]       \n\t"
        "mov  r25, r30           \n\t"
        "inc  r25                \n\t"
        "andi r25, %[mask]       \n\t"
        "lds  r26, %[tail]       \n\t"
        "cp   r25, r26           \n\t"
        "breq 8f                 \n\t"
        "ldi  r31, 0             \n\t"
        "subi r30, lo8(-(%[ring]))\n\t"
        "sbci r31, hi8(-(%[ring]))\n\t"
        "st   Z, r24             \n\t"
        "sts  %[head], r25       \n\t"
        "rjmp 9f                 \n\t"
        "8: lds r30, %[lost]     \n\t"   /* ring full: count the byte */
        "lds  r31, %[lost]+1     \n\t"
        "adiw r30, 1             \n\t"
        "sts  %[lost], r30       \n\t"
        "sts  %[lost]+1, r31     \n\t"
        "9: pop r31              \n\t"
        "pop  r30                \n\t"
        "pop  r26                \n\t"
        "pop  r25                \n\t"
        "pop  r24                \n\t"
        "out  __SREG__, r24      \n\t"
        "pop  r24                \n\t"
        "reti                    \n\t"
        :
        : [pind] "I" (_SFR_IO_ADDR(PIND)), [eifr] "I" (_SFR_IO_ADDR(EIFR)),
          [intf] "M" (_BV(INTF0)), [pre] "M" (RX_PRE), [loop] "M" (RX_LOOP),
          [mask] "M" (SOFTUART_RX_RING - 1), [head] "i" (&softuart_head),
          [tail] "i" (&softuart_tail), [ring] "i" (softuart_ring), [lost] "i" (&softuart_lost));
}

/* One byte, 10 bits of 138 cycles each, interrupts off. */
static void write_byte(uint8_t byte)
{
    uint8_t sreg = SREG;
    cli();
    __asm__ __volatile__(
        "cbi  %[portd], 3        \n\t"   /* start bit */
        "ldi  r26, 45            \n\t"   /* 2 + 3*45 + 1 = 138 to the first data edge */
        "1: dec r26              \n\t"
        "brne 1b                 \n\t"
        "ldi  r25, 8             \n\t"
        "2: sbrc %[b], 0         \n\t"   /* 5 cycles either way */
        "sbi  %[portd], 3        \n\t"
        "sbrs %[b], 0            \n\t"
        "cbi  %[portd], 3        \n\t"
        "lsr  %[b]               \n\t"
        "ldi  r26, 43            \n\t"   /* 5 + 1 + 1 + 3*43 - 1 + 1 + 2 = 138 */
        "3: dec r26              \n\t"
        "brne 3b                 \n\t"
        "dec  r25                \n\t"
        "brne 2b                 \n\t"
        "nop                     \n\t"
        "sbi  %[portd], 3        \n\t"   /* stop bit */
        "ldi  r26, 46            \n\t"
        "4: dec r26              \n\t"
        "brne 4b                 \n\t"
        : [b] "+r" (byte)
        : [portd] "I" (_SFR_IO_ADDR(PORTD))
        : "r25", "r26");
    SREG = sreg;
}

void softuart_write(const uint8_t *bytes, uint8_t n)
{
    while (n--)
        write_byte(*bytes++);
}
#endif /* __AVR__ */
