/* test_malformed.c — the malformed-input corpus (tests/data/malformed):
 * every file gives its class's exact status code, a one-line message that
 * names the file and the line (text) or element (binary), and no mesh. */
#include "io_test.h"

#include <errno.h>
#include <sys/stat.h>

static lam_ctx *ctx;

static int setup(void **state) {
  ctx = fx_ctx(LAM_DEVICE_C);
  return 0;
}
static int teardown(void **state) {
  lam_ctx_free(ctx);
  return 0;
}

typedef struct {
  const char *file;
  int code;
  const char *where; /* must occur in the message: ":line:" or the element */
} bad_case;

static const bad_case cases[] = {
    /* OFF */
    {"off_index_out_of_range.off", LAM_EINDEX, ":11: face 3 uses vertex 4"},
    {"off_nan.off", LAM_ENONFINITE, ":4: vertex 1"},
    {"off_count_mismatch.off", LAM_ECOUNT, ":7:"},
    {"off_count_absurd.off", LAM_ECOUNT, ":2:"},
    {"off_count_int32.off", LAM_ECOUNT, ":2:"},
    {"off_truncated.off", LAM_ETRUNCATED, ":8: the file ends in face 1"},
    {"off_zero_faces.off", LAM_EEMPTY, ":2:"},
    {"off_bad_token.off", LAM_EFORMAT, ":4: vertex 1"},
    {"off_bad_header.off", LAM_EFORMAT, ":1:"},
    {"off_two_vertex_face.off", LAM_EFORMAT, ":7: face 1"},
    {"off_binary.off", LAM_EUNSUPPORTED, ":1:"},
    /* OBJ */
    {"obj_index_out_of_range.obj", LAM_EINDEX, ":5: face uses vertex 4"},
    {"obj_negative_index.obj", LAM_EINDEX, ":3: face uses vertex -3"},
    {"obj_index_zero.obj", LAM_EINDEX, ":4: face uses vertex 0"},
    {"obj_nan.obj", LAM_ENONFINITE, ":2: vertex 2"},
    {"obj_inf.obj", LAM_ENONFINITE, ":3: vertex 3"},
    {"obj_no_faces.obj", LAM_EEMPTY, "no faces"},
    {"obj_bad_token.obj", LAM_EFORMAT, ":4:"},
    {"obj_unknown_keyword.obj", LAM_EFORMAT, ":4: unknown OBJ keyword 'foo'"},
    {"obj_two_vertex_face.obj", LAM_EFORMAT, ":4: face has 2 vertices"},
    {"obj_short_vertex.obj", LAM_EFORMAT, ":1: vertex 1"},
    {"obj_empty.obj", LAM_EEMPTY, "empty"},
    /* PLY, ascii */
    {"ply_ascii_index_out_of_range.ply", LAM_EINDEX, ":13: face 0 uses vertex 3"},
    {"ply_ascii_nan.ply", LAM_ENONFINITE, ":11: vertex 1"},
    {"ply_ascii_extra_data.ply", LAM_ECOUNT, ":14:"},
    {"ply_ascii_truncated.ply", LAM_ETRUNCATED, ":13: the file ends in face 0"},
    {"ply_ascii_bad_token.ply", LAM_EFORMAT, ":11: vertex 1"},
    {"ply_ascii_two_vertex_face.ply", LAM_EFORMAT, ":13: face 0 has 2 vertices"},
    {"ply_ascii_count_absurd.ply", LAM_ECOUNT, ":3: the header announces 100000000 vertex"},
    {"ply_zero_faces.ply", LAM_EEMPTY, ":7:"},
    {"ply_no_face_element.ply", LAM_EEMPTY, "no face element"},
    {"ply_bad_type.ply", LAM_EFORMAT, ":5: unknown property type 'flaot'"},
    {"ply_no_z.ply", LAM_EFORMAT, ":3: the vertex element has no 'z'"},
    {"ply_bad_header.ply", LAM_EFORMAT, ":2:"},
    {"ply_header_truncated.ply", LAM_ETRUNCATED, ":5:"},
    /* PLY, binary */
    {"ply_index_out_of_range.ply", LAM_EINDEX, ": face 2 uses vertex 4"},
    {"ply_be_index_negative.ply", LAM_EINDEX, ": face 3 uses vertex -1"},
    {"ply_nan.ply", LAM_ENONFINITE, ": vertex 2"},
    {"ply_truncated.ply", LAM_ETRUNCATED, ": the file ends in face 3 of 4"},
    {"ply_truncated_vertices.ply", LAM_ETRUNCATED, ": the file ends in vertex 2 of 4"},
    {"ply_extra_data.ply", LAM_ECOUNT, ": 4 bytes after the last element"},
    {"ply_count_absurd.ply", LAM_ECOUNT, ":3:"},
    {"ply_count_absurd_small.ply", LAM_ECOUNT, ":3: the header announces 100000000 vertex"},
    {"ply_two_vertex_face.ply", LAM_EFORMAT, ": face 2 has 2 vertices"},
    {"ply_zero_faces_bin.ply", LAM_EEMPTY, ":7:"},
    /* STL */
    {"stl_ascii_nan.stl", LAM_ENONFINITE, ":6:"},
    {"stl_ascii_truncated.stl", LAM_ETRUNCATED, ":6:"},
    {"stl_ascii_no_endsolid.stl", LAM_ETRUNCATED, ":9:"},
    {"stl_ascii_bad_token.stl", LAM_EFORMAT, ":6: expected a number, got 'one'"},
    {"stl_ascii_two_vertex_facet.stl", LAM_EFORMAT, ":2: facet with 2 vertices"},
    {"stl_ascii_empty.stl", LAM_EEMPTY, "no facets"},
    {"stl_tiny.stl", LAM_ETRUNCATED, "5 bytes"},
    {"stl_truncated.stl", LAM_ETRUNCATED, ": the file ends in triangle 2 of 3"},
    {"stl_solid_truncated.stl", LAM_ETRUNCATED, ": the file ends in triangle 2 of 3"},
    {"stl_count_mismatch.stl", LAM_ECOUNT, "announces 3 triangles"},
    {"stl_count_absurd.stl", LAM_ECOUNT, "announces 1000000000 triangles"},
    {"stl_inf.stl", LAM_ENONFINITE, ": triangle 1"},
    {"stl_zero_triangles.stl", LAM_EEMPTY, "no triangles"},
    /* dispatch */
    {"unknown.xyz", LAM_EUNSUPPORTED, "'.xyz'"},
};

