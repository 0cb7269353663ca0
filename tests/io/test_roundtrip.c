/* test_roundtrip.c — each writer read back by its reader: OFF, OBJ and PLY
 * give the very same doubles and faces; STL gives float-rounded positions
 * and the same connectivity once welded. */
#include "io_test.h"

#include <float.h>
#include <math.h>
#include <unistd.h>

static lam_ctx *ctx;
static const char *dir;

static int setup(void **state) {
  ctx = fx_ctx(LAM_DEVICE_C);
  dir = fx_tmpdir();
  return 0;
}
static int teardown(void **state) {
  fx_rmdir(dir);
  lam_ctx_free(ctx);
  return 0;
}

/* A mesh whose coordinates stress decimal round trips: 17-digit values,
 * exponents beyond the fast path, subnormals, extremes, negative zero. */
static lam_mesh *awkward_mesh(void) {
  const double vals[] = {0.1 + 0.2, 1.0 / 3, -2.0 / 3, 1e-300, 5e-324, DBL_MAX, -DBL_MIN,
                         -0.0, 123456789012345678.0, 9007199254740993.0, 4.35e-17,
                         6.02214076e23, 1e22, 1e23, 0.7, 2.2250738585072011e-308,
                         1.7976931348623157e308, 0.5, 3.0, -7.125, 1e-5, 0.1};
  const int nvals = (int)(sizeof vals / sizeof vals[0]);
  lam_mesh *m = NULL;
  int32_t nv = 40, nf = 30;
  assert_int_equal(lam_mesh_new(ctx, &m, nv, nf), LAM_OK);
  uint64_t s = 12345;
  for (int32_t i = 0; i < 3 * nv; i++) {
    s = s * 6364136223846793005ull + 1442695040888963407ull;
    if (i < nvals) {
      m->V[i] = vals[i];
    } else { /* random bit patterns of finite doubles */
      uint64_t u = s >> 1;
      double d;
      memcpy(&d, &u, 8);
      m->V[i] = isfinite(d) ? d : (double)(int64_t)s;
    }
  }
  for (int32_t f = 0; f < nf; f++)
    for (int c = 0; c < 3; c++) m->F[3 * f + c] = (f * 7 + c * 13) % nv;
  return m;
}

static void check_exact(const lam_mesh *a, const lam_mesh *b) {
  assert_int_equal(a->nv, b->nv);
  assert_int_equal(a->nf, b->nf);
  for (size_t i = 0; i < 3 * (size_t)a->nv; i++)
    if (memcmp(&a->V[i], &b->V[i], sizeof(double)))
      fail_msg("V[%zu]: wrote %.17g, read %.17g", i, a->V[i], b->V[i]);
  assert_memory_equal(a->F, b->F, 3 * (size_t)a->nf * sizeof(int32_t));
}

static void roundtrip_exact(const lam_mesh *m, const char *ext, lam_mesh_format fmt) {
  char path[4200];
  snprintf(path, sizeof path, "%s/rt.%s", dir, ext);
  assert_int_equal(lam_mesh_write(ctx, m, path, LAM_FMT_AUTO), LAM_OK);
  lam_mesh *r = NULL;
  lam_read_info info;
  int st = lam_mesh_read(ctx, &r, path, LAM_FMT_AUTO, &info);
  if (st) fail_msg("%s: %s", path, lam_errmsg(ctx));
  assert_int_equal(info.format, fmt);
  assert_int_equal(info.binary, fmt == LAM_FMT_PLY);
  assert_int_equal(info.polygons, 0);
  check_exact(m, r);
  lam_mesh_free(r);
  /* the write replaced the file: only it is in the folder */
  assert_int_equal(fx_dir_count(dir), 1);
  unlink(path);
}

