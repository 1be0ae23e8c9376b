// A tiny sketch that exercises every pin the harness models, so the harness can be tested
// without the real firmware. It uses the same Arduino core and SoftwareSerial as the
// firmware. Commands arrive on D2 (SoftwareSerial) as two bytes: a letter and an argument.
//   'e' x  write x on the UART (D1)          'l' x  analogWrite(5, x)    'r' x  analogWrite(6, x)
//   'd' x  D7 = bit0, D8 = bit1, D4 = bit2, D13 = bit3                    's' x  servo pulse 1000 + 4x us
//   'a' _  print analogRead(A0) in decimal and '\n' on the UART
//   't' x  x != 0: toggle D4 on every loop pass (PORTD writes while bytes arrive on D2)
// Every byte received on the UART (D0) is sent back out on D3 (SoftwareSerial TX).
#include <Arduino.h>
#include <SoftwareSerial.h>

static SoftwareSerial link(2, 3);
static bool toggle_d4;

static void servo_us(unsigned us) { OCR1A = us * 2; }  // Timer1 ticks at 2 MHz

void setup()
{
    Serial.begin(115200);
    link.begin(115200);
    pinMode(4, OUTPUT); pinMode(7, OUTPUT); pinMode(8, OUTPUT); pinMode(13, OUTPUT);
    pinMode(9, OUTPUT);
    // Timer1 fast PWM, TOP = ICR1 (mode 14), prescaler 8: 20 ms period, OC1A non-inverting.
    // TOP and compare value first: simavr (like a careful driver) takes the period when the
    // clock is started.
    TCCR1B = 0;
    ICR1 = 39999;
    servo_us(1000);
    TCCR1A = _BV(COM1A1) | _BV(WGM11);
    TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS11);
}

void loop()
{
    if (toggle_d4)
        PORTD ^= _BV(PORTD4);
    while (Serial.available())
        link.write((uint8_t)Serial.read());
    if (link.available() >= 2) {
        int cmd = link.read(), arg = link.read();
        switch (cmd) {
        case 'e': Serial.write((uint8_t)arg); break;
        case 'l': analogWrite(5, arg); break;
        case 'r': analogWrite(6, arg); break;
        case 'd':
            digitalWrite(7, arg & 1); digitalWrite(8, (arg >> 1) & 1);
            digitalWrite(4, (arg >> 2) & 1); digitalWrite(13, (arg >> 3) & 1);
            break;
        case 's': servo_us(1000 + 4 * (unsigned)arg); break;
        case 'a': Serial.println(analogRead(A0)); break;
        case 't': toggle_d4 = arg != 0; break;
        }
    }
}
