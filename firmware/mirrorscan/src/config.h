/* config.h — the 14-byte scan config block (docs/protocol.md §3, CONFIG_SET/APPLIED):
 * boot defaults, the robot's clamping rules, and its little-endian layout. */
#ifndef MIRRORSCAN_CONFIG_H
#define MIRRORSCAN_CONFIG_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    int16_t beta_min_cdeg;
    int16_t beta_max_cdeg;
    int16_t alpha_min_cdeg;
    int16_t alpha_max_cdeg;
    uint16_t alpha_step_cdeg;
    uint16_t settle_ms;
    uint8_t order;
    uint8_t planar_every;
} scan_config;

/* bits of CONFIG_APPLIED.clamped, in block order */
enum {
    CLAMPED_BETA_MIN = 1u << 0,
    CLAMPED_BETA_MAX = 1u << 1,
    CLAMPED_ALPHA_MIN = 1u << 2,
    CLAMPED_ALPHA_MAX = 1u << 3,
    CLAMPED_ALPHA_STEP = 1u << 4,
    CLAMPED_SETTLE = 1u << 5,
    CLAMPED_ORDER = 1u << 6,
    CLAMPED_PLANAR_EVERY = 1u << 7
};

void config_defaults(scan_config *c);
/* Apply the robot's rules to *req into *out; returns the clamped bits. */
uint8_t config_clamp(const scan_config *req, scan_config *out);
void config_unpack(const uint8_t *block14, scan_config *c);
void config_pack(const scan_config *c, uint8_t *block14);

#ifdef __cplusplus
}
#endif
#endif /* MIRRORSCAN_CONFIG_H */
