/* hal.h — the few hardware operations the portable logic needs.
 *
 * hal_avr.cpp implements them on the Uno (own USART0 driver, own soft UART on D2/D3,
 * Timer1 servo, analogWrite motors, ADC); the host unit tests link a fake
 * (firmware/test/fake_hal.c). Nothing else in src/ touches a register.
 */
#ifndef MIRRORSCAN_HAL_H
#define MIRRORSCAN_HAL_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

void hal_init(void);
uint8_t hal_reset_flags(void);           /* MCUSR as found at boot           */
void hal_watchdog_kick(void);

/* UART: RX <- A1, TX -> HC-05 */
int16_t hal_lidar_read(void);            /* next byte, or -1                 */
uint16_t hal_lidar_overruns(void);       /* bytes the UART/ring lost (total) */
uint8_t hal_link_tx_free(void);          /* bytes hal_link_put() takes now   */
void hal_link_put(uint8_t byte);

/* soft UART: RX <- HC-05 (commands), TX -> A1 (requests) */
int16_t hal_gateway_read(void);          /* next byte, or -1                 */
void hal_lidar_send(const uint8_t *bytes, uint8_t n);
void hal_lidar_motor(uint8_t on);

void hal_servo_write_us(uint16_t pulse_us);
void hal_motors_write(int16_t left_pwm, int16_t right_pwm);  /* -255..255 */
uint16_t hal_battery_mv(void);
void hal_status_led(uint8_t on);

/* EEPROM (1 KB): the link key and the boot counter (secure.h) */
uint8_t hal_eeprom_read(uint16_t addr);
void hal_eeprom_write(uint16_t addr, uint8_t value);   /* skipped if unchanged */

#ifdef __cplusplus
}
#endif
#endif /* MIRRORSCAN_HAL_H */
