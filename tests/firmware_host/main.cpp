// Runs the sketch's setup() and three sample periods of loop() against the scripted sensor bytes given on the
// command line (14 hex bytes: accel xyz, temperature, gyro xyz, big-endian as the MPU-6000 sends them).
#include <stdlib.h>
#include "Arduino.h"
#include "SPI.h"

uint32_t host_micros = 4294960000u;  // near the 32-bit wrap
HostSerial Serial;
SPIClass SPI;
const uint8_t *host_spi_image = 0;
int host_spi_pos = 0;

void setup();
void loop();

int main(int argc, char **argv) {
  static uint8_t image[14];
  for (int i = 0; i < 14 && argc > 1; ++i) {
    char byte[3] = {argv[1][2 * i], argv[1][2 * i + 1], 0};
    image[i] = (uint8_t)strtoul(byte, 0, 16);
  }
  host_spi_image = image;
  setup();
  for (int k = 0; k < 3; ++k) {
    loop();
    host_micros += 10000;
  }
  return 0;
}
