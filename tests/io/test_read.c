/* test_read.c — every syntax feature of the four readers, on hand-written
 * files (tests/data/valid) and on binary files built here byte by byte. */
#include "io_test.h"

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

static lam_mesh *read_ok(const char *path, lam_read_info *info) {
  lam_mesh *m = NULL;
  int st = lam_mesh_read(ctx, &m, path, LAM_FMT_AUTO, info);
  if (st != LAM_OK) fail_msg("%s: status %d: %s", path, st, lam_errmsg(ctx));
  assert_non_null(m);
  return m;
}

static void expect_faces(const lam_mesh *m, const int32_t *F, int32_t nf) {
  assert_int_equal(m->nf, nf);
  for (int32_t i = 0; i < 3 * nf; i++)
    if (m->F[i] != F[i]) fail_msg("F[%d] = %d, expected %d", i, m->F[i], F[i]);
}

static void expect_vertex(const lam_mesh *m, int32_t i, double x, double y, double z) {
  assert_true(i < m->nv);
  const double *v = m->V + 3 * i;
  if (v[0] != x || v[1] != y || v[2] != z)
    fail_msg("vertex %d = (%g %g %g), expected (%g %g %g)", i, v[0], v[1], v[2], x, y, z);
}

static void test_off_comments_quads(void **state) {
  lam_read_info info;
  lam_mesh *m = read_ok(fx_data_path("valid/cube_quads.off"), &info);
  assert_int_equal(info.format, LAM_FMT_OFF);
  assert_int_equal(info.binary, 0);
  assert_int_equal(m->nv, 8);
  assert_int_equal(info.polygons, 6);
  assert_int_equal(info.triangles_added, 6);
  const int32_t F[] = {0, 3, 2, 0, 2, 1, 4, 5, 6, 4, 6, 7, 0, 1, 5, 0, 5, 4,
                       1, 2, 6, 1, 6, 5, 2, 3, 7, 2, 7, 6, 3, 0, 4, 3, 4, 7};
  expect_faces(m, F, 12);
  expect_vertex(m, 4, 0, 0, 1);
  expect_vertex(m, 6, 1, 1, 1);
  lam_mesh_free(m);
}

static void test_coff_pentagon(void **state) {
  lam_read_info info;
  lam_mesh *m = read_ok(fx_data_path("valid/coff_pentagon.off"), &info);
  assert_int_equal(m->nv, 6);
  assert_int_equal(info.polygons, 1);
  assert_int_equal(info.triangles_added, 2);
  const int32_t F[] = {0, 1, 2, 0, 2, 3, 0, 3, 4, 0, 5, 1};
  expect_faces(m, F, 4);
  expect_vertex(m, 2, 1.5, 1, 0);
  expect_vertex(m, 5, 0.5, 0.5, -1);
  lam_mesh_free(m);
}

/* Signed area of triangle f of m in the xy plane. */
static double xy_area(const lam_mesh *m, int32_t f) {
  const double *a = m->V + 3 * m->F[3 * f], *b = m->V + 3 * m->F[3 * f + 1],
               *c = m->V + 3 * m->F[3 * f + 2];
  return 0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]));
}

/* A concave pentagon (counter-clockwise, area 2.5) and the same clockwise
 * are ear-clipped: every triangle turns the polygon's way and they cover
 * its area exactly (the fan would fold); a convex quad keeps its fan. The
 * same in OFF, OBJ and PLY. */
