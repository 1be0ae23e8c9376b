/* commands.h — what a good downlink frame asks the robot to do.
 *
 * command_parse() checks type and length (docs/protocol.md §1 step 4) and unpacks the
 * payload; it never acts. The app applies the result (config, drive, e-stop, ...).
 * A well-formed robot->gateway message sent to the robot is rejected as UNKNOWN_TYPE
 * (it is not a command); a known type with the wrong length as BAD_LENGTH.
 */
#ifndef MIRRORSCAN_COMMANDS_H
#define MIRRORSCAN_COMMANDS_H

#include <stdint.h>

#include "config.h"
#include "wire.h"

#ifdef __cplusplus
extern "C" {
#endif

enum {
    CMD_HEARTBEAT,    /* gateway alive (keeps the link, never the motors)  */
    CMD_ERROR,        /* the gateway reports an error: counted, no action  */
    CMD_CONFIG_SET,
    CMD_DRIVE,
    CMD_ESTOP,
    CMD_REQUEST,
    CMD_REJECTED,     /* unknown type / bad length: error_code, error_detail */
    CMD_SECURE        /* a SECURE frame: this firmware has no key, skipped   */
};

typedef struct {
    uint8_t kind;
    uint8_t error_code;       /* CMD_REJECTED: ERR_UNKNOWN_TYPE or ERR_BAD_LENGTH */
    uint16_t error_detail;    /* the frame's type                                */
    union {
        struct { uint8_t id; scan_config config; } config_set;
        struct { int16_t speed_mm_s; int16_t turn_mrad_s; uint8_t mode; } drive;
        uint8_t estop_engage; /* nonzero engages (fail safe)                     */
        uint8_t request_what; /* a robot->gateway type                           */
    } u;
} command;

void command_parse(const wire_frame *f, command *out);

#ifdef __cplusplus
}
#endif
#endif /* MIRRORSCAN_COMMANDS_H */
