/* check.h — the few assertion macros of the host unit tests. */
#ifndef MIRRORSCAN_TEST_CHECK_H
#define MIRRORSCAN_TEST_CHECK_H

#include <stdio.h>

extern long t_checks, t_failures;

#define CHECK(cond)                                                              \
    do {                                                                         \
        t_checks++;                                                              \
        if (!(cond)) {                                                           \
            t_failures++;                                                        \
            printf("FAIL %s:%d: %s\n", __FILE__, __LINE__, #cond);               \
        }                                                                        \
    } while (0)

#define CHECK_EQ(a, b)                                                           \
    do {                                                                         \
        long long va_ = (long long)(a), vb_ = (long long)(b);                    \
        t_checks++;                                                              \
        if (va_ != vb_) {                                                        \
            t_failures++;                                                        \
            printf("FAIL %s:%d: %s == %s (%lld != %lld)\n", __FILE__, __LINE__,  \
                   #a, #b, va_, vb_);                                            \
        }                                                                        \
    } while (0)

/* test suites (test_*.c) */
void test_wire(void);
void test_rplidar(void);
void test_sweep(void);
void test_config_commands(void);
void test_scan(void);
void test_motors(void);
void test_app(void);
void test_secure(void);
/* shared vectors (tests/vectors/frames.json as text, see vectors_to_text.py) */
void test_vectors(const char *path, int *frames, int *streams);

/* hex helpers (test_wire.c) */
int hex_decode(const char *hex, unsigned char *out, int cap);   /* bytes or -1 */

#endif
