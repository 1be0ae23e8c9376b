/* softuart.h — the second serial line, bit-banged at 115200 8N1 (AVR only).
 *
 * RX on D2 (INT0, falling edge): the HC-05's commands. The bundled SoftwareSerial starts
 * sampling from a C++ interrupt whose prologue alone is longer than half a bit at
 * 115200, so any other interrupt running when a start bit arrives (the A1's UART bytes,
 * Timer0) pushes its samples off the bits: on simavr a quarter of the gateway's frames
 * arrived broken. This receiver is a few cycles from the edge to its timing loop and
 * samples each bit ~1.3 us before its centre, so it tolerates ~5.7 us of delay by
 * other interrupts (the longest here, Timer0's, takes ~5 us). It still holds interrupts
 * off for the ~72 us of a byte, like SoftwareSerial (A1 bytes wait in the UART FIFO).
 *
 * TX on D3: the A1 requests, a few bytes at boot and on recovery, sent with interrupts
 * off (~87 us a byte).
 */
#ifndef MIRRORSCAN_SOFTUART_H
#define MIRRORSCAN_SOFTUART_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* power of two. 64: receiving a byte takes ~93 % of the CPU, so a 1-2 ms step of crypto
 * stretches over a whole SECURE frame (33 B) arriving meanwhile (docs/security.md) */
#define SOFTUART_RX_RING 64

void softuart_init(void);
int16_t softuart_read(void);                      /* -1 if empty */
uint16_t softuart_rx_lost(void);                  /* ring overflows */
void softuart_write(const uint8_t *bytes, uint8_t n);

#ifdef __cplusplus
}
#endif
#endif /* MIRRORSCAN_SOFTUART_H */
