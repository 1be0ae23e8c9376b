/* test_motors.c — DRIVE mapping, drive watchdog, e-stop latch, dead reckoning. */
#include <math.h>
#include <stdlib.h>

#define PI_D 3.14159265358979

#include "check.h"
#include "fake_hal.h"
#include "motors.h"

static void map(int speed, int turn, int want_l, int want_r)
{
    int16_t l, r;
    motors_map((int16_t)speed, (int16_t)turn, &l, &r);
    CHECK_EQ(l, want_l);
    CHECK_EQ(r, want_r);
}

void test_motors(void)
{
    motors m;
    uint32_t t;
    int i;

    /* v = speed -+ turn * 250 / 2000; pwm = round(v * 255 / 500) */
    map(0, 0, 0, 0);
    map(500, 0, 255, 255);
    map(-500, 0, -255, -255);
    map(250, 0, 128, 128);           /* 127.5 rounds away from zero */
    map(100, 0, 51, 51);
    map(-350, 1200, -255, -102);     /* left -500, right -200 */
    map(0, 2000, -128, 128);         /* spin in place: wheels +-250 mm/s */
    map(1000, 0, 255, 255);          /* speed clamped to MAX_SPEED_MM_S */
    map(0, 30000, -128, 128);        /* turn clamped to MAX_TURN_MRAD_S */
    map(-32768, -32768, -128, -255);  /* -500 and -2000: wheels -250, -750 */

    /* watchdog: a DRIVE is in force for 500 ms, the timeout is reported once */
    fake_reset();
    motors_init(&m, 0);
    motors_drive(&m, 300, 0, 100);
    CHECK_EQ(fake.motor_left, 153);
    CHECK(m.enabled);
    CHECK_EQ(motors_poll(&m, 599), 0);
    CHECK_EQ(fake.motor_left, 153);
    CHECK_EQ(motors_poll(&m, 600), 1);
    CHECK_EQ(fake.motor_left, 0);
    CHECK_EQ(fake.motor_right, 0);
    CHECK(!m.enabled);
    CHECK_EQ(motors_poll(&m, 700), 0);
    CHECK_EQ(motors_poll(&m, 5000), 0);

    /* a fresh DRIVE extends it */
    motors_drive(&m, 100, 0, 6000);
    motors_drive(&m, 100, 0, 6400);
    CHECK_EQ(motors_poll(&m, 6899), 0);
    CHECK_EQ(fake.motor_left, 51);
    CHECK_EQ(motors_poll(&m, 6900), 1);

    /* e-stop: motors off at once, DRIVE ignored until released, no timeout report */
    motors_drive(&m, 500, 0, 7000);
    motors_estop(&m, 1);
    CHECK_EQ(fake.motor_left, 0);
    CHECK(!m.enabled);
    motors_drive(&m, 500, 0, 7010);
    CHECK_EQ(fake.motor_left, 0);
    CHECK_EQ(motors_poll(&m, 8000), 0);
    motors_estop(&m, 0);
    motors_drive(&m, 500, 0, 8010);
    CHECK_EQ(fake.motor_left, 255);

    /* dead reckoning: 400 ms straight at full speed = 200 mm */
    motors_init(&m, 0);
    for (t = 0; t <= 400; t++) {
        if (t % 100 == 0 && t < 400)
            motors_drive(&m, 500, 0, t);
        motors_poll(&m, t);
    }
    CHECK(fabsf(m.x_mm - 200.0f) < 1.0f);
    CHECK(fabsf(m.y_mm) < 0.1f);
    CHECK_EQ(motors_heading_mrad(&m), 0);

    /* spin in place for 1 s: wheels +-128 PWM = +-251 mm/s, omega = 2.008 rad/s */
    motors_init(&m, 0);
    for (t = 0; t <= 1000; t++) {
        if (t % 100 == 0 && t < 1000)
            motors_drive(&m, 0, 2000, t);
        motors_poll(&m, t);
    }
    CHECK(fabsf(m.x_mm) < 0.5f && fabsf(m.y_mm) < 0.5f);
    CHECK(abs(motors_heading_mrad(&m) - 2008) <= 3);

    /* heading wraps into +-pi */
    for (i = 0; i < 3; i++) {
        uint32_t t0 = 1001 + (uint32_t)i * 1000;
        for (t = t0; t <= t0 + 1000; t++) {
            if ((t - t0) % 100 == 0 && t < t0 + 1000)
                motors_drive(&m, 0, 2000, t);
            motors_poll(&m, t);
        }
    }
    CHECK(motors_heading_mrad(&m) <= 3142 && motors_heading_mrad(&m) >= -3142);
    CHECK(abs(motors_heading_mrad(&m) - (int)lround(remainder(4 * 2.008, 2 * PI_D) * 1000)) <= 15);
}
