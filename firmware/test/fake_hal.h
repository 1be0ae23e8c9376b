/* fake_hal.h — hal.h for the host: byte queues and recorders instead of pins. */
#ifndef MIRRORSCAN_FAKE_HAL_H
#define MIRRORSCAN_FAKE_HAL_H

#include <stdint.h>

#define FAKE_LINK_CAP 65536
#define FAKE_RX_CAP 65536

typedef struct {
    /* uplink (UART TX): everything the robot sent */
    uint8_t link[FAKE_LINK_CAP];
    uint32_t link_n;
    uint8_t link_room;            /* what hal_link_tx_free() reports; put() uses it up */
    uint32_t link_overflows;      /* puts beyond link_room: must stay 0 */
    /* UART RX (A1 -> robot) and SoftwareSerial RX (gateway -> robot) */
    uint8_t lidar_rx[FAKE_RX_CAP];
    uint32_t lidar_rx_head, lidar_rx_n;
    uint8_t gw_rx[FAKE_RX_CAP];
    uint32_t gw_rx_head, gw_rx_n;
    uint16_t lidar_overruns;
    /* requests the robot sent to the A1 */
    uint8_t lidar_tx[256];
    uint32_t lidar_tx_n;
    /* outputs */
    uint16_t servo_us;
    uint32_t servo_writes;
    int16_t motor_left, motor_right;
    uint8_t lidar_motor, led;
    uint16_t battery_mv;
    uint8_t eeprom[1024];         /* fake_reset() leaves it blank (0xFF) */
    uint32_t eeprom_writes;       /* bytes actually changed */
} fake_hal_state;

extern fake_hal_state fake;

void fake_reset(void);
void fake_lidar_bytes(const uint8_t *p, uint32_t n);
void fake_gateway_bytes(const uint8_t *p, uint32_t n);

#endif
