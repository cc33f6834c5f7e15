// LD_PRELOAD library for tests/bench/jit_profile/run.sh: after $JIT_DUMP_DELAY seconds, copies
// every anonymous executable mapping of the process (the code lavapipe's LLVM JIT wrote) to
// $JIT_DUMP_DIR/<start>-<end>.bin, so that perf's samples in that code can be disassembled
// afterwards; the pages are gone once the process ends. Does nothing without $JIT_DUMP_DELAY.
#define _GNU_SOURCE
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static void* dump_after_delay(void* unused) {
  (void)unused;
  sleep((unsigned)atoi(getenv("JIT_DUMP_DELAY")));
  const char* dir = getenv("JIT_DUMP_DIR") ? getenv("JIT_DUMP_DIR") : ".";
  FILE* maps = fopen("/proc/self/maps", "r");
  if (!maps) return NULL;
  char line[512];
  while (fgets(line, sizeof line, maps)) {
    unsigned long start, end;
    char permissions[8], path[256] = "";
    if (sscanf(line, "%lx-%lx %7s %*s %*s %*s %255s", &start, &end, permissions, path) < 3) continue;
    if (permissions[2] != 'x' || (path[0] != '\0' && strncmp(path, "[anon", 5) != 0)) continue;
    char name[512];
    snprintf(name, sizeof name, "%s/%lx-%lx.bin", dir, start, end);
    FILE* out = fopen(name, "wb");
    if (!out) continue;
    fwrite((const void*)start, 1, end - start, out);
    fclose(out);
  }
  fclose(maps);
  return NULL;
}

__attribute__((constructor)) static void start_dumper(void) {
  if (!getenv("JIT_DUMP_DELAY")) return;
  pthread_t thread;
  if (pthread_create(&thread, NULL, dump_after_delay, NULL) == 0) pthread_detach(thread);
}