static void test_concave_polygons(void **state) {
  const char *dir = fx_tmpdir();
  const char *pts = "0 0 0\n2 0 0\n2 2 0\n1 0.5 0\n0 2 0\n5 0 0\n6 0 0\n6 1 0\n5 1 0\n";
  char off[512], obj[512], ply[768];
  snprintf(off, sizeof off, "OFF\n9 3 0\n%s5 0 1 2 3 4\n5 4 3 2 1 0\n4 5 6 7 8\n", pts);
  char objv[256] = "", *o = objv;
  for (const char *p = pts; *p;) {
    const char *nl = strchr(p, '\n');
    o += sprintf(o, "v %.*s\n", (int)(nl - p), p);
    p = nl + 1;
  }
  snprintf(obj, sizeof obj, "%sf 1 2 3 4 5\nf 5 4 3 2 1\nf 6 7 8 9\n", objv);
  snprintf(ply, sizeof ply, "ply\nformat ascii 1.0\nelement vertex 9\nproperty float x\n"
           "property float y\nproperty float z\nelement face 3\nproperty list uchar int "
           "vertex_indices\nend_header\n%s5 0 1 2 3 4\n5 4 3 2 1 0\n4 5 6 7 8\n", pts);
  const char *names[3] = {"concave.off", "concave.obj", "concave.ply"};
  const char *texts[3] = {off, obj, ply};
  for (int k = 0; k < 3; k++) {
    lam_read_info info;
    lam_mesh *m = read_ok(iot_file(dir, names[k], texts[k], strlen(texts[k])), &info);
    assert_int_equal(m->nf, 3 + 3 + 2);
    assert_int_equal(info.polygons, 3);
    assert_int_equal(info.polygons_folded, 0);
    for (int p = 0; p < 2; p++) { /* counter-clockwise, then clockwise */
      double sum = 0, sign = p ? -1 : 1;
      for (int32_t f = 3 * p; f < 3 * p + 3; f++) {
        double a = sign * xy_area(m, f);
        if (!(a > 0)) fail_msg("%s: polygon %d, triangle %d folds (area %g)", names[k], p, f, a);
        sum += a;
        for (int c = 0; c < 3; c++) assert_true(m->F[3 * f + c] < 5);
      }
      assert_true(fabs(sum - 2.5) < 1e-12);
    }
    const int32_t quad[] = {5, 6, 7, 5, 7, 8};
    for (int e = 0; e < 6; e++) assert_int_equal(m->F[18 + e], quad[e]);
    lam_mesh_free(m);
  }
  fx_rmdir(dir);
}

/* A file of many large concave polygons (stars of 2048 corners): the
 * first are ear-clipped, then the reader's work budget runs out and the
 * rest keep their fan, counted as folded, instead of the read taking
 * minutes (ear clipping is quadratic to cubic in the corners). */
static void test_polygon_budget(void **state) {
  (void)state;
  const char *dir = fx_tmpdir();
  enum { N = 2048, NP = 120 };
  size_t cap = (size_t)N * 40 + (size_t)NP * N * 6 + 64, len = 0;
  char *text = malloc(cap);
  assert_non_null(text);
  for (int i = 0; i < N; i++) {
    double a = 2 * 3.141592653589793 * i / N, r = 1 + 0.9 * (i % 2);
    len += (size_t)snprintf(text + len, cap - len, "v %.9f %.9f 0\n", r * cos(a), r * sin(a));
  }
  for (int p = 0; p < NP; p++) {
    len += (size_t)snprintf(text + len, cap - len, "f");
    for (int i = 0; i < N; i++) len += (size_t)snprintf(text + len, cap - len, " %d", i + 1);
    len += (size_t)snprintf(text + len, cap - len, "\n");
  }
  lam_read_info info;
  lam_mesh *m = read_ok(iot_file(dir, "stars.obj", text, len), &info);
  free(text);
  assert_int_equal(info.polygons, NP);
  print_message("%lld of %d star polygons kept their folding fan\n",
                (long long)info.polygons_folded, NP);
  assert_true(info.polygons_folded > 0 && info.polygons_folded < NP);
  for (int32_t f = 0; f < N - 2; f++) /* the first star is clipped: nothing folds */
    if (!(xy_area(m, f) > 0)) fail_msg("triangle %d of the first star folds", f);
  lam_mesh_free(m);
  fx_rmdir(dir);
}

/* NOFF: six values per vertex, here split over lines; a face split too. */
static void test_noff_split(void **state) {
  lam_mesh *m = read_ok(fx_data_path("valid/noff_split.off"), NULL);
  assert_int_equal(m->nv, 4);
  expect_vertex(m, 1, 1, 0, 0);
  expect_vertex(m, 2, 0, 1, 0);
  expect_vertex(m, 3, 1, 1, 0);
  const int32_t F[] = {0, 1, 2, 1, 3, 2};
  expect_faces(m, F, 2);
  lam_mesh_free(m);
}

