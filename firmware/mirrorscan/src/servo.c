/* servo.c — see servo.h. */
#include "servo.h"

#include "board.h"

#ifdef __AVR__
#include <avr/io.h>
#include <util/atomic.h>
#endif

uint16_t servo_pulse_for_alpha(int16_t alpha_cdeg)
{
    int32_t us = SERVO_US_AT_ALPHA0 + (int32_t)alpha_cdeg * SERVO_US_PER_DEG / 100;
    if (us < SERVO_US_MIN) us = SERVO_US_MIN;
    if (us > SERVO_US_MAX) us = SERVO_US_MAX;
    return (uint16_t)us;
}

int16_t servo_alpha_for_pulse(uint16_t pulse_us)
{
    return (int16_t)(((int32_t)pulse_us - SERVO_US_AT_ALPHA0) * 100 / SERVO_US_PER_DEG);
}

#ifdef __AVR__

#define TICKS_PER_US 2u   /* 16 MHz / 8 */

void servo_write_us(uint16_t pulse_us)
{
    if (pulse_us < SERVO_US_MIN) pulse_us = SERVO_US_MIN;
    if (pulse_us > SERVO_US_MAX) pulse_us = SERVO_US_MAX;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {   /* 16-bit write through the TEMP register */
        OCR1A = (uint16_t)(pulse_us * TICKS_PER_US);
    }
}

void servo_init(uint16_t pulse_us)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
        TCCR1B = 0;                              /* stop while configuring */
        TCCR1A = _BV(COM1A1) | _BV(WGM11);       /* non-inverting OC1A, mode 14 */
        ICR1 = (uint16_t)(SERVO_PERIOD_US * TICKS_PER_US - 1u);
        TCNT1 = 0;
    }
    servo_write_us(pulse_us);
    TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS11);  /* mode 14, clk/8 */
    DDRB |= _BV(DDB1);                           /* D9 = PB1 = OC1A: drive it now */
}

#endif /* __AVR__ */
