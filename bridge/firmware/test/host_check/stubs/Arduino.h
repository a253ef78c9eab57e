// Declarations of the Arduino API that src/main.cpp uses, for a host syntax check only
// (tests/test_bridge_firmware.py compiles main.cpp with g++ -fsyntax-only against these).
#pragma once
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

typedef bool boolean;
unsigned long millis();
void delay(unsigned long ms);

struct HardwareSerial {
  void begin(unsigned long baud);
  int available();
  int read();
  size_t print(const char* s);
};
extern HardwareSerial Serial;