static void test_obj_features(void **state) {
  lam_read_info info;
  lam_mesh *m = read_ok(fx_data_path("valid/features.obj"), &info);
  assert_int_equal(info.format, LAM_FMT_OBJ);
  assert_int_equal(m->nv, 9);
  expect_vertex(m, 1, 1, 0, 0);   /* w ignored */
  expect_vertex(m, 3, 0, 1, 0);   /* colour ignored */
  expect_vertex(m, 8, 2.5, 1.5, 0);
  /* v/vt/vn, v//vn, negative v/vt quad, plain pentagon */
  const int32_t F[] = {0, 1, 2, 0, 2, 3, 1, 4, 5, 1, 5, 3, 4, 6, 8, 4, 8, 7, 4, 7, 5};
  expect_faces(m, F, 7);
  assert_int_equal(info.polygons, 2);
  assert_int_equal(info.triangles_added, 3);
  lam_mesh_free(m);
}

static void test_ply_ascii_shuffled(void **state) {
  lam_read_info info;
  lam_mesh *m = read_ok(fx_data_path("valid/ascii_shuffled.ply"), &info);
  assert_int_equal(info.format, LAM_FMT_PLY);
  assert_int_equal(info.binary, 0);
  assert_int_equal(m->nv, 5);
  expect_vertex(m, 0, 0, 0, 0.5);
  expect_vertex(m, 2, 1, 1, 0.5);
  expect_vertex(m, 4, 0.5, 0.5, -1);
  const int32_t F[] = {0, 1, 2, 0, 2, 3, 0, 1, 4, 1, 2, 4};
  expect_faces(m, F, 4);
  assert_int_equal(info.polygons, 1);
  assert_int_equal(info.triangles_added, 1);
  lam_mesh_free(m);
}

/* The same mesh in binary, little- or big-endian: shuffled properties of
 * mixed types, an extra element with a list before the faces, a face
 * element with a scalar before the list, an extra element at the end. */
static const double bin_V[5][3] = {{0, 0, 0.5}, {1, 0, 0.5}, {1, 1, 0.5}, {0, 1, 0.5}, {0.5, 0.5, -1}};

static void build_binary_ply(iot_buf *w, int be, int ctype_sz, const char *ctype,
                             int itype_sz, const char *itype) {
  w->be = be;
  char hdr[1024];
  snprintf(hdr, sizeof hdr,
           "ply\nformat %s 1.0\ncomment built by test_read.c\n"
           "element vertex 5\nproperty uchar red\nproperty float y\nproperty double x\n"
           "property int16 s\nproperty float32 z\n"
           "element edge 2\nproperty list uchar int verts\nproperty float w\n"
           "element face 3\nproperty int flags\nproperty list %s %s vertex_indices\n"
           "property list uint8 float texcoord\n"
           "element tail 3\nproperty double q\nend_header\n",
           be ? "binary_big_endian" : "binary_little_endian", ctype, itype);
  iot_str(w, hdr);
  for (int i = 0; i < 5; i++) {
    iot_uint(w, 200 + i, 1);
    iot_f32(w, (float)bin_V[i][1]);
    iot_f64(w, bin_V[i][0]);
    iot_uint(w, (uint64_t)(-7 - i) & 0xffff, 2);
    iot_f32(w, (float)bin_V[i][2]);
  }
  for (int e = 0; e < 2; e++) { /* edges: lists of 2 and 3 ints */
    iot_uint(w, 2 + e, 1);
    for (int k = 0; k < 2 + e; k++) iot_uint(w, (uint64_t)k, 4);
    iot_f32(w, 1.5f);
  }
  const int faces[3][5] = {{4, 0, 1, 2, 3}, {3, 0, 1, 4, 0}, {3, 1, 2, 4, 0}};
  for (int f = 0; f < 3; f++) {
    iot_uint(w, 0xdeadbeef, 4);
    iot_uint(w, (uint64_t)faces[f][0], ctype_sz);
    for (int k = 0; k < faces[f][0]; k++) iot_uint(w, (uint64_t)faces[f][1 + k], itype_sz);
    iot_uint(w, (uint64_t)(2 * f), 1);
    for (int k = 0; k < 2 * f; k++) iot_f32(w, 0.25f);
  }
  for (int k = 0; k < 3; k++) iot_f64(w, -1.0);
}

