// Host stand-in for the Arduino SPI library: every read returns the next byte of a scripted register image.
#pragma once
#include <stdint.h>

#define MSBFIRST 1
#define SPI_MODE3 3

struct SPISettings {
  SPISettings(uint32_t, uint8_t, uint8_t) {}
};

extern const uint8_t *host_spi_image;
extern int host_spi_pos;

struct SPIClass {
  void begin() {}
  void beginTransaction(SPISettings) {}
  void endTransaction() {}
  uint8_t transfer(uint8_t out) {
    if (out & 0x80) {  // a read of address (out & 0x7F): start at the image's first byte
      host_spi_pos = 0;
      return 0;
    }
    return host_spi_image ? host_spi_image[host_spi_pos++ % 14] : 0;
  }
};
extern SPIClass SPI;
