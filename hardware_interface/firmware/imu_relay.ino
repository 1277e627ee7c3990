// IMU relay for the free-base arm (IDSE): samples MPU-6000 sensors over SPI and sends each sample as one
// 24-byte binary frame over the serial port that feeds the XBee (transparent mode, 57600 bps).
//
// Frame (little-endian; the Python side is hardware_interface/imu_link.py, documented in docs/imu_link.md):
//   0  2  sync 0xA5 0x5A
//   2  1  IMU id (1 base, 2 end effector)
//   3  2  sequence number of this IMU, wraps at 65536
//   5  4  micros() at the sample
//   9  6  gyro x, y, z   int16, 131 LSB/(deg/s) at +-250 deg/s
//  15  6  accel x, y, z  int16, 16384 LSB/g at +-2 g
//  21  1  flags: bit 0 = some axis at the int16 limit (saturated)
//  22  2  CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of bytes 2..21
//
// Sensor registers: InvenSense MPU-6000 register map, rev. 4.2 (PWR_MGMT_1 0x6B, USER_CTRL 0x6A, SMPLRT_DIV 0x19,
// CONFIG 0x1A, GYRO_CONFIG 0x1B, ACCEL_CONFIG 0x1C, ACCEL_XOUT_H 0x3B .. GYRO_ZOUT_L 0x48, big-endian; SPI reads
// set bit 7 of the address; SPI mode 3, at most 1 MHz for register writes).
//
// ASSUMED wiring: both sensors on the relay's SPI bus with their own chip selects (CS_PINS). Build with
// -DIMU_COUNT=1 -DFIRST_IMU_ID=2 to run the same code on a single board (e.g. an ArduIMU V3, CS on pin 4).

#include <Arduino.h>
#include <SPI.h>

#ifndef IMU_COUNT
#define IMU_COUNT 2
#endif
#ifndef FIRST_IMU_ID
#define FIRST_IMU_ID 1
#endif

static const uint8_t CS_PINS[2] = {4, 7};
static const uint32_t SERIAL_BAUD = 57600;
static const uint32_t PERIOD_US = 10000;  // 100 Hz per IMU: 2 x 24 bytes x 10 bits x 100 = 48 kbit/s of 57.6
static const uint8_t FRAME_SIZE = 24;

static uint16_t seq[IMU_COUNT];
static uint32_t next_sample_us;

static uint16_t crc16(const uint8_t *data, uint8_t length) {
  uint16_t crc = 0xFFFF;
  for (uint8_t i = 0; i < length; ++i) {
    crc ^= (uint16_t)data[i] << 8;
    for (uint8_t bit = 0; bit < 8; ++bit) {
      crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
    }
  }
  return crc;
}

static void write_register(uint8_t cs, uint8_t address, uint8_t value) {
  SPI.beginTransaction(SPISettings(1000000, MSBFIRST, SPI_MODE3));
  digitalWrite(cs, LOW);
  SPI.transfer(address);
  SPI.transfer(value);
  digitalWrite(cs, HIGH);
  SPI.endTransaction();
}

static void read_registers(uint8_t cs, uint8_t address, uint8_t *out, uint8_t count) {
  SPI.beginTransaction(SPISettings(1000000, MSBFIRST, SPI_MODE3));
  digitalWrite(cs, LOW);
  SPI.transfer(address | 0x80);
  for (uint8_t i = 0; i < count; ++i) {
    out[i] = SPI.transfer(0);
  }
  digitalWrite(cs, HIGH);
  SPI.endTransaction();
}

static void setup_sensor(uint8_t cs) {
  pinMode(cs, OUTPUT);
  digitalWrite(cs, HIGH);
  write_register(cs, 0x6B, 0x80);  // PWR_MGMT_1: device reset
  delay(100);
  write_register(cs, 0x6B, 0x03);  // clock from the Z gyro PLL
  write_register(cs, 0x6A, 0x10);  // USER_CTRL: I2C interface off (SPI only)
  write_register(cs, 0x19, 0x00);  // SMPLRT_DIV: 1 kHz internal rate
  write_register(cs, 0x1A, 0x03);  // CONFIG: DLPF 42 Hz (below the 50 Hz Nyquist of the 100 Hz output)
  write_register(cs, 0x1B, 0x00);  // GYRO_CONFIG: +-250 deg/s, 131 LSB/(deg/s)
  write_register(cs, 0x1C, 0x00);  // ACCEL_CONFIG: +-2 g, 16384 LSB/g
}

static void put16(uint8_t *p, int16_t v) {
  p[0] = (uint8_t)(v & 0xFF);
  p[1] = (uint8_t)((uint16_t)v >> 8);
}

static void send_frame(uint8_t index, uint32_t t_us) {
  uint8_t raw[14];
  read_registers(CS_PINS[index], 0x3B, raw, 14);  // accel xyz, temperature, gyro xyz (big-endian)
  int16_t accel[3], gyro[3];
  uint8_t saturated = 0;
  for (uint8_t k = 0; k < 3; ++k) {
    accel[k] = (int16_t)(((uint16_t)raw[2 * k] << 8) | raw[2 * k + 1]);
    gyro[k] = (int16_t)(((uint16_t)raw[8 + 2 * k] << 8) | raw[9 + 2 * k]);
    if (accel[k] >= 32767 || accel[k] <= -32767 || gyro[k] >= 32767 || gyro[k] <= -32767) {
      saturated = 1;
    }
  }
  uint8_t frame[FRAME_SIZE];
  frame[0] = 0xA5;
  frame[1] = 0x5A;
  frame[2] = (uint8_t)(FIRST_IMU_ID + index);
  frame[3] = (uint8_t)(seq[index] & 0xFF);
  frame[4] = (uint8_t)(seq[index] >> 8);
  for (uint8_t k = 0; k < 4; ++k) {
    frame[5 + k] = (uint8_t)(t_us >> (8 * k));
  }
  for (uint8_t k = 0; k < 3; ++k) {
    put16(frame + 9 + 2 * k, gyro[k]);
    put16(frame + 15 + 2 * k, accel[k]);
  }
  frame[21] = saturated;
  uint16_t crc = crc16(frame + 2, 20);
  frame[22] = (uint8_t)(crc & 0xFF);
  frame[23] = (uint8_t)(crc >> 8);
  Serial.write(frame, FRAME_SIZE);
  ++seq[index];
}

void setup() {
  Serial.begin(SERIAL_BAUD);
  SPI.begin();
  for (uint8_t i = 0; i < IMU_COUNT; ++i) {
    setup_sensor(CS_PINS[i]);
  }
  next_sample_us = micros();
}

void loop() {
  uint32_t now = micros();
  if ((int32_t)(now - next_sample_us) < 0) {
    return;
  }
  next_sample_us += PERIOD_US;  // a fixed grid: a late sample does not shift the ones after it
  for (uint8_t i = 0; i < IMU_COUNT; ++i) {
    send_frame(i, now);
  }
}
