/* io_test.h — helpers shared by the tests/io executables: building binary
 * files byte by byte (either byte order) and writing buffers to files. */
#ifndef LAM_IO_TEST_H
#define LAM_IO_TEST_H

#include "fixtures.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
  unsigned char *b;
  size_t n, cap;
  int be; /* 1: multi-byte values big-endian */
} iot_buf;

static inline void iot_bytes(iot_buf *w, const void *p, size_t n) {
  if (w->n + n > w->cap) {
    w->cap = 2 * (w->n + n) + 256;
    w->b = realloc(w->b, w->cap);
    assert_non_null(w->b);
  }
  memcpy(w->b + w->n, p, n);
  w->n += n;
}
static inline void iot_str(iot_buf *w, const char *s) { iot_bytes(w, s, strlen(s)); }
/* an unsigned value of sz bytes in w's byte order */
static inline void iot_uint(iot_buf *w, uint64_t v, int sz) {
  unsigned char t[8];
  for (int i = 0; i < sz; i++) t[w->be ? sz - 1 - i : i] = (unsigned char)(v >> (8 * i));
  iot_bytes(w, t, (size_t)sz);
}
static inline void iot_f32(iot_buf *w, float f) {
  uint32_t u;
  memcpy(&u, &f, 4);
  iot_uint(w, u, 4);
}
static inline void iot_f64(iot_buf *w, double d) {
  uint64_t u;
  memcpy(&u, &d, 8);
  iot_uint(w, u, 8);
}

/* Writes n bytes to dir/name and returns the full path (static per slot). */
static inline const char *iot_file(const char *dir, const char *name, const void *p, size_t n) {
  static char paths[4][8400];
  static int slot;
  char *path = paths[slot++ % 4];
  snprintf(path, 8400, "%s/%s", dir, name);
  FILE *f = fopen(path, "wb");
  assert_non_null(f);
  assert_int_equal(fwrite(p, 1, n, f), n);
  assert_int_equal(fclose(f), 0);
  return path;
}

/* Whole file into memory (caller frees); *n its size. */
static inline unsigned char *iot_slurp(const char *path, size_t *n) {
  FILE *f = fopen(path, "rb");
  assert_non_null(f);
  fseek(f, 0, SEEK_END);
  long sz = ftell(f);
  fseek(f, 0, SEEK_SET);
  unsigned char *b = malloc((size_t)sz + 1);
  assert_non_null(b);
  assert_int_equal(fread(b, 1, (size_t)sz, f), (size_t)sz);
  fclose(f);
  *n = (size_t)sz;
  return b;
}

#endif
