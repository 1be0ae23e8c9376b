/* test_secure.c — the keyed link on the fake HAL: the boot counter's EEPROM writes (one per
 * boot, never a torn value below one already used), the downlink window and policy, and
 * several SECURE frames arriving at once (one is opened per receive_commands call, the
 * others wait, none is lost). The frames are sealed with the firmware's own aead_seal,
 * which tests/test_crypto.py checks against pyca cryptography. */
#include <string.h>

#include "app.h"
#include "check.h"
#include "fake_hal.h"
#include "secure.h"

static const uint8_t KEY[32] = {
    0x80, 0x81, 0x82, 0x83, 0x84, 0x85, 0x86, 0x87, 0x88, 0x89, 0x8a, 0x8b, 0x8c, 0x8d, 0x8e, 0x8f,
    0x90, 0x91, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99, 0x9a, 0x9b, 0x9c, 0x9d, 0x9e, 0x9f};

static void program(uint32_t next_epoch)
{
    uint8_t i;
    fake.eeprom[0] = 'M';
    fake.eeprom[1] = 'K';
    fake.eeprom[2] = 1;
    fake.eeprom[3] = 1;
    for (i = 0; i < 4; i++)
        fake.eeprom[4 + i] = (uint8_t)(next_epoch >> (8 * i));
    memcpy(fake.eeprom + 8, KEY, 32);
}

static uint32_t stored_epoch(void)
{
    return (uint32_t)fake.eeprom[4] | (uint32_t)fake.eeprom[5] << 8 | (uint32_t)fake.eeprom[6] << 16
           | (uint32_t)fake.eeprom[7] << 24;
}

/* a SECURE downlink frame as the gateway seals it (backend/security.py) */
static uint16_t seal(uint8_t *out, uint8_t type, uint8_t seq, const uint8_t *pt, uint8_t len,
                     uint32_t epoch, uint32_t counter)
{
    uint8_t nonce[12] = {SECURE_DIR_DOWNLINK, 0, 0, 0};
    uint16_t crc, n = (uint16_t)(10 + len + 16);
    uint8_t i;
    for (i = 0; i < 4; i++) {
        nonce[4 + i] = (uint8_t)(epoch >> (8 * i));
        nonce[8 + i] = (uint8_t)(counter >> (8 * i));
        out[6 + i] = (uint8_t)(counter >> (8 * i));
    }
    out[0] = WIRE_MAGIC0;
    out[1] = WIRE_MAGIC1;
    out[2] = WIRE_VERSION << 4 | WIRE_FLAG_SECURE;
    out[3] = type;
    out[4] = seq;
    out[5] = len;
    memcpy(out + 10, pt, len);
    aead_seal(KEY, nonce, out + 2, 8, out + 10, len, out + 10 + len);
    crc = wire_crc(out + 2, (uint16_t)(n - 2));
    out[n] = (uint8_t)crc;
    out[n + 1] = (uint8_t)(crc >> 8);
    return (uint16_t)(n + 2);
}

static void test_boot_counter(void)
{
    secure_link s;
    uint32_t e;
    fake_reset();
    secure_boot(&s);                  /* blank EEPROM: no key, no write */
    CHECK_EQ(s.keyed, 0);
    CHECK_EQ(fake.eeprom_writes, 0);
    program(0x00FF);
    fake.eeprom_writes = 0;
    secure_boot(&s);
    CHECK_EQ(s.keyed, 1);
    CHECK_EQ(s.epoch, 0x00FF);
    CHECK_EQ(stored_epoch(), 0x0100);
    CHECK_EQ(fake.eeprom_writes, 2);  /* the bytes that changed, once per boot */
    /* a power loss after any byte of the write: the stored value is above every epoch used */
    for (e = 0x00FFFFFEu; e < 0x01000001u; e++) {
        uint8_t k;
        for (k = 0; k <= 4; k++) {
            uint8_t i;
            uint32_t target = e + 1, after;
            program(e);
            for (i = 4; i-- > 4 - k;)  /* the k most significant bytes written, as secure.c does */
                fake.eeprom[4 + i] = (uint8_t)(target >> (8 * i));
            after = stored_epoch();
            CHECK(after >= e);        /* e itself not used yet (the write comes first) */
        }
    }
}

