/* motors.h — differential drive: DRIVE mapping, the 500 ms drive watchdog, the e-stop
 * latch, and odometry dead-reckoned from the PWM actually driven (the Uno has no
 * encoders; the ODOMETRY message says where the robot would be if the wheels did
 * exactly what they were told).
 *
 *   speed, turn clamped to +-MAX_SPEED_MM_S, +-MAX_TURN_MRAD_S, then
 *   v_left = speed - turn * track / 2000, v_right = speed + turn * track / 2000  (mm/s)
 *   pwm = clamp(round(v * 255 / MAX_SPEED_MM_S), -255, 255); DIR = sign, PWM = |pwm|
 */
#ifndef MIRRORSCAN_MOTORS_H
#define MIRRORSCAN_MOTORS_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    int16_t left_pwm, right_pwm;   /* as driven                              */
    uint32_t drive_ms;             /* when the DRIVE in force arrived         */
    uint8_t enabled;               /* a DRIVE is in force                     */
    uint8_t estop;                 /* latched                                 */
    /* dead reckoning */
    float x_mm, y_mm, heading_rad;
    uint32_t odo_ms;
} motors;

void motors_map(int16_t speed_mm_s, int16_t turn_mrad_s, int16_t *left_pwm, int16_t *right_pwm);
void motors_init(motors *m, uint32_t now_ms);
/* A DRIVE from the gateway; ignored while the e-stop is latched. */
void motors_drive(motors *m, int16_t speed_mm_s, int16_t turn_mrad_s, uint32_t now_ms);
void motors_estop(motors *m, uint8_t engage);
/* Watchdog and odometry; returns 1 once when a DRIVE timed out and the motors stopped. */
uint8_t motors_poll(motors *m, uint32_t now_ms);
int16_t motors_heading_mrad(const motors *m);   /* wrapped into +-pi */

#ifdef __cplusplus
}
#endif
#endif /* MIRRORSCAN_MOTORS_H */
