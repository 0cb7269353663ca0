/* test_fuzz.c — robustness of every reader: all truncated prefixes of a
 * valid file of each format and a few hundred random byte changes must
 * each give LAM_OK with a valid mesh or an error with a message — never a
 * crash, a hang or an out-of-bounds read (each input is an exact-size heap
 * copy, so ASan sees any read past its end). */
#include "io_test.h"
#include "io/mesh_io.h"

#include <math.h>

static lam_ctx *ctx;

static int setup(void **state) {
  ctx = fx_ctx(LAM_DEVICE_C);
  return 0;
}
static int teardown(void **state) {
  lam_ctx_free(ctx);
  return 0;
}

static uint64_t rng = 0x9E3779B97F4A7C15ull;
static uint64_t next(void) {
  rng ^= rng << 13;
  rng ^= rng >> 7;
  rng ^= rng << 17;
  return rng;
}

/* Reads buf[0..n) as name; returns the status after checking the
 * contract on it. */
static int read_one(const char *name, const unsigned char *buf, size_t n) {
  unsigned char *copy = malloc(n ? n : 1);
  assert_non_null(copy);
  memcpy(copy, buf, n);
  lam_mesh *m = (lam_mesh *)&m;
  lam_read_info info;
  lam_errclear(ctx);
  int st = lam__mesh_read_mem(ctx, &m, name, copy, n, LAM_FMT_AUTO, &info);
  free(copy);
  if (st >= 0) {
    assert_int_equal(st, LAM_OK);
    assert_non_null(m);
    assert_true(m->nf > 0);
    for (size_t i = 0; i < 3 * (size_t)m->nf; i++)
      if (m->F[i] < 0 || m->F[i] >= m->nv) fail_msg("%s: bad index returned", name);
    for (size_t i = 0; i < 3 * (size_t)m->nv; i++)
      if (!isfinite(m->V[i])) fail_msg("%s: non-finite vertex returned", name);
    lam_mesh_free(m);
  } else {
    assert_null(m);
    const char *msg = lam_errmsg(ctx);
    if (strncmp(msg, name, strlen(name)) || strchr(msg, '\n'))
      fail_msg("%s: bad message for status %d: '%s'", name, st, msg);
  }
  return st;
}

/* exact: any strict prefix must fail (binary formats with exact sizes);
 * min_bad: how many of the 400 corrupted copies must at least be rejected
 * (the changes do reach the parser; binary STL has few invalid bytes). */
static void torture(const char *name, const unsigned char *buf, size_t n, int exact,
                    int min_bad) {
  assert_int_equal(read_one(name, buf, n), LAM_OK);
  size_t step = n > 4000 ? n / 2000 : 1;
  for (size_t k = 0; k < n; k += step) {
    int st = read_one(name, buf, k);
    if (exact && st >= 0) fail_msg("%s: prefix of %zu of %zu bytes accepted", name, k, n);
  }
  unsigned char *mut = malloc(n);
  static const unsigned char special[] = {0, 0xff, 0x80, '\n', ' ', '-', '9', '.', 'e', '/', '#', 0x7f};
  int failed = 0;
  for (int r = 0; r < 400; r++) {
    memcpy(mut, buf, n);
    int flips = 1 + (int)(next() % 4);
    for (int f = 0; f < flips; f++) {
      size_t at = (size_t)(next() % n);
      uint64_t how = next();
      mut[at] = how % 3 == 0 ? special[(how >> 8) % sizeof special]
                : how % 3 == 1 ? (unsigned char)(mut[at] ^ (1u << ((how >> 8) % 8)))
                               : (unsigned char)(how >> 16);
    }
    failed += read_one(name, mut, n) < 0;
  }
  free(mut);
  if (failed < min_bad) fail_msg("%s: only %d of 400 corrupted inputs rejected", name, failed);
}

static void torture_file(const char *rel, const char *name, int exact) {
  size_t n;
  unsigned char *b = iot_slurp(fx_data_path(rel), &n);
  torture(name, b, n, exact, strstr(name, "stl") && exact ? 3 : 40);
  free(b);
}