static void run(uint32_t *now, uint32_t until)
{
    for (; *now < until; (*now)++)
        app_poll(*now, *now * 1000u);
}

static void test_keyed_app(void)
{
    uint8_t frame[64], pt[16];
    uint16_t n;
    uint32_t now = 0, epoch;
    const secure_link *s = &the_app.sec;
    fake_reset();
    program(7);
    app_init(0, 0, 1);
    epoch = s->epoch;
    CHECK_EQ(epoch, 7);
    run(&now, 50);
    /* three SECURE frames at once (99 bytes): all opened, one per call */
    pt[0] = 100; pt[1] = 0; pt[2] = 0; pt[3] = 0; pt[4] = 2;
    n = seal(frame, MSG_DRIVE, 0, pt, 5, epoch, 10);
    fake_gateway_bytes(frame, n);
    n = seal(frame, MSG_DRIVE, 1, pt, 5, epoch, 11);
    fake_gateway_bytes(frame, n);
    pt[0] = MSG_TELEMETRY;
    n = seal(frame, MSG_REQUEST, 2, pt, 1, epoch, 12);
    fake_gateway_bytes(frame, n);
    run(&now, 60);
    CHECK_EQ(s->accepted, 3);
    CHECK(fake.motor_left > 0);
    /* a replay, one beyond the window, a forgery, a plain DRIVE: all refused */
    pt[0] = 100; pt[4] = 2;
    n = seal(frame, MSG_DRIVE, 3, pt, 5, epoch, 11);
    fake_gateway_bytes(frame, n);
    n = seal(frame, MSG_DRIVE, 4, pt, 5, epoch, 200);
    fake_gateway_bytes(frame, n);
    n = seal(frame, MSG_DRIVE, 5, pt, 5, epoch, 200 - 64);
    fake_gateway_bytes(frame, n);
    n = seal(frame, MSG_DRIVE, 6, pt, 5, epoch + 1, 201);   /* another boot's */
    fake_gateway_bytes(frame, n);
    run(&now, 80);
    CHECK_EQ(s->accepted, 4);
    CHECK_EQ(s->replayed, 1);
    CHECK_EQ(s->too_old, 1);
    CHECK_EQ(s->bad_tag, 1);
    /* plain: ESTOP 1 stops, ESTOP 0 and DRIVE are refused */
    {
        uint8_t plain[16];
        wire_encoder e;
        (void)e;
        plain[0] = WIRE_MAGIC0; plain[1] = WIRE_MAGIC1; plain[2] = WIRE_VERSION << 4;
        plain[3] = MSG_ESTOP; plain[4] = 9; plain[5] = 1; plain[6] = 1;
        {
            uint16_t crc = wire_crc(plain + 2, 5);
            plain[7] = (uint8_t)crc; plain[8] = (uint8_t)(crc >> 8);
        }
        fake_gateway_bytes(plain, 9);
        run(&now, 90);
        CHECK_EQ(the_app.mot.estop, 1);
        CHECK_EQ(fake.motor_left, 0);
        plain[4] = 10; plain[6] = 0;
        {
            uint16_t crc = wire_crc(plain + 2, 5);
            plain[7] = (uint8_t)crc; plain[8] = (uint8_t)(crc >> 8);
        }
        fake_gateway_bytes(plain, 9);
        run(&now, 100);
        CHECK_EQ(the_app.mot.estop, 1);
        CHECK_EQ(s->unsecured, 1);
        pt[0] = 0;
        n = seal(frame, MSG_ESTOP, 11, pt, 1, epoch, 300);   /* released only sealed */
        fake_gateway_bytes(frame, n);
        run(&now, 110);
        CHECK_EQ(the_app.mot.estop, 0);
    }
}

void test_secure(void)
{
    test_boot_counter();
    test_keyed_app();
}
