/* board.h — every board setting of the mirrorscan robot in one place.
 *
 * Pins are the reference wiring (firmware/README.md has the table); the protocol
 * constants are the ones docs/protocol.md names, mirrored by the virtual robot
 * (backend/sim/firmware_model.py). Change the hardware here and nowhere else.
 */
#ifndef MIRRORSCAN_BOARD_H
#define MIRRORSCAN_BOARD_H

/* ---- MCU and links ------------------------------------------------------ */
#ifndef F_CPU
#define F_CPU 16000000UL
#endif
#define LINK_BAUD 115200UL           /* one UART: A1 (RX) and HC-05 (TX) share it */

/* ---- pins (Arduino numbering) ------------------------------------------- */
#define PIN_LIDAR_RX      0   /* UART RX  <- RPLIDAR A1 TX                    */
#define PIN_GATEWAY_TX    1   /* UART TX  -> HC-05 RXD                        */
#define PIN_GATEWAY_RX    2   /* soft UART RX (INT0) <- HC-05 TXD (commands)  */
#define PIN_LIDAR_TX      3   /* soft UART TX -> A1 RX (requests)             */
#define PIN_LIDAR_MOTOR   4   /* A1 MOTOCTL, HIGH = motor spins               */
#define PIN_MOTOR_L_PWM   5   /* analogWrite 0..255 (Timer0, OC0B)            */
#define PIN_MOTOR_R_PWM   6   /* analogWrite 0..255 (Timer0, OC0A)            */
#define PIN_MOTOR_L_DIR   7   /* HIGH = forward                               */
#define PIN_MOTOR_R_DIR   8   /* HIGH = forward                               */
#define PIN_SERVO         9   /* OC1A, Timer1 PWM 50 Hz                       */
#define PIN_STATUS_LED   13
#define PIN_BATTERY      A0   /* divider 20k/10k                              */

/* ---- mirror servo ------------------------------------------------------- */
#define SERVO_US_AT_ALPHA0   1000  /* pulse at mirror tilt 0                  */
#define SERVO_US_PER_DEG       10  /* pulse per degree of tilt                */
#define SERVO_US_MIN          544  /* valid pulse limits of the servo         */
#define SERVO_US_MAX         2400
#define SERVO_PERIOD_US     20000  /* 50 Hz                                   */

/* ---- mirror geometry and config limits (docs/protocol.md §3) ----------- */
#define MIRROR_HALF_WIDTH_CDEG 2500  /* |beta| the mirror covers              */
#define MIRROR_AZIMUTH_Q6         0  /* beta = A1 angle - azimuth, (-180,180] */
#define ALPHA_LIMIT_MIN_CDEG      0
#define ALPHA_LIMIT_MAX_CDEG   3000
#define ALPHA_STEP_MIN_CDEG     100  /* the servo's precision: 1 degree       */
#define SETTLE_MAX_MS          1000

/* boot defaults of the config block */
#define DEFAULT_BETA_MIN_CDEG  (-2000)
#define DEFAULT_BETA_MAX_CDEG    2000
#define DEFAULT_ALPHA_MIN_CDEG      0
#define DEFAULT_ALPHA_MAX_CDEG   2000
#define DEFAULT_ALPHA_STEP_CDEG   100
#define DEFAULT_SETTLE_MS          20
#define DEFAULT_ORDER               2  /* interlaced */
#define DEFAULT_PLANAR_EVERY        1

/* ---- timing (ms) -------------------------------------------------------- */
#define DRIVE_TIMEOUT_MS        500  /* a DRIVE is in force this long         */
#define GATEWAY_LOST_MS        1000  /* no good frame -> state bit2           */
#define HEARTBEAT_PERIOD_MS     200
#define TELEMETRY_PERIOD_MS     500
#define ODOMETRY_PERIOD_MS      100
#define ODOMETRY_STEP_MS         10  /* dead-reckoning integration step       */
#define LIDAR_STALL_MS         1000  /* no valid sample this long -> restart  */
#define LIDAR_DESCRIPTOR_MS    1000  /* SCAN answered within this, or RESET   */
#define LIDAR_STOP_WAIT_MS       10  /* after STOP (A1 needs >= 1 ms)         */
#define LIDAR_RESET_WAIT_MS     800  /* after RESET the A1 boots and prints   */

/* ---- differential drive ------------------------------------------------- */
#define MAX_SPEED_MM_S   500   /* speed at PWM 255                            */
#define MAX_TURN_MRAD_S 2000
#define WHEEL_TRACK_MM   250
#define MOTOR_PWM_MAX    255

/* ---- battery ------------------------------------------------------------ */
#define ADC_REF_MV      5000
#define ADC_FULL_SCALE  1023
#define BATTERY_DIVIDER    3   /* V_bat = V_adc * 3 (20k over 10k)            */

#endif /* MIRRORSCAN_BOARD_H */
