// MeSmartServo's API as documented by Makeblock (function list of the library's examples),
// for a host syntax check of src/main.cpp only.
#pragma once
#include "Arduino.h"

#define PORT5 5

class MeSmartServo {
 public:
  explicit MeSmartServo(uint8_t port);
  void begin(long baud);
  boolean assignDevIdRequest(void);
  boolean moveTo(uint8_t dev_id, long angle_value, float speed);
  boolean move(uint8_t dev_id, long angle_value, float speed);
  long getAngleRequest(uint8_t devId);
  boolean setZero(uint8_t dev_id);
  boolean setBreak(uint8_t dev_id, uint8_t breakStatus);
  boolean setInitAngle(uint8_t dev_id);
};
