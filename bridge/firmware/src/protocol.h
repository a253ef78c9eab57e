// armtwin line protocol: parser and formatter shared by the firmware and the host tests.
// Plain C++ (no Arduino headers) so it compiles with g++ on the host and in [env:native].
// The Python side is armtwin/bridge/protocol.py; the rules are in ../PROTOCOL.md.
#pragma once
#include <stddef.h>
#include <stdint.h>

namespace at {

const size_t MAX_LINE = 96;     // bytes including the terminator
const int MAX_ARGS = 6;
const size_t MAX_ARG_LEN = 15;
const size_t MAX_VERB_LEN = 12;

enum Status { OK = 0, ERR_PARSE = 1, ERR_BADSUM = 2, ERR_LONG = 3 };

struct Message {
  uint16_t seq;
  char verb[MAX_VERB_LEN + 1];
  int argc;
  char args[MAX_ARGS][MAX_ARG_LEN + 1];
};

// XOR of the n bytes at s.
uint8_t checksum(const char* s, size_t n);

// Parse one line of n bytes (a trailing "\n" or "\r\n" is allowed).
Status parse(const char* line, size_t n, Message* out);

// The protocol's error code for a status: "PARSE", "BADSUM", "LONG" (or "OK").
const char* status_code(Status s);

// Write "<seq> <verb>[ <args>]*<CS>\r\n" into out (capacity cap, NUL-terminated).
// args is a space-separated argument string or "" / nullptr. Returns the length, 0 if too long.
size_t format(char* out, size_t cap, uint16_t seq, const char* verb, const char* args);

// Argument i as a finite float; false if missing or not a number.
bool arg_float(const Message& m, int i, float* out);

// True if m.verb equals v.
bool verb_is(const Message& m, const char* v);

// True if argument i exists and equals s.
bool arg_is(const Message& m, int i, const char* s);

// Accumulates bytes into lines; overlong lines are flagged and dropped.
class LineBuffer {
 public:
  LineBuffer() : len_(0), overflow_(false) {}
  // Feed one byte. Returns true when a complete line is available via line()/length().
  bool feed(char c);
  const char* line() const { return buf_; }
  size_t length() const { return len_; }
  bool overflowed() const { return overflow_; }  // the completed line was too long
  void clear() { len_ = 0; overflow_ = false; buf_[0] = 0; }

 private:
  char buf_[MAX_LINE + 1];
  size_t len_;
  bool overflow_;
};

}  // namespace at