static void expect_fail(const char *path, int code, const char *where) {
  lam_mesh *m = (lam_mesh *)&m; /* must come back NULL */
  lam_read_info info;
  lam_errclear(ctx);
  int st = lam_mesh_read(ctx, &m, path, LAM_FMT_AUTO, &info);
  const char *msg = lam_errmsg(ctx);
  if (st != code)
    fail_msg("%s: status %d (%s), expected %d: %s", path, st, lam_strerror(st), code, msg);
  assert_null(m);
  assert_int_equal(lam_errcode(ctx), code);
  if (strncmp(msg, path, strlen(path)))
    fail_msg("%s: the message does not start with the file: %s", path, msg);
  if (!strstr(msg, where)) fail_msg("%s: the message lacks \"%s\": %s", path, where, msg);
  if (strchr(msg, '\n')) fail_msg("%s: the message is not one line: %s", path, msg);
}

static void test_corpus(void **state) {
  for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
    char name[256];
    snprintf(name, sizeof name, "malformed/%s", cases[i].file);
    expect_fail(fx_data_path(name), cases[i].code, cases[i].where);
  }
}

/* Every file of the corpus folder is in the table (a new file without an
 * expectation would silently test nothing). */
static void test_corpus_complete(void **state) {
  char cmd[4300];
  snprintf(cmd, sizeof cmd, "ls %s", fx_data_path("malformed"));
  FILE *p = popen(cmd, "r");
  assert_non_null(p);
  char line[512];
  int listed = 0;
  while (fgets(line, sizeof line, p)) {
    line[strcspn(line, "\n")] = 0;
    if (strstr(line, ".py")) continue;
    int found = 0;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++)
      found |= !strcmp(cases[i].file, line);
    if (!found) fail_msg("malformed/%s has no expectation in test_malformed.c", line);
    listed++;
  }
  pclose(p);
  assert_int_equal(listed, (int)(sizeof cases / sizeof cases[0]));
}

static void test_cannot_open(void **state) {
  const char *dir = fx_tmpdir();
  char path[4200];
  snprintf(path, sizeof path, "%s/missing.off", dir);
  expect_fail(path, LAM_EIO, "No such file");
  assert_int_equal(lam_errbackend(ctx), ENOENT);
  snprintf(path, sizeof path, "%s/folder.ply", dir);
  assert_int_equal(mkdir(path, 0755), 0);
  expect_fail(path, LAM_EIO, "directory");
  fx_rmdir(dir);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_corpus),
      cmocka_unit_test(test_corpus_complete),
      cmocka_unit_test(test_cannot_open),
  };
  return cmocka_run_group_tests(tests, setup, teardown);
}
