// Unity tests of the protocol parser: `pio test -e native`.
#include <stdio.h>
#include <string.h>
#include <unity.h>

#include "../../src/protocol.h"

static at::Status parse_str(const char* s, at::Message* m) { return at::parse(s, strlen(s), m); }

void setUp() {}
void tearDown() {}

static void test_checksum_known() {
  // XOR of "1 READ": 0x31^0x20^0x52^0x45^0x41^0x44
  TEST_ASSERT_EQUAL_HEX8(0x31 ^ 0x20 ^ 0x52 ^ 0x45 ^ 0x41 ^ 0x44, at::checksum("1 READ", 6));
}

static void test_roundtrip() {
  char line[at::MAX_LINE + 1];
  size_t n = at::format(line, sizeof line, 42, "MOVE", "10.00 -20.50 30.00 10.00");
  TEST_ASSERT_TRUE(n > 0);
  at::Message m;
  TEST_ASSERT_EQUAL(at::OK, at::parse(line, n, &m));
  TEST_ASSERT_EQUAL_UINT16(42, m.seq);
  TEST_ASSERT_EQUAL_STRING("MOVE", m.verb);
  TEST_ASSERT_EQUAL(4, m.argc);
  float f;
  TEST_ASSERT_TRUE(at::arg_float(m, 1, &f));
  TEST_ASSERT_EQUAL_FLOAT(-20.5f, f);
}

static void test_grip_argument() {
  char line[at::MAX_LINE + 1];
  size_t n = at::format(line, sizeof line, 3, "GRIP", "CLOSE");
  at::Message m;
  TEST_ASSERT_EQUAL(at::OK, at::parse(line, n, &m));
  TEST_ASSERT_TRUE(at::arg_is(m, 0, "CLOSE"));
  TEST_ASSERT_FALSE(at::arg_is(m, 0, "OPEN"));
  TEST_ASSERT_FALSE(at::arg_is(m, 1, "CLOSE"));  // no second argument
}

static void test_bad_checksum() {
  char line[at::MAX_LINE + 1];
  size_t n = at::format(line, sizeof line, 7, "READ", "");
  line[n - 3] = line[n - 3] == '0' ? '1' : '0';  // corrupt the low hex digit
  at::Message m;
  TEST_ASSERT_EQUAL(at::ERR_BADSUM, at::parse(line, n, &m));
}

static void test_garbage() {
  at::Message m;
  TEST_ASSERT_EQUAL(at::ERR_PARSE, parse_str("hello world\r\n", &m));
  char lz[32];
  snprintf(lz, sizeof lz, "07 READ*%02X\n", (unsigned)at::checksum("07 READ", 7));
  TEST_ASSERT_EQUAL(at::ERR_PARSE, parse_str(lz, &m));                  // leading zero in seq
  char lc[32];
  snprintf(lc, sizeof lc, "1 read*%02X\n", (unsigned)at::checksum("1 read", 6));
  TEST_ASSERT_EQUAL(at::ERR_PARSE, parse_str(lc, &m));                  // lower-case verb
  TEST_ASSERT_EQUAL(at::ERR_PARSE, parse_str("1 READ*5a\n", &m));      // lower-case hex
}

int main(int, char**) {
  UNITY_BEGIN();
  RUN_TEST(test_checksum_known);
  RUN_TEST(test_roundtrip);
  RUN_TEST(test_grip_argument);
  RUN_TEST(test_bad_checksum);
  RUN_TEST(test_garbage);
  return UNITY_END();
}