static void torture_written(const lam_mesh *m, const char *ext, int exact) {
  const char *dir = fx_tmpdir();
  char path[4200];
  snprintf(path, sizeof path, "%s/m.%s", dir, ext);
  assert_int_equal(lam_mesh_write(ctx, m, path, LAM_FMT_AUTO), LAM_OK);
  size_t n;
  unsigned char *b = iot_slurp(path, &n);
  char name[16];
  snprintf(name, sizeof name, "w.%s", ext);
  torture(name, b, n, exact, strstr(name, "stl") && exact ? 3 : 40);
  free(b);
  fx_rmdir(dir);
}

static void test_text_files(void **state) {
  torture_file("valid/cube_quads.off", "a.off", 0);
  torture_file("valid/coff_pentagon.off", "b.off", 0);
  torture_file("valid/noff_split.off", "c.off", 0);
  torture_file("valid/features.obj", "a.obj", 0);
  torture_file("valid/ascii_shuffled.ply", "a.ply", 0);
  torture_file("valid/ascii_polygon.stl", "a.stl", 0);
}

static void test_written_files(void **state) {
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_grid(ctx, &m, 4, 0.3), LAM_OK);
  torture_written(m, "off", 0);
  torture_written(m, "obj", 0);
  torture_written(m, "ply", 1);
  torture_written(m, "stl", 1);
  lam_mesh_free(m);
}

/* Big-endian PLY with lists in an extra element and extra face lists. */
static void test_binary_ply_be(void **state) {
  iot_buf w = {0};
  w.be = 1;
  iot_str(&w, "ply\nformat binary_big_endian 1.0\nelement vertex 4\nproperty double z\n"
              "property float x\nproperty uchar q\nproperty int y\nelement extra 2\n"
              "property list uchar short s\nelement face 2\nproperty list ushort uint"
              " vertex_indices\nproperty list uchar float t\nend_header\n");
  for (int i = 0; i < 4; i++) {
    iot_f64(&w, 0.5 * i);
    iot_f32(&w, (float)(i & 1));
    iot_uint(&w, 7, 1);
    iot_uint(&w, (uint64_t)(i >> 1), 4);
  }
  for (int e = 0; e < 2; e++) {
    iot_uint(&w, 2, 1);
    iot_uint(&w, 1, 2);
    iot_uint(&w, 2, 2);
  }
  const int f[2][3] = {{0, 1, 2}, {1, 3, 2}};
  for (int k = 0; k < 2; k++) {
    iot_uint(&w, 3, 2);
    for (int c = 0; c < 3; c++) iot_uint(&w, (uint64_t)f[k][c], 4);
    iot_uint(&w, 1, 1);
    iot_f32(&w, 1.0f);
  }
  torture("be.ply", w.b, w.n, 1, 40);
  free(w.b);
}

/* Pure noise in each format, and noise after a valid-looking header. */
static void test_noise(void **state) {
  const char *names[] = {"n.off", "n.obj", "n.ply", "n.stl"};
  const char *heads[] = {"OFF\n3 1 0\n", "v ", "ply\nformat binary_little_endian 1.0\n"
                         "element vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                         "element face 1\nproperty list uchar int vertex_indices\nend_header\n",
                         "solid x\n"};
  unsigned char buf[512];
  for (int r = 0; r < 800; r++) {
    int k = r % 4;
    size_t h = r % 8 < 4 ? 0 : strlen(heads[k]);
    size_t n = h + (size_t)(next() % (sizeof buf - h));
    memcpy(buf, heads[k], h);
    for (size_t i = h; i < n; i++) buf[i] = (unsigned char)next();
    read_one(names[k], buf, n);
  }
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_text_files),
      cmocka_unit_test(test_written_files),
      cmocka_unit_test(test_binary_ply_be),
      cmocka_unit_test(test_noise),
  };
  return cmocka_run_group_tests(tests, setup, teardown);
}
