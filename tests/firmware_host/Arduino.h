// Host stand-in for the few Arduino calls the IMU relay sketch makes, so its frame code runs on the PC in a test.
#pragma once
#include <stdint.h>
#include <stdio.h>

#define OUTPUT 1
#define LOW 0
#define HIGH 1

extern uint32_t host_micros;
inline uint32_t micros() { return host_micros; }
inline void delay(unsigned long) {}
inline void pinMode(uint8_t, uint8_t) {}
inline void digitalWrite(uint8_t, uint8_t) {}

struct HostSerial {
  void begin(unsigned long) {}
  size_t write(const uint8_t *data, size_t n) {
    for (size_t i = 0; i < n; ++i) printf("%02x", data[i]);
    printf("\n");
    return n;
  }
};
extern HostSerial Serial;
