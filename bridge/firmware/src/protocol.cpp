// armtwin line protocol implementation (see protocol.h and ../PROTOCOL.md).
#include "protocol.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

namespace at {

uint8_t checksum(const char* s, size_t n) {
  uint8_t cs = 0;
  for (size_t i = 0; i < n; ++i) cs ^= (uint8_t)s[i];
  return cs;
}

static int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;  // lower-case hex is not accepted (the Python side agrees)
}

Status parse(const char* line, size_t n, Message* out) {
  if (n > MAX_LINE) return ERR_LONG;
  if (n > 0 && line[n - 1] == '\n') --n;
  if (n > 0 && line[n - 1] == '\r') --n;
  for (size_t i = 0; i < n; ++i) {
    unsigned char c = (unsigned char)line[i];
    if (c < 32 || c >= 127) return ERR_PARSE;
  }
  // the last '*' separates body and checksum
  size_t star = n;
  for (size_t i = n; i > 0; --i) {
    if (line[i - 1] == '*') { star = i - 1; break; }
  }
  if (star == n || n - star != 3) return ERR_PARSE;
  int hi = hex_value(line[star + 1]), lo = hex_value(line[star + 2]);
  if (hi < 0 || lo < 0) return ERR_PARSE;
  if ((uint8_t)(hi * 16 + lo) != checksum(line, star)) return ERR_BADSUM;

  // body: <seq> <VERB>[ <arg>]*, single spaces
  size_t i = 0;
  if (i >= star || line[i] < '0' || line[i] > '9') return ERR_PARSE;
  if (line[i] == '0' && i + 1 < star && line[i + 1] != ' ') return ERR_PARSE;  // no leading zeros
  unsigned long seq = 0;
  size_t digits = 0;
  while (i < star && line[i] >= '0' && line[i] <= '9') {
    seq = seq * 10 + (unsigned long)(line[i] - '0');
    ++i;
    if (++digits > 5) return ERR_PARSE;
  }
  if (seq > 65535) return ERR_PARSE;
  if (i >= star || line[i] != ' ') return ERR_PARSE;
  ++i;
  size_t v = 0;
  while (i < star && line[i] != ' ') {
    char c = line[i];
    if (!((c >= 'A' && c <= 'Z') || c == '_') || v >= MAX_VERB_LEN) return ERR_PARSE;
    out->verb[v++] = c;
    ++i;
  }
  if (v == 0) return ERR_PARSE;
  out->verb[v] = 0;
  out->seq = (uint16_t)seq;
  out->argc = 0;
  while (i < star) {  // here line[i] == ' '
    ++i;
    size_t a = 0;
    if (out->argc >= MAX_ARGS) return ERR_PARSE;
    while (i < star && line[i] != ' ') {
      if (a >= MAX_ARG_LEN) return ERR_PARSE;
      out->args[out->argc][a++] = line[i++];
    }
    if (a == 0) return ERR_PARSE;  // empty argument: double or trailing space
    out->args[out->argc][a] = 0;
    out->argc++;
  }
  return OK;
}

const char* status_code(Status s) {
  switch (s) {
    case OK: return "OK";
    case ERR_BADSUM: return "BADSUM";
    case ERR_LONG: return "LONG";
    default: return "PARSE";
  }
}

size_t format(char* out, size_t cap, uint16_t seq, const char* verb, const char* args) {
  char body[MAX_LINE + 1];
  int n;
  if (args && args[0])
    n = snprintf(body, sizeof body, "%u %s %s", (unsigned)seq, verb, args);
  else
    n = snprintf(body, sizeof body, "%u %s", (unsigned)seq, verb);
  if (n < 0 || (size_t)n + 5 > MAX_LINE || (size_t)n + 6 > cap) return 0;  // "*CS\r\n" + NUL
  int m = snprintf(out, cap, "%s*%02X\r\n", body, (unsigned)checksum(body, (size_t)n));
  return m < 0 ? 0 : (size_t)m;
}

bool arg_float(const Message& m, int i, float* out) {
  if (i < 0 || i >= m.argc) return false;
  char* end = 0;
  double d = strtod(m.args[i], &end);
  if (end == m.args[i] || *end != 0 || !isfinite(d)) return false;
  *out = (float)d;
  return true;
}

bool verb_is(const Message& m, const char* v) { return strcmp(m.verb, v) == 0; }

bool arg_is(const Message& m, int i, const char* s) { return i >= 0 && i < m.argc && strcmp(m.args[i], s) == 0; }

bool LineBuffer::feed(char c) {
  if (c == '\n') {
    buf_[len_ < MAX_LINE ? len_ : MAX_LINE] = 0;
    return true;  // caller reads line(), then clear()
  }
  if (len_ < MAX_LINE - 1) {
    buf_[len_++] = c;
  } else {
    overflow_ = true;
  }
  return false;
}

}  // namespace at
