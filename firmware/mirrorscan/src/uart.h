/* uart.h — USART0 with interrupt-driven rings (AVR only).
 *
 * Our own driver instead of HardwareSerial: the RX ring is twice the core's 64 bytes
 * (12 ms of A1 data at 115200) and a receiver overrun is counted, so a byte lost while
 * the soft UART had interrupts off shows up in TELEMETRY.lidar_bytes_lost.
 * RX carries the A1's bytes, TX the frames for the HC-05.
 */
#ifndef MIRRORSCAN_UART_H
#define MIRRORSCAN_UART_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define UART_RX_RING 128   /* powers of two */
#define UART_TX_RING  64

void uart_init(uint32_t baud);
int16_t uart_read(void);          /* -1 if empty          */
uint16_t uart_rx_lost(void);      /* overruns + ring full */
uint8_t uart_tx_free(void);
void uart_put(uint8_t byte);      /* caller checked uart_tx_free() */

#ifdef __cplusplus
}
#endif
#endif /* MIRRORSCAN_UART_H */
