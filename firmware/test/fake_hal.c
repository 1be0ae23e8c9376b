/* fake_hal.c — see fake_hal.h. */
#include "fake_hal.h"

#include <string.h>

#include "hal.h"

fake_hal_state fake;

void fake_reset(void)
{
    memset(&fake, 0, sizeof fake);
    fake.link_room = 255;
    fake.battery_mv = 7400;
    memset(fake.eeprom, 0xFF, sizeof fake.eeprom);
}

void fake_lidar_bytes(const uint8_t *p, uint32_t n)
{
    while (n-- && fake.lidar_rx_n < FAKE_RX_CAP)
        fake.lidar_rx[fake.lidar_rx_n++] = *p++;
}

void fake_gateway_bytes(const uint8_t *p, uint32_t n)
{
    while (n-- && fake.gw_rx_n < FAKE_RX_CAP)
        fake.gw_rx[fake.gw_rx_n++] = *p++;
}

void hal_init(void) {}
uint8_t hal_reset_flags(void) { return 0x01; }
void hal_watchdog_kick(void) {}

int16_t hal_lidar_read(void)
{
    return fake.lidar_rx_head < fake.lidar_rx_n ? fake.lidar_rx[fake.lidar_rx_head++] : -1;
}

uint16_t hal_lidar_overruns(void) { return fake.lidar_overruns; }
uint8_t hal_link_tx_free(void) { return fake.link_room; }

void hal_link_put(uint8_t byte)
{
    if (fake.link_room == 0)
        fake.link_overflows++;        /* the robot wrote more than it was offered */
    else
        fake.link_room--;
    if (fake.link_n < FAKE_LINK_CAP)
        fake.link[fake.link_n++] = byte;
}

int16_t hal_gateway_read(void)
{
    return fake.gw_rx_head < fake.gw_rx_n ? fake.gw_rx[fake.gw_rx_head++] : -1;
}

void hal_lidar_send(const uint8_t *bytes, uint8_t n)
{
    while (n-- && fake.lidar_tx_n < sizeof fake.lidar_tx)
        fake.lidar_tx[fake.lidar_tx_n++] = *bytes++;
}

void hal_lidar_motor(uint8_t on) { fake.lidar_motor = on; }

void hal_servo_write_us(uint16_t pulse_us)
{
    fake.servo_us = pulse_us;
    fake.servo_writes++;
}

void hal_motors_write(int16_t left_pwm, int16_t right_pwm)
{
    fake.motor_left = left_pwm;
    fake.motor_right = right_pwm;
}

uint16_t hal_battery_mv(void) { return fake.battery_mv; }
void hal_status_led(uint8_t on) { fake.led = on; }

uint8_t hal_eeprom_read(uint16_t addr) { return fake.eeprom[addr & 1023u]; }

void hal_eeprom_write(uint16_t addr, uint8_t value)
{
    if (fake.eeprom[addr & 1023u] != value) {
        fake.eeprom[addr & 1023u] = value;
        fake.eeprom_writes++;
    }
}
