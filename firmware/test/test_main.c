/* test_main.c — runs every host unit test of the firmware's portable modules.
 *
 *   test_firmware [--vectors FILE]
 * FILE: tests/vectors/frames.json turned into lines by vectors_to_text.py.
 * Prints one summary line; exit status 0 only if every check passed.
 */
#include <stdio.h>
#include <string.h>

#include "check.h"
#include "fake_hal.h"

long t_checks, t_failures;

int main(int argc, char **argv)
{
    int frames = -1, streams = -1;
    fake_reset();
    test_wire();
    test_rplidar();
    test_sweep();
    test_config_commands();
    test_scan();
    test_motors();
    test_app();
    test_secure();
    if (argc == 3 && strcmp(argv[1], "--vectors") == 0)
        test_vectors(argv[2], &frames, &streams);
    printf("host tests: %ld checks, %ld failures; vectors: %d frames, %d streams\n",
           t_checks, t_failures, frames, streams);
    return t_failures ? 1 : 0;
}
