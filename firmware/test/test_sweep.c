/* test_sweep.c — the three sweep orders and their "first of sweep" flags. */
#include "check.h"
#include "sweep.h"

static void expect(uint8_t n, uint8_t order, const int *index, const int *first, int len)
{
    sweep s;
    int i;
    sweep_init(&s, n, order);
    for (i = 0; i < len; i++) {
        CHECK_EQ(s.index, index[i]);
        CHECK_EQ(s.first, first[i]);
        sweep_advance(&s);
    }
}

void test_sweep(void)
{
    {   /* N = 5 interlaced: 0 4 2 1 3, repeating */
        const int idx[] = {0, 4, 2, 1, 3, 0, 4, 2, 1, 3};
        const int fst[] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0};
        expect(5, SWEEP_INTERLACED, idx, fst, 10);
    }
    {   /* N = 4 back-and-forth: a new sweep at each end */
        const int idx[] = {0, 1, 2, 3, 2, 1, 0, 1, 2, 3, 2};
        const int fst[] = {1, 0, 0, 1, 0, 0, 1, 0, 0, 1, 0};
        expect(4, SWEEP_BACK_FORTH, idx, fst, 11);
    }
    {   /* N = 2 back-and-forth: both positions are ends */
        const int idx[] = {0, 1, 0, 1};
        const int fst[] = {1, 1, 1, 1};
        expect(2, SWEEP_BACK_FORTH, idx, fst, 4);
    }
    {   /* N = 3 linear */
        const int idx[] = {0, 1, 2, 0, 1, 2, 0};
        const int fst[] = {1, 0, 0, 1, 0, 0, 1};
        expect(3, SWEEP_LINEAR, idx, fst, 7);
    }
    {   /* N = 1: every order stays, every rotation is a new sweep */
        const int idx[] = {0, 0, 0};
        const int fst[] = {1, 1, 1};
        expect(1, SWEEP_LINEAR, idx, fst, 3);
        expect(1, SWEEP_BACK_FORTH, idx, fst, 3);
        expect(1, SWEEP_INTERLACED, idx, fst, 3);
    }
    {   /* N = 21 (the default 0..20 deg): interlaced visits each position once per sweep */
        const int head[] = {0, 16, 8, 4, 20, 12, 2, 18, 10, 6, 14, 1};
        int seen[21] = {0}, i;
        sweep s;
        sweep_init(&s, 21, SWEEP_INTERLACED);
        for (i = 0; i < 21; i++) {
            if (i < 12)
                CHECK_EQ(s.index, head[i]);
            CHECK(s.index < 21);
            CHECK_EQ(s.first, i == 0);
            seen[s.index]++;
            sweep_advance(&s);
        }
        for (i = 0; i < 21; i++)
            CHECK_EQ(seen[i], 1);
        CHECK_EQ(s.index, 0);
        CHECK_EQ(s.first, 1);
    }
    {   /* an out-of-range order behaves as linear */
        const int idx[] = {0, 1, 2, 0};
        const int fst[] = {1, 0, 0, 1};
        expect(3, 7, idx, fst, 4);
    }
    CHECK_EQ(sweep_positions(0, 2000, 100), 21);
    CHECK_EQ(sweep_positions(0, 0, 100), 1);
    CHECK_EQ(sweep_positions(0, 3000, 300), 11);
    CHECK_EQ(sweep_positions(500, 2000, 700), 3);
    CHECK_EQ(sweep_positions(1000, 500, 100), 1);    /* never 0 */
}