static void check_binary_mesh(const char *path) {
  lam_read_info info;
  lam_mesh *m = read_ok(path, &info);
  assert_int_equal(info.binary, 1);
  assert_int_equal(m->nv, 5);
  for (int i = 0; i < 5; i++) expect_vertex(m, i, bin_V[i][0], bin_V[i][1], bin_V[i][2]);
  const int32_t F[] = {0, 1, 2, 0, 2, 3, 0, 1, 4, 1, 2, 4};
  expect_faces(m, F, 4);
  assert_int_equal(info.polygons, 1);
  assert_int_equal(info.triangles_added, 1);
  lam_mesh_free(m);
}

static void test_ply_binary_variants(void **state) {
  const char *dir = fx_tmpdir();
  static const struct { int be, csz; const char *ct; int isz; const char *it; } v[] = {
      {0, 1, "uchar", 4, "int"},   {1, 1, "uchar", 4, "int"},     {0, 4, "int", 4, "uint"},
      {1, 2, "ushort", 4, "uint"}, {0, 1, "uint8", 2, "ushort"},  {1, 4, "uint32", 1, "uchar"},
      {0, 2, "int16", 4, "int32"}, {1, 1, "char", 2, "short"}};
  for (size_t i = 0; i < sizeof v / sizeof v[0]; i++) {
    iot_buf w = {0};
    build_binary_ply(&w, v[i].be, v[i].csz, v[i].ct, v[i].isz, v[i].it);
    char name[64];
    snprintf(name, sizeof name, "variant%zu.ply", i);
    check_binary_mesh(iot_file(dir, name, w.b, w.n));
    free(w.b);
  }
  fx_rmdir(dir);
}

/* Vertex coordinates of integer and double types, the faces first. */
static void test_ply_faces_first_int_coords(void **state) {
  const char *dir = fx_tmpdir();
  iot_buf w = {0};
  iot_str(&w, "ply\r\nformat binary_little_endian 1.0\r\nelement face 1\r\n"
              "property list uchar uint vertex_index\r\nelement vertex 3\r\n"
              "property short x\r\nproperty uint y\r\nproperty char z\r\nend_header\r\n");
  iot_uint(&w, 3, 1);
  for (int k = 0; k < 3; k++) iot_uint(&w, (uint64_t)(2 - k), 4);
  const int xyz[3][3] = {{-3, 4, -5}, {300, 70000, 127}, {0, 1, -128}};
  for (int i = 0; i < 3; i++) {
    iot_uint(&w, (uint64_t)xyz[i][0] & 0xffff, 2);
    iot_uint(&w, (uint64_t)xyz[i][1], 4);
    iot_uint(&w, (uint64_t)xyz[i][2] & 0xff, 1);
  }
  lam_mesh *m = read_ok(iot_file(dir, "ints.ply", w.b, w.n), NULL);
  for (int i = 0; i < 3; i++) expect_vertex(m, i, xyz[i][0], xyz[i][1], xyz[i][2]);
  const int32_t F[] = {2, 1, 0};
  expect_faces(m, F, 1);
  lam_mesh_free(m);
  free(w.b);
  fx_rmdir(dir);
}

static void test_stl_ascii(void **state) {
  lam_read_info info;
  lam_mesh *m = read_ok(fx_data_path("valid/ascii_polygon.stl"), &info);
  assert_int_equal(info.format, LAM_FMT_STL);
  assert_int_equal(info.binary, 0);
  assert_int_equal(m->nv, 9);
  assert_int_equal(info.stl_welded, 15 - 9);
  assert_int_equal(info.polygons, 1);
  assert_int_equal(info.triangles_added, 1);
  const int32_t F[] = {0, 1, 2, 0, 2, 3, 1, 4, 5, 1, 5, 2, 6, 7, 8};
  expect_faces(m, F, 5);
  expect_vertex(m, 2, 1, 1, 0); /* -0.0 welded with 0 */
  expect_vertex(m, 5, 2, 1, 0);
  lam_mesh_free(m);
}

