/* hal_avr.cpp — hal.h on the Uno (see board.h for the pins). Compiled only for the AVR.
 *
 * Watchdog: the MCU's WDT runs with a 500 ms timeout and is kicked once per main-loop
 * pass, so a hung loop resets the board; MCUSR (why we booted) is captured before the
 * core's init() and reported as ERROR RESET. After a watchdog reset the WDT stays
 * enabled with its shortest timeout, so it is switched off first thing in .init3.
 */
#ifdef __AVR__
#include <Arduino.h>
#include <avr/eeprom.h>
#include <avr/wdt.h>

#include "board.h"
#include "hal.h"
#include "servo.h"
#include "softuart.h"
#include "uart.h"

static uint8_t mcusr_at_boot __attribute__((section(".noinit")));

extern "C" void capture_reset_flags(void) __attribute__((naked, used, section(".init3")));
extern "C" void capture_reset_flags(void)
{
    mcusr_at_boot = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

void hal_init(void)
{
    pinMode(PIN_LIDAR_MOTOR, OUTPUT);
    pinMode(PIN_MOTOR_L_DIR, OUTPUT);
    pinMode(PIN_MOTOR_R_DIR, OUTPUT);
    pinMode(PIN_MOTOR_L_PWM, OUTPUT);
    pinMode(PIN_MOTOR_R_PWM, OUTPUT);
    pinMode(PIN_STATUS_LED, OUTPUT);
    hal_motors_write(0, 0);
    uart_init(LINK_BAUD);
    softuart_init();               /* D2 <- HC-05, D3 -> A1 */
    servo_init(servo_pulse_for_alpha(DEFAULT_ALPHA_MIN_CDEG));
    wdt_enable(WDTO_500MS);
}

uint8_t hal_reset_flags(void) { return mcusr_at_boot; }
void hal_watchdog_kick(void) { wdt_reset(); }

int16_t hal_lidar_read(void) { return uart_read(); }
uint16_t hal_lidar_overruns(void) { return uart_rx_lost(); }
uint8_t hal_link_tx_free(void) { return uart_tx_free(); }
void hal_link_put(uint8_t byte) { uart_put(byte); }

int16_t hal_gateway_read(void) { return softuart_read(); }

void hal_lidar_send(const uint8_t *bytes, uint8_t n)
{
    softuart_write(bytes, n);      /* ~87 us per byte with interrupts off */
}

void hal_lidar_motor(uint8_t on) { digitalWrite(PIN_LIDAR_MOTOR, on ? HIGH : LOW); }

void hal_servo_write_us(uint16_t pulse_us) { servo_write_us(pulse_us); }

/* Pins on PORTB (D8 DIR, D13 LED) are written only when they change: each write of
 * PORTB also glitches D9 in simavr, whose timer output does not update PORTB. */
static uint8_t dir_bits = 0xFF, led_state = 0;   /* pins come out of reset LOW */

void hal_motors_write(int16_t left_pwm, int16_t right_pwm)
{
    uint8_t dirs = (uint8_t)((left_pwm >= 0 ? 1u : 0u) | (right_pwm >= 0 ? 2u : 0u));
    if (dirs != dir_bits) {
        dir_bits = dirs;
        digitalWrite(PIN_MOTOR_L_DIR, (dirs & 1u) ? HIGH : LOW);
        digitalWrite(PIN_MOTOR_R_DIR, (dirs & 2u) ? HIGH : LOW);
    }
    analogWrite(PIN_MOTOR_L_PWM, left_pwm >= 0 ? left_pwm : -left_pwm);
    analogWrite(PIN_MOTOR_R_PWM, right_pwm >= 0 ? right_pwm : -right_pwm);
}

uint16_t hal_battery_mv(void)
{
    uint32_t adc = (uint32_t)analogRead(PIN_BATTERY);
    return (uint16_t)(adc * ADC_REF_MV * BATTERY_DIVIDER / ADC_FULL_SCALE);
}

void hal_status_led(uint8_t on)
{
    on = on ? 1 : 0;
    if (on != led_state) {
        led_state = on;
        digitalWrite(PIN_STATUS_LED, on ? HIGH : LOW);
    }
}
uint8_t hal_eeprom_read(uint16_t addr) { return eeprom_read_byte((const uint8_t *)addr); }

/* eeprom_update_byte writes only a changed byte; each write blocks ~3.4 ms */
void hal_eeprom_write(uint16_t addr, uint8_t value) { eeprom_update_byte((uint8_t *)addr, value); }
#endif /* __AVR__ */
