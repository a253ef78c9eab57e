// Host check program for tests/test_bridge_firmware.py: reads lines on stdin and prints, per
// line, "OK <seq> <VERB> <argc> <args...>" or "ERR <CODE>"; a line "FMT <seq> <VERB> [args]"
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
    printf("\n");
  }
  return 0;
}