/* Two triangles sharing an edge; the binary header says "solid". */
static void build_binary_stl(iot_buf *w, const char *header80) {
  unsigned char hdr[80];
  memset(hdr, ' ', 80);
  memcpy(hdr, header80, strlen(header80));
  iot_bytes(w, hdr, 80);
  iot_uint(w, 2, 4);
  const float t[2][9] = {{0, 0, 0, 1, 0, 0, 0, 1, 0}, {1, 0, 0, 1, 1, 0, 0, 1, 0}};
  for (int f = 0; f < 2; f++) {
    for (int k = 0; k < 3; k++) iot_f32(w, k == 2 ? 1.0f : 0.0f);
    for (int k = 0; k < 9; k++) iot_f32(w, t[f][k]);
    iot_uint(w, 0, 2);
  }
}

static void test_stl_binary(void **state) {
  const char *dir = fx_tmpdir();
  const char *headers[] = {"solid binary but says solid\nfacet normal", "plain binary header"};
  for (int h = 0; h < 2; h++) {
    iot_buf w = {0};
    build_binary_stl(&w, headers[h]);
    assert_int_equal(w.n, 84 + 2 * 50);
    lam_read_info info;
    lam_mesh *m = read_ok(iot_file(dir, "two.stl", w.b, w.n), &info);
    assert_int_equal(info.binary, 1);
    assert_int_equal(m->nv, 4);
    assert_int_equal(info.stl_welded, 2);
    const int32_t F[] = {0, 1, 2, 1, 3, 2};
    expect_faces(m, F, 2);
    expect_vertex(m, 3, 1, 1, 0);
    lam_mesh_free(m);
    free(w.b);
  }
  fx_rmdir(dir);
}

/* The format argument overrides the extension. */
static void test_explicit_format(void **state) {
  const char *dir = fx_tmpdir();
  size_t n;
  unsigned char *b = iot_slurp(fx_data_path("valid/features.obj"), &n);
  const char *path = iot_file(dir, "features.txt", b, n);
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_read(ctx, &m, path, LAM_FMT_AUTO, NULL), LAM_EUNSUPPORTED);
  assert_null(m);
  assert_int_equal(lam_mesh_read(ctx, &m, path, LAM_FMT_OBJ, NULL), LAM_OK);
  assert_int_equal(m->nf, 7);
  lam_mesh_free(m);
  /* and extensions are case-insensitive */
  path = iot_file(dir, "FEATURES.OBJ", b, n);
  assert_int_equal(lam_mesh_read(ctx, &m, path, LAM_FMT_AUTO, NULL), LAM_OK);
  lam_mesh_free(m);
  free(b);
  fx_rmdir(dir);
}

/* A real mesh: CGAL's fandisk has the paper's counts. */
static void test_cgal_fandisk(void **state) {
  lam_mesh *m = fx_cgal("fandisk.off");
  if (!m) skip();
  assert_int_equal(m->nv, 6475);
  assert_int_equal(m->nf, 12946);
  lam_mesh_free(m);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_off_comments_quads),
      cmocka_unit_test(test_coff_pentagon),
      cmocka_unit_test(test_concave_polygons),
      cmocka_unit_test(test_polygon_budget),
      cmocka_unit_test(test_noff_split),
      cmocka_unit_test(test_obj_features),
      cmocka_unit_test(test_ply_ascii_shuffled),
      cmocka_unit_test(test_ply_binary_variants),
      cmocka_unit_test(test_ply_faces_first_int_coords),
      cmocka_unit_test(test_stl_ascii),
      cmocka_unit_test(test_stl_binary),
      cmocka_unit_test(test_explicit_format),
      cmocka_unit_test(test_cgal_fandisk),
  };
  return cmocka_run_group_tests(tests, setup, teardown);
}
