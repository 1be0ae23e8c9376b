/* mirrorscan — Arduino Uno firmware of the mirrorscan robot (RPLIDAR A1 + mirror servo +
 * HC-05 + differential drive). The logic lives in src/ (the IDE compiles that folder
 * too); this sketch only hands the main loop to it. Wiring and build: firmware/README.md.
 */
#include "src/app.h"
#include "src/hal.h"

void setup()
{
    hal_init();
    app_init(millis(), micros(), hal_reset_flags());
}

void loop()
{
    app_poll(millis(), micros());
}
