// The Arduino Servo library's API used by the gripper build, for a host syntax check only.
#pragma once
#include "Arduino.h"

class Servo {
 public:
  uint8_t attach(int pin);
  void write(int angle);
  int read();
};
