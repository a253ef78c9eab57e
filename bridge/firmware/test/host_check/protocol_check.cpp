// Host check program for tests/test_bridge_firmware.py: reads lines on stdin and prints, per
// line, "OK <seq> <VERB> <argc> <args...>" (GRIP lines add how the gripper firmware reads its
// argument: "[open]", "[close]", "[state]" or "[bad]") or "ERR <CODE>"; a line "FMT <seq> <VERB> [args]"
// prints the formatted line instead (without its \r\n). Built with g++ from ../../src/protocol.cpp.
#include <stdio.h>
#include <string.h>
#include <stdlib.h>

#include "../../src/protocol.h"

int main() {
  char line[512];
  while (fgets(line, sizeof line, stdin)) {
    size_t n = strlen(line);
    if (strncmp(line, "FMT ", 4) == 0) {
      if (n && line[n - 1] == '\n') line[--n] = 0;
      char* p = line + 4;
      unsigned seq = (unsigned)strtoul(p, &p, 10);
      while (*p == ' ') ++p;
      char* verb = p;
      char* args = strchr(p, ' ');
      if (args) *args++ = 0;
      char out[at::MAX_LINE + 1];
      size_t m = at::format(out, sizeof out, (uint16_t)seq, verb, args ? args : "");
      if (m >= 2) out[m - 2] = 0;
      printf("%s\n", m ? out : "TOOLONG");
      continue;
    }
    at::Message msg;
    at::Status st = at::parse(line, n, &msg);
    if (st != at::OK) {
      printf("ERR %s\n", at::status_code(st));
      continue;
    }
    printf("OK %u %s %d", (unsigned)msg.seq, msg.verb, msg.argc);
    for (int i = 0; i < msg.argc; ++i) printf(" %s", msg.args[i]);
    // the GRIP argument as the gripper firmware reads it (at::arg_is)
    if (at::verb_is(msg, "GRIP"))
      printf(" [%s]", at::arg_is(msg, 0, "OPEN") ? "open" : at::arg_is(msg, 0, "CLOSE") ? "close"
                      : at::arg_is(msg, 0, "STATE") ? "state" : "bad");
    printf("\n");
  }
  return 0;
}
