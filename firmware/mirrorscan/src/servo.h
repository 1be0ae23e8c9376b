/* servo.h — the mirror servo: tilt <-> pulse mapping (portable) and the Timer1 driver
 * (AVR only). No Servo library exists on this system; Timer1 runs in fast PWM mode 14
 * (TOP = ICR1) with prescaler 8, so one tick is 0.5 us and a 50 Hz frame is 40000 ticks;
 * OC1A (D9) goes high at BOTTOM and low at OCR1A. OCR1A is double-buffered by the
 * hardware, so a new pulse never produces a runt.
 *
 *   pulse_us = SERVO_US_AT_ALPHA0 + alpha_cdeg * SERVO_US_PER_DEG / 100,
 *   clamped into SERVO_US_MIN .. SERVO_US_MAX.
 */
#ifndef MIRRORSCAN_SERVO_H
#define MIRRORSCAN_SERVO_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

uint16_t servo_pulse_for_alpha(int16_t alpha_cdeg);
int16_t servo_alpha_for_pulse(uint16_t pulse_us);

#ifdef __AVR__
void servo_init(uint16_t pulse_us);   /* starts the 50 Hz output on D9 */
void servo_write_us(uint16_t pulse_us);
#endif

#ifdef __cplusplus
}
#endif
#endif /* MIRRORSCAN_SERVO_H */
