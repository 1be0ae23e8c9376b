/* config.c — see config.h. */
#include "config.h"

#include "board.h"
#include "wire.h"

void config_defaults(scan_config *c)
{
    c->beta_min_cdeg = DEFAULT_BETA_MIN_CDEG;
    c->beta_max_cdeg = DEFAULT_BETA_MAX_CDEG;
    c->alpha_min_cdeg = DEFAULT_ALPHA_MIN_CDEG;
    c->alpha_max_cdeg = DEFAULT_ALPHA_MAX_CDEG;
    c->alpha_step_cdeg = DEFAULT_ALPHA_STEP_CDEG;
    c->settle_ms = DEFAULT_SETTLE_MS;
    c->order = DEFAULT_ORDER;
    c->planar_every = DEFAULT_PLANAR_EVERY;
}

static int16_t clamp16(int16_t v, int16_t lo, int16_t hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

/* Nearest whole degree, halves up (the servo's precision). v >= 0. */
static int32_t whole_degrees(int32_t cdeg)
{
    return (cdeg + 50) / 100 * 100;
}

uint8_t config_clamp(const scan_config *req, scan_config *out)
{
    uint8_t clamped = 0;
    int16_t t;
    int32_t step;

    out->beta_min_cdeg = clamp16(req->beta_min_cdeg, -MIRROR_HALF_WIDTH_CDEG, MIRROR_HALF_WIDTH_CDEG);
    out->beta_max_cdeg = clamp16(req->beta_max_cdeg, -MIRROR_HALF_WIDTH_CDEG, MIRROR_HALF_WIDTH_CDEG);
    if (out->beta_min_cdeg > out->beta_max_cdeg) {
        t = out->beta_min_cdeg;
        out->beta_min_cdeg = out->beta_max_cdeg;
        out->beta_max_cdeg = t;
    }

    out->alpha_min_cdeg = (int16_t)whole_degrees(
        clamp16(req->alpha_min_cdeg, ALPHA_LIMIT_MIN_CDEG, ALPHA_LIMIT_MAX_CDEG));
    out->alpha_max_cdeg = (int16_t)whole_degrees(
        clamp16(req->alpha_max_cdeg, ALPHA_LIMIT_MIN_CDEG, ALPHA_LIMIT_MAX_CDEG));
    if (out->alpha_max_cdeg < out->alpha_min_cdeg) {
        t = out->alpha_min_cdeg;
        out->alpha_min_cdeg = out->alpha_max_cdeg;
        out->alpha_max_cdeg = t;
    }

    step = whole_degrees(req->alpha_step_cdeg);
    out->alpha_step_cdeg = (uint16_t)(step < ALPHA_STEP_MIN_CDEG ? ALPHA_STEP_MIN_CDEG : step);
    out->settle_ms = req->settle_ms > SETTLE_MAX_MS ? SETTLE_MAX_MS : req->settle_ms;
    out->order = req->order <= 2 ? req->order : 0;
    out->planar_every = req->planar_every;

    if (out->beta_min_cdeg != req->beta_min_cdeg) clamped |= CLAMPED_BETA_MIN;
    if (out->beta_max_cdeg != req->beta_max_cdeg) clamped |= CLAMPED_BETA_MAX;
    if (out->alpha_min_cdeg != req->alpha_min_cdeg) clamped |= CLAMPED_ALPHA_MIN;
    if (out->alpha_max_cdeg != req->alpha_max_cdeg) clamped |= CLAMPED_ALPHA_MAX;
    if (out->alpha_step_cdeg != req->alpha_step_cdeg) clamped |= CLAMPED_ALPHA_STEP;
    if (out->settle_ms != req->settle_ms) clamped |= CLAMPED_SETTLE;
    if (out->order != req->order) clamped |= CLAMPED_ORDER;
    return clamped;                       /* planar_every is taken as is */
}

void config_unpack(const uint8_t *b, scan_config *c)
{
    c->beta_min_cdeg = wire_get_i16(b + 0);
    c->beta_max_cdeg = wire_get_i16(b + 2);
    c->alpha_min_cdeg = wire_get_i16(b + 4);
    c->alpha_max_cdeg = wire_get_i16(b + 6);
    c->alpha_step_cdeg = wire_get_u16(b + 8);
    c->settle_ms = wire_get_u16(b + 10);
    c->order = b[12];
    c->planar_every = b[13];
}

static void put16(uint8_t *b, uint16_t v)
{
    b[0] = (uint8_t)v;
    b[1] = (uint8_t)(v >> 8);
}

void config_pack(const scan_config *c, uint8_t *b)
{
    put16(b + 0, (uint16_t)c->beta_min_cdeg);
    put16(b + 2, (uint16_t)c->beta_max_cdeg);
    put16(b + 4, (uint16_t)c->alpha_min_cdeg);
    put16(b + 6, (uint16_t)c->alpha_max_cdeg);
    put16(b + 8, c->alpha_step_cdeg);
    put16(b + 10, c->settle_ms);
    b[12] = c->order;
    b[13] = c->planar_every;
}