static void roundtrip_stl(const lam_mesh *m) {
  char path[4200];
  snprintf(path, sizeof path, "%s/rt.stl", dir);
  assert_int_equal(lam_mesh_write(ctx, m, path, LAM_FMT_STL), LAM_OK);
  lam_mesh *r = NULL;
  lam_read_info info;
  int st = lam_mesh_read(ctx, &r, path, LAM_FMT_AUTO, &info);
  if (st) fail_msg("%s: %s", path, lam_errmsg(ctx));
  assert_int_equal(info.binary, 1);
  assert_int_equal(info.bytes, 84 + 50 * (size_t)m->nf);
  assert_int_equal(r->nf, m->nf);
  assert_int_equal(r->nv, m->nv); /* every vertex is used and distinct in float */
  assert_int_equal(info.stl_welded, 3 * (int64_t)m->nf - m->nv);
  /* the welded ids are a bijection of the original ones */
  int32_t *map = malloc(sizeof *map * (size_t)m->nv);
  for (int32_t i = 0; i < m->nv; i++) map[i] = -1;
  for (size_t k = 0; k < 3 * (size_t)m->nf; k++) {
    int32_t o = m->F[k], w = r->F[k];
    if (map[o] < 0) map[o] = w;
    assert_int_equal(map[o], w);
  }
  for (int32_t i = 0; i < m->nv; i++)
    for (int c = 0; c < 3; c++)
      assert_true(r->V[3 * (size_t)map[i] + c] == (double)(float)m->V[3 * (size_t)i + c]);
  free(map);
  lam_mesh_free(r);
  unlink(path);
}

static void test_bumpy_sphere(void **state) {
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 3, 0.3), LAM_OK);
  roundtrip_exact(m, "off", LAM_FMT_OFF);
  roundtrip_exact(m, "obj", LAM_FMT_OBJ);
  roundtrip_exact(m, "ply", LAM_FMT_PLY);
  roundtrip_stl(m);
  lam_mesh_free(m);
}

static void test_grid_and_torus(void **state) {
  lam_mesh *g = NULL, *t = NULL;
  assert_int_equal(lam_mesh_grid(ctx, &g, 17, 0.25), LAM_OK);
  assert_int_equal(lam_mesh_torus(ctx, &t, 24, 12, 1.0, 0.3), LAM_OK);
  const lam_mesh *ms[2] = {g, t};
  for (int i = 0; i < 2; i++) {
    roundtrip_exact(ms[i], "off", LAM_FMT_OFF);
    roundtrip_exact(ms[i], "obj", LAM_FMT_OBJ);
    roundtrip_exact(ms[i], "ply", LAM_FMT_PLY);
    roundtrip_stl(ms[i]);
  }
  lam_mesh_free(g);
  lam_mesh_free(t);
}

static void test_awkward_values(void **state) {
  lam_mesh *m = awkward_mesh();
  roundtrip_exact(m, "off", LAM_FMT_OFF);
  roundtrip_exact(m, "obj", LAM_FMT_OBJ);
  roundtrip_exact(m, "ply", LAM_FMT_PLY);
  lam_mesh_free(m);
}

/* The writers refuse meshes they would have to index out of bounds or
 * that no reader would take back, and write nothing. */
static void test_write_rejects_bad_mesh(void **state) {
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_grid(ctx, &m, 3, 0), LAM_OK);
  char path[4200];
  snprintf(path, sizeof path, "%s/bad.stl", dir);
  m->F[5] = m->nv;
  assert_int_equal(lam_mesh_write(ctx, m, path, LAM_FMT_AUTO), LAM_EINDEX);
  assert_non_null(strstr(lam_errmsg(ctx), "face 1"));
  m->F[5] = 0;
  m->V[7] = NAN;
  assert_int_equal(lam_mesh_write(ctx, m, path, LAM_FMT_AUTO), LAM_ENONFINITE);
  assert_non_null(strstr(lam_errmsg(ctx), "vertex 2"));
  snprintf(path, sizeof path, "%s/bad.xyz", dir);
  m->V[7] = 0;
  assert_int_equal(lam_mesh_write(ctx, m, path, LAM_FMT_AUTO), LAM_EUNSUPPORTED);
  assert_non_null(strstr(lam_errmsg(ctx), ".xyz"));
  assert_int_equal(fx_dir_count(dir), 0);
  lam_mesh_free(m);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_bumpy_sphere),
      cmocka_unit_test(test_grid_and_torus),
      cmocka_unit_test(test_awkward_values),
      cmocka_unit_test(test_write_rejects_bad_mesh),
  };
  return cmocka_run_group_tests(tests, setup, teardown);
}
