/* commands.c — see commands.h. */
#include "commands.h"

static uint8_t expected_length(uint8_t type, uint8_t *kind)
{
    switch (type) {
    case MSG_HEARTBEAT:  *kind = CMD_HEARTBEAT;  return LEN_HEARTBEAT;
    case MSG_ERROR:      *kind = CMD_ERROR;      return LEN_ERROR;
    case MSG_CONFIG_SET: *kind = CMD_CONFIG_SET; return LEN_CONFIG_SET;
    case MSG_DRIVE:      *kind = CMD_DRIVE;      return LEN_DRIVE;
    case MSG_ESTOP:      *kind = CMD_ESTOP;      return LEN_ESTOP;
    case MSG_REQUEST:    *kind = CMD_REQUEST;    return LEN_REQUEST;
    default:             *kind = CMD_REJECTED;   return 0;
    }
}

void command_parse(const wire_frame *f, command *out)
{
    const uint8_t *p = f->payload;
    uint8_t kind;
    uint8_t want = expected_length(f->type, &kind);

    out->error_code = 0;
    out->error_detail = f->type;
    if (kind == CMD_REJECTED) {
        out->kind = CMD_REJECTED;
        out->error_code = ERR_UNKNOWN_TYPE;
        return;
    }
    if (f->len != want) {
        out->kind = CMD_REJECTED;
        out->error_code = ERR_BAD_LENGTH;
        return;
    }
    out->kind = kind;
    switch (kind) {
    case CMD_CONFIG_SET:
        out->u.config_set.id = p[0];
        config_unpack(p + 1, &out->u.config_set.config);
        break;
    case CMD_DRIVE:
        out->u.drive.speed_mm_s = wire_get_i16(p);
        out->u.drive.turn_mrad_s = wire_get_i16(p + 2);
        out->u.drive.mode = p[4];
        break;
    case CMD_ESTOP:
        out->u.estop_engage = p[0];
        break;
    case CMD_REQUEST:
        out->u.request_what = p[0];
        break;
    default:
        break;
    }
}
