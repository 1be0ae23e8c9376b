/* commands.c — see commands.h. */
#include "commands.h"

static uint8_t command_kind(uint8_t type)
{
    switch (type) {
    case MSG_HEARTBEAT:  return CMD_HEARTBEAT;
    case MSG_ERROR:      return CMD_ERROR;
    case MSG_CONFIG_SET: return CMD_CONFIG_SET;
    case MSG_DRIVE:      return CMD_DRIVE;
    case MSG_ESTOP:      return CMD_ESTOP;
    case MSG_REQUEST:    return CMD_REQUEST;
    default:             return CMD_REJECTED;
    }
}

void command_parse(const wire_frame *f, command *out)
{
    const uint8_t *p = f->payload;
    int8_t fits = wire_length_ok(f->type, f->len);

    out->error_code = 0;
    out->error_detail = f->type;
    if (f->secure) {
        out->kind = CMD_SECURE;
        return;
    }
    if (fits == 0) {
        out->kind = CMD_REJECTED;
        out->error_code = ERR_BAD_LENGTH;
        return;
    }
    out->kind = command_kind(f->type);
    if (fits < 0 || out->kind == CMD_REJECTED) {
        out->kind = CMD_REJECTED;
        out->error_code = ERR_UNKNOWN_TYPE;
        return;
    }
    switch (out->kind) {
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
