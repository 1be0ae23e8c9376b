/* motors.c — see motors.h. */
#include "motors.h"

#include <math.h>

#include "board.h"
#include "hal.h"

#define PI_F 3.14159265f

static int32_t clamp32(int32_t v, int32_t limit)
{
    return v > limit ? limit : (v < -limit ? -limit : v);
}

/* v * 255 / MAX_SPEED, rounded to nearest (halves away from zero), clamped to +-255 */
static int16_t to_pwm(int32_t v_mm_s)
{
    int32_t scaled = v_mm_s * MOTOR_PWM_MAX;
    int32_t pwm = (scaled >= 0 ? scaled + MAX_SPEED_MM_S / 2 : scaled - MAX_SPEED_MM_S / 2) / MAX_SPEED_MM_S;
    if (pwm > MOTOR_PWM_MAX) pwm = MOTOR_PWM_MAX;
    if (pwm < -MOTOR_PWM_MAX) pwm = -MOTOR_PWM_MAX;
    return (int16_t)pwm;
}

void motors_map(int16_t speed_mm_s, int16_t turn_mrad_s, int16_t *left_pwm, int16_t *right_pwm)
{
    int32_t speed = clamp32(speed_mm_s, MAX_SPEED_MM_S);
    int32_t half = clamp32(turn_mrad_s, MAX_TURN_MRAD_S) * WHEEL_TRACK_MM / 2000;
    *left_pwm = to_pwm(speed - half);
    *right_pwm = to_pwm(speed + half);
}

static void output(motors *m, int16_t left, int16_t right)
{
    m->left_pwm = left;
    m->right_pwm = right;
    hal_motors_write(left, right);
}

void motors_init(motors *m, uint32_t now_ms)
{
    m->enabled = 0;
    m->estop = 0;
    m->drive_ms = now_ms;
    m->x_mm = m->y_mm = m->heading_rad = 0.0f;
    m->odo_ms = now_ms;
    output(m, 0, 0);
}

void motors_drive(motors *m, int16_t speed_mm_s, int16_t turn_mrad_s, uint32_t now_ms)
{
    int16_t l, r;
    if (m->estop)
        return;
    motors_map(speed_mm_s, turn_mrad_s, &l, &r);
    m->drive_ms = now_ms;
    m->enabled = 1;
    output(m, l, r);
}

void motors_estop(motors *m, uint8_t engage)
{
    m->estop = engage ? 1 : 0;
    if (m->estop) {
        m->enabled = 0;        /* no DRIVE_TIMEOUT report for a deliberate stop */
        output(m, 0, 0);
    }
}

static void integrate(motors *m, uint32_t dt_ms)
{
    float dt = (float)dt_ms * 0.001f;
    float vl = (float)m->left_pwm * (MAX_SPEED_MM_S / (float)MOTOR_PWM_MAX);
    float vr = (float)m->right_pwm * (MAX_SPEED_MM_S / (float)MOTOR_PWM_MAX);
    float v = 0.5f * (vl + vr);
    float w = (vr - vl) / (float)WHEEL_TRACK_MM;
    float mid = m->heading_rad + 0.5f * w * dt;     /* midpoint rule */
    m->x_mm += v * dt * cosf(mid);
    m->y_mm += v * dt * sinf(mid);
    m->heading_rad += w * dt;
    if (m->heading_rad > PI_F) m->heading_rad -= 2.0f * PI_F;
    if (m->heading_rad <= -PI_F) m->heading_rad += 2.0f * PI_F;
}

uint8_t motors_poll(motors *m, uint32_t now_ms)
{
    uint8_t timed_out = 0;
    if (now_ms - m->odo_ms > 1000u)   /* the loop stalled: do not replay a second of steps */
        m->odo_ms = now_ms - ODOMETRY_STEP_MS;
    while (now_ms - m->odo_ms >= ODOMETRY_STEP_MS) {
        m->odo_ms += ODOMETRY_STEP_MS;
        if (m->left_pwm || m->right_pwm)
            integrate(m, ODOMETRY_STEP_MS);
    }
    if (m->enabled && now_ms - m->drive_ms >= DRIVE_TIMEOUT_MS) {
        m->enabled = 0;
        output(m, 0, 0);
        timed_out = 1;
    }
    return timed_out;
}

int16_t motors_heading_mrad(const motors *m)
{
    return (int16_t)lroundf(m->heading_rad * 1000.0f);
}
