/* test_job.c — job files (jobs/job.h): one malformed job per error class
 * (message and "nothing written"), task expansion and output naming, a
 * 3-task run against direct engine calls and the CLI, a corrupt input
 * failing alone, and compatible re-targeting round trips. */
#include "fixtures.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "jobs/job.h"
#include "jobs/job_priv.h" /* lam__sha256 */
#include "jobs/recipe.h"

static const char *RECIPE = "\"implicit:t=1\", \"implicit:t=2\"";

static void write_text(const char *dir, const char *name, const char *text) {
  char p[4096];
  snprintf(p, sizeof p, "%s/%s", dir, name);
  FILE *f = fopen(p, "w");
  assert_non_null(f);
  fputs(text, f);
  fclose(f);
}

static const char *job_path(const char *dir, const char *name) {
  static char p[4096];
  snprintf(p, sizeof p, "%s/%s", dir, name);
  return p;
}

static void write_mesh_file(lam_ctx *ctx, const lam_mesh *m, const char *dir, const char *name) {
  assert_int_equal(lam_mesh_write(ctx, m, job_path(dir, name), LAM_FMT_AUTO), LAM_OK);
}

/* Loads a job that must fail; the error must contain `want`, and the folder
 * must hold exactly `nfiles` entries afterwards (nothing written). */
static void expect_error(const char *dir, const char *json, const char *want, int nfiles) {
  write_text(dir, "job.json", json);
  lam_job *j = (lam_job *)0x1;
  char err[1024];
  int rc = lam_job_load(job_path(dir, "job.json"), &j, err, sizeof err);
  if (rc == 0 || !strstr(err, want)) {
    print_error("job:\n%s\nerror: '%s'\nwanted: '%s'\n", json, err, want);
    fail();
  }
  assert_null(j);
  for (const char *c = err; *c; c++) /* one line, no terminal escapes */
    assert_false((unsigned char)*c < 0x20 || *c == 0x7f);
  assert_int_equal(fx_dir_count(dir), nfiles);
}

/* expect_error on a job whose source (a 2-level decomposition) gets the
 * edits `edits` (the items of a JSON list), then one retarget step. */
static void expect_source_error(const char *dir, const char *edits, const char *want, int nfiles) {
  char buf[4096];
  snprintf(buf, sizeof buf, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"source\": {\"mesh\": \"builtin:bumpy_sphere:1\", \"decompose\": [%s], \"edits\": [%s]}, \"steps\": [{\"kind\": \"retarget\"}]}", RECIPE, edits);
  expect_error(dir, buf, want, nfiles);
}

/* expect_error on a job that decomposes, then deforms by `deform` (the
 * body of a JSON object). */
static void expect_deform_error(const char *dir, const char *deform, const char *want, int nfiles) {
  char buf[4096];
  snprintf(buf, sizeof buf, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"decompose\", \"recipe\": [%s]}, {\"kind\": \"deform\", \"deform\": {%s}}]}", RECIPE, deform);
  expect_error(dir, buf, want, nfiles);
}

static void test_malformed(void **state) {
  (void)state;
  const char *d = fx_tmpdir();
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_sphere(ctx, &m, 1, 1.0), LAM_OK);
  write_mesh_file(ctx, m, d, "a.off");
  mkdir(job_path(d, "sub"), 0777);
  write_mesh_file(ctx, m, d, "sub/a.off");
  write_text(d, "list.txt", "a.off\n# comment\n\nmissing.off\n");
  lam_stack *st = NULL; /* a given source stack of 2 levels, and a foreign one */
  assert_true(lam_decompose_implicit(ctx, &st, m, 2, 1.0) >= 0);
  assert_int_equal(lam_stack_write(ctx, st, job_path(d, "s.h5"), NULL), LAM_OK);
  lam_stack_free(st);
  write_text(d, "bad.h5", "not a stack\n");
  write_text(d, "ids.txt", "0 1 2\n");
  int n = 7; /* a.off sub list.txt s.h5 bad.h5 ids.txt job.json */
  char buf[4096], path[4096];
  /* syntax: file:line:column */
  expect_error(d, "{\n  \"inputs\": [\"a.off\",\n  ]\n}\n", "job.json:3:3:", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"inputs\": []}", "job.json:1:", n);
  /* unknown keys, at every level */
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"rebuild\"}], \"wat\": 1}",
               "job.json: (top level).wat: unknown key (expected one of: description, inputs", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"compose\", \"wieght\": 1}]}",
               "job.json: steps[0].wieght: unknown key", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"rebuild\", \"recipe\": []}]}",
               "job.json: steps[0].recipe: not a key of a rebuild step", n);
  /* wrong types and missing keys */
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"limits\": {\"threads\": \"2\"}, \"steps\": [{\"kind\": \"rebuild\"}]}",
               "job.json: limits.threads: must be an integer (got a string)", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"block_size\": 0, \"steps\": [{\"kind\": \"rebuild\"}]}",
               "job.json: block_size: 0 is out of range [1, 1000000]", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}}", "job.json: steps: missing", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"smooth\"}]}",
               "job.json: steps[0].kind: 'smooth' is not one of: decompose, encode, compose", n);
  char longjob[1024];
  snprintf(longjob, sizeof longjob, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\", \"pattern\": "
           "\"%0240d.ply\"}, \"steps\": [{\"kind\": \"rebuild\"}]}", 0);
  expect_error(d, longjob, "the file name is 244 bytes, outputs may have at most 230", n);
  /* a quoted value with a line break and an escape sequence stays one line */
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"re\\nbuild\\u001b[31m\"}]}",
               "job.json: steps[0].kind: 're build?[31m' is not one of", n);
  /* missing files, empty globs, manifests */
  expect_error(d, "{\"inputs\": [\"a.off\", \"nope.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"rebuild\"}]}",
               "job.json: inputs[1]: '", n);
  snprintf(path, sizeof path, "%s/nope.off' does not exist", d);
  expect_error(d, "{\"inputs\": [\"a.off\", \"nope.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"rebuild\"}]}", path, n);
  expect_error(d, "{\"inputs\": {\"glob\": \"*.ply\"}, \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"rebuild\"}]}",
               "/*.ply' matches no file", n);
  expect_error(d, "{\"inputs\": {\"manifest\": \"list.txt\"}, \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"rebuild\"}]}",
               "list.txt:4: '", n);
  expect_error(d, "{\"inputs\": {\"manifest\": \"sub\"}, \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"rebuild\"}]}",
               "/sub' is not a file (a list of mesh paths", n);
  expect_error(d, "{\"inputs\": [\"builtin:cube:3\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"rebuild\"}]}",
               "job.json: inputs[0]: 'builtin:cube:3': unknown builtin", n);
  expect_error(d, "{\"inputs\": [\"builtin:sphere:2@twist=x\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"rebuild\"}]}",
               "modifier value must be a number", n);
  /* impossible parameters */
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"decompose\", \"recipe\": [\"implicit:t=1\"]}, {\"kind\": \"compose\", \"weights\": {\"0\": -1}}]}",
               "job.json: steps[1].weights.0: weight -1 out of range [0, 100]", n);
  snprintf(buf, sizeof buf, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"decompose\", \"recipe\": [%s]}, {\"kind\": \"compose\", \"levels\": [0, 2]}]}", RECIPE);
  expect_error(d, buf, "job.json: steps[1].levels[1]: level 2 out of range (the stack has 2 levels)", n);
  snprintf(buf, sizeof buf, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"decompose\", \"recipe\": [%s]}, {\"kind\": \"compose\", \"levels\": [1, 1]}]}", RECIPE);
  expect_error(d, buf, "job.json: steps[1].levels[1]: level 1 is listed twice", n);
  snprintf(buf, sizeof buf, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"decompose\", \"recipe\": [%s]}, {\"kind\": \"compose\", \"weights\": {\"0\": 1, \"00\": 2}}]}", RECIPE);
  expect_error(d, buf, "job.json: steps[1].weights.00: key must be a level index (plain digits", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"decompose\", \"recipe\": [\"nosuchsmoother:x=1\"]}]}",
               "job.json: steps[0].recipe[0] 'nosuchsmoother:x=1': unknown smoother", n);
  expect_source_error(d, "{\"op\": \"extract\", \"level\": 0, \"region\": \"sphere:0,0,1\"}",
                      "job.json: source.edits[0].region: bad region 'sphere:0,0,1'", n);
  expect_source_error(d, "{\"op\": \"remove\", \"level\": 0}, {\"op\": \"weight\", \"level\": 1, \"value\": 2}",
                      "job.json: source.edits[1].level: level 1 out of range (the stack has 1 level)", n);
  snprintf(buf, sizeof buf, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"source\": {\"mesh\": \"builtin:bumpy_sphere:1\", \"decompose\": [%s]}, \"steps\": [{\"kind\": \"retarget\", \"variants\": [{\"name\": \"a\"}, {\"name\": \"b\", \"levels\": [3]}]}]}", RECIPE);
  expect_error(d, buf, "job.json: steps[0].variants[1].levels[0]: level 3 out of range (the stack has 2 levels)", n);
  snprintf(buf, sizeof buf, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\", \"pattern\": \"{stem}.ply\"}, \"source\": {\"mesh\": \"builtin:bumpy_sphere:1\", \"decompose\": [%s]}, \"steps\": [{\"kind\": \"retarget\", \"variants\": [{\"name\": \"a\"}, {\"name\": \"b\"}]}]}", RECIPE);
  expect_error(d, buf, "job.json: output.pattern: '{stem}.ply' has no {variant} but step 'retarget' has 2 variants", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"retarget\"}]}",
               "job.json: steps[0]: retarget needs a \"source\" section", n);
  /* a given source stack is read for its header before any work */
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"source\": {\"stack\": \"bad.h5\"}, \"steps\": [{\"kind\": \"retarget\"}]}",
               "bad.h5: not an HDF5 file", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"source\": {\"stack\": \"s.h5\"}, \"steps\": [{\"kind\": \"retarget\", \"levels\": [2]}]}",
               "job.json: steps[0].levels[0]: level 2 out of range (the stack has 2 levels)", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"compose\"}]}",
               "job.json: steps[0]: a compose step needs a stack", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\", \"pattern\": \"{stem}.{nope}.ply\"}, \"steps\": [{\"kind\": \"rebuild\"}]}",
               "job.json: output.pattern: '{stem}.{nope}.ply': unknown placeholder", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\", \"pattern\": \"{stem}.xyz\"}, \"steps\": [{\"kind\": \"rebuild\"}]}",
               "job.json: output.pattern: '{stem}.xyz' must end in .off .obj .ply .stl or .hdf", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"rebuild\", \"name\": \"../x\"}]}",
               "job.json: steps[0].name: '../x': use letters, digits", n);
  /* output naming that maps two tasks (or two steps) to one file */
  expect_error(d, "{\"inputs\": [\"a.off\", \"sub/a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"rebuild\"}]}",
               "job.json: output.pattern: tasks 0 and 1 both write '", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"rebuild\"}, {\"kind\": \"rebuild\"}]}",
               "job.json: output.pattern: task 0 writes '", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \".\", \"pattern\": \"{stem}.off\"}, \"steps\": [{\"kind\": \"rebuild\"}]}",
               "job.json: output.pattern: would overwrite the input '", n);
  expect_error(d, "{\"inputs\": [\"a.off\", \"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"rebuild\"}]}",
               "is listed twice (tasks 0 and 1)", n);
  /* files named in step texts and deform regions are the job folder's (the
   * test runs elsewhere), and checked before any work */
  lam_job *ok = NULL;
  char err[1024];
  write_text(d, "job.json", "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"decompose\", \"recipe\": [\"membrane:region=faces:ids.txt\"]}, {\"kind\": \"deform\", \"deform\": {\"handle\": \"faces:ids.txt\", \"translate\": [0, 0, 1]}}]}");
  if (lam_job_load(job_path(d, "job.json"), &ok, err, sizeof err)) fail_msg("%s", err);
  lam_job_free(ok);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"decompose\", \"recipe\": [\"membrane:region=faces:nope.txt\"]}]}",
               "/nope.txt: No such file", n);
  expect_deform_error(d, "\"handle\": \"vertices:nope.txt\", \"translate\": [0, 0, 1]",
                      "steps[1].deform.handle: id list '", n);
  /* parameters no mesh can take */
  expect_deform_error(d, "\"twist\": \"0,1e308\"",
                      "angle 1e+308 degrees is out of range", n);
  expect_deform_error(d, "\"handle\": \"sphere:0,0,1,0.5\", \"translate\": [1e308, 0, 0]",
                      "translation 1e+308 is beyond the coordinates lamina computes in", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\"}, \"steps\": [{\"kind\": \"decompose\", \"recipe\": [\"poisson:sigma=1e-320\"]}]}",
               "must be in [1e-09, 10000]", n);
  expect_error(d, "{\"inputs\": [\"a.off\"], \"output\": {\"dir\": \"o\", \"pattern\": \"{stem}.HDF\"}, \"steps\": [{\"kind\": \"rebuild\"}]}",
               "a VTKHDF file ends in lowercase .hdf", n);
  expect_source_error(d, "{\"op\": \"rename\", \"level\": 0, \"name\": \"a\\u0001b\"}",
                      "source.edits[0].name: the level name has a control character (byte 1)", n);
  expect_source_error(d, "{\"op\": \"remove\", \"level\": 0}, {\"op\": \"remove\", \"level\": 0}, {\"op\": \"collapse\", \"level\": 0}",
                      "collapse 0 needs levels 0 and 1 (the stack has 0 levels here)", n);
  expect_source_error(d, "{\"op\": \"remove\", \"level\": 0}, {\"op\": \"remove\", \"level\": 0}",
                      "the source stack has no levels left after its edits", n);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
  fx_rmdir(d);
}

static lam_job *load_ok(const char *dir, const char *json) {
  write_text(dir, "job.json", json);
  lam_job *j = NULL;
  char err[1024] = "";
  if (lam_job_load(job_path(dir, "job.json"), &j, err, sizeof err)) {
    print_error("unexpected error: %s\n", err);
    fail();
  }
  return j;
}

static void test_expansion(void **state) {
  (void)state;
  const char *d = fx_tmpdir();
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_sphere(ctx, &m, 1, 1.0), LAM_OK);
  const char *names[] = {"c.off", "a.off", "b.ply"};
  for (int k = 0; k < 3; k++)
    write_mesh_file(ctx, m, d, names[k]);
  write_text(d, "list.txt", "# order kept\nc.off\n  b.ply  \na.off\n");
  char want[4096];
  /* glob: sorted by byte order */
  lam_job *j = load_ok(d, "{\"inputs\": {\"glob\": \"*.[op][fl]*\"}, \"output\": {\"dir\": \"out\"}, \"steps\": [{\"kind\": \"rebuild\", \"name\": \"rb\"}]}");
  assert_int_equal(lam_job_ntasks(j), 3);
  const char *sorted[] = {"a.off", "b.ply", "c.off"};
  for (int t = 0; t < 3; t++) {
    snprintf(want, sizeof want, "%s/%s", d, sorted[t]);
    assert_string_equal(lam_job_task_input(j, t), want);
  }
  const char *const *outs;
  assert_int_equal(lam_job_task_outputs(j, 1, &outs), 1);
  snprintf(want, sizeof want, "%s/out/b.rb.ply", d);
  assert_string_equal(outs[0], want);
  snprintf(want, sizeof want, "%s/out", d);
  assert_string_equal(lam_job_output_dir(j), want);
  assert_int_equal(lam_job_block_size(j), 1);
  /* the sphere's 80 faces, from the OFF header, in the model of FORMAT.md */
  assert_true(fabs(lam_job_task_mem_mb(j, 0) - (100 + 80 * (964 + 190 * 1) / 1e6)) < 1e-9);
  char hash[65];
  strcpy(hash, lam_job_hash(j));
  assert_int_equal(strlen(hash), 64);
  lam_job_free(j);
  /* manifest: its order; the hash follows the canonical job, not its layout */
  j = load_ok(d, "{\"inputs\": {\"manifest\": \"list.txt\"}, \"output\": {\"dir\": \"out\"}, \"steps\": [{\"kind\": \"rebuild\", \"name\": \"rb\"}]}");
  const char *listed[] = {"c.off", "b.ply", "a.off"};
  for (int t = 0; t < 3; t++) {
    snprintf(want, sizeof want, "%s/%s", d, listed[t]);
    assert_string_equal(lam_job_task_input(j, t), want);
  }
  assert_string_not_equal(lam_job_hash(j), hash); /* other input order */
  lam_job_free(j);
  j = load_ok(d, "{\"steps\": [{\"name\": \"rb\", \"kind\": \"rebuild\"}],\n \"output\": {\"dir\": \"out\"},\n \"inputs\": {\"glob\": \"*.[op][fl]*\"}}");
  assert_string_equal(lam_job_hash(j), hash);
  lam_job_free(j);
  /* list with builtins, {index} padded to the widest index, {variant} */
  char buf[4096] = "{\"inputs\": [";
  for (int k = 0; k < 11; k++)
    snprintf(buf + strlen(buf), sizeof buf - strlen(buf), "%s\"builtin:bumpy_sphere:1@twist=%d\"",
             k ? ", " : "", 10 * k);
  snprintf(buf + strlen(buf), sizeof buf - strlen(buf),
           "], \"output\": {\"dir\": \"/tmp/x\", \"pattern\": \"{index}-{step}-{variant}.off\"}, "
           "\"source\": {\"mesh\": \"builtin:bumpy_sphere:1\", \"decompose\": [%s]}, "
           "\"steps\": [{\"kind\": \"retarget\", \"name\": \"rt\", \"variants\": [{\"name\": \"full\"}, {\"name\": \"lvl0\", \"levels\": [0]}]}]}",
           RECIPE);
  j = load_ok(d, buf);
  assert_int_equal(lam_job_ntasks(j), 11);
  assert_string_equal(lam_job_task_input(j, 3), "builtin:bumpy_sphere:1@twist=30");
  assert_int_equal(lam_job_task_outputs(j, 3, &outs), 2);
  assert_string_equal(outs[0], "/tmp/x/03-rt-full.off");
  assert_string_equal(outs[1], "/tmp/x/03-rt-lvl0.off");
  assert_int_equal(lam_job_prepare_outputs(j, &outs), 1);
  assert_string_equal(outs[0], "/tmp/x/source.h5");
  /* the plan names the input, its size and prediction, every output */
  char *plan = NULL;
  size_t plen = 0;
  FILE *ms = open_memstream(&plan, &plen);
  lam_job_task_describe(j, 3, ms);
  fclose(ms);
  assert_non_null(strstr(plan, "task 3: builtin:bumpy_sphere:1@twist=30 (80 faces), predicted peak"));
  assert_non_null(strstr(plan, "retarget 'rt' domain source, factor area"));
  assert_non_null(strstr(plan, "variant 'lvl0' levels 0 -> /tmp/x/03-rt-lvl0.off"));
  free(plan);
  lam_job_free(j);
  assert_int_equal(fx_dir_count(d), 5); /* nothing but what the test wrote */
  lam_mesh_free(m);
  lam_ctx_free(ctx);
  fx_rmdir(d);
}

static lam_mesh *read_out(lam_ctx *ctx, const char *path) {
  lam_mesh *m = NULL;
  if (lam_mesh_read(ctx, &m, path, LAM_FMT_AUTO, NULL)) {
    print_error("%s: %s\n", path, lam_errmsg(ctx));
    fail();
  }
  return m;
}

static void expect_same(lam_ctx *ctx, const char *path, const double *X, int32_t nv, double tol) {
  lam_mesh *m = read_out(ctx, path);
  assert_int_equal(m->nv, nv);
  double e = fx_maxrel(m->V, X, 3 * (size_t)nv);
  if (!(e <= tol)) {
    print_error("%s: max rel difference %.3e > %.1e\n", path, e, tol);
    fail();
  }
  lam_mesh_free(m);
}

static int run_task(lam_job_worker *w, int64_t t, lam_task_result *res) {
  int st = lam_job_task_run(w, t, res);
  if (st < 0) print_message("task %lld: %s\n", (long long)t, res->error);
  return st;
}

/* Three tasks: identity rebuild, decomposition and a weighted composition,
 * against the engine calls and `lamina compose`. */
static void test_run_three(void **state) {
  (void)state;
  const char *d = fx_tmpdir();
  char buf[4096];
  snprintf(buf, sizeof buf,
           "{\"inputs\": [\"builtin:bumpy_sphere:2\", \"builtin:bumpy_sphere:2@twist=40\", "
           "\"builtin:torus:24,12@taper=0.7\"], \"output\": {\"dir\": \"out\"}, "
           "\"steps\": [{\"kind\": \"rebuild\"}, {\"kind\": \"decompose\", \"recipe\": [%s]}, "
           "{\"kind\": \"compose\", \"weights\": {\"1\": 1.7}, \"invert\": [0]}, "
           "{\"kind\": \"deform\", \"deform\": {\"twist\": [0, 30], \"axis\": \"z\"}, \"factor\": \"linear\", \"levels\": [1]}]}",
           RECIPE);
  lam_job *j = load_ok(d, buf);
  lam_job_worker *w = NULL;
  char err[512];
  assert_int_equal(lam_job_worker_new(j, 1, &w, err, sizeof err), LAM_OK);
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_recipe *r = NULL;
  assert_int_equal(lam_recipe_new(&r), 0);
  assert_int_equal(lam_recipe_add_spec(r, "implicit:t=1", err, sizeof err), 0);
  assert_int_equal(lam_recipe_add_spec(r, "implicit:t=2", err, sizeof err), 0);
  for (int64_t t = 0; t < 3; t++) {
    lam_task_result res;
    assert_true(run_task(w, t, &res) >= 0);
    assert_true(res.triangles > 0);
    assert_true(res.residual < 1e-8);
    double sum = 0;
    for (int k = 0; k < LAM_STAGE_COUNT; k++) {
      assert_true(res.stage_ms[k] >= 0);
      sum += res.stage_ms[k];
    }
    assert_true(sum > 0);
    const char *const *outs;
    assert_int_equal(lam_job_task_outputs(j, t, &outs), 4);
    lam_mesh *in = NULL;
    const char *spec = lam_job_task_input(j, t);
    /* the same builtin, made by hand */
    if (t < 2) assert_int_equal(lam_mesh_bumpy_sphere(ctx, &in, 2, 0.15), LAM_OK);
    else assert_int_equal(lam_mesh_torus(ctx, &in, 24, 12, 1.0, 0.3), LAM_OK);
    lam_warp wp = {t == 1 ? LAM_WARP_TWIST : LAM_WARP_TAPER, 2, t == 1 ? 0 : 1,
                   t == 1 ? 40 * 3.141592653589793 / 180 : 0.7};
    if (t) assert_int_equal(lam_warp_apply(ctx, &wp, in->nv, in->V, in->V), LAM_OK);
    (void)spec;
    /* identity rebuild: P(J(X)) = X */
    expect_same(ctx, outs[0], in->V, in->nv, 1e-9);
    /* decomposition: the stack file equals the recipe run, its full
       composition gives back the input */
    lam_stack *s = NULL, *s2 = NULL;
    assert_true(lam_recipe_run(ctx, r, in, &s) >= 0);
    assert_true(lam_stack_read(ctx, &s2, outs[1]) >= 0);
    assert_int_equal(lam_stack_nlevels(s2), 2);
    double *X = malloc(sizeof(double) * 3 * (size_t)in->nv);
    double *Y = malloc(sizeof(double) * 3 * (size_t)in->nv);
    assert_true(lam_stack_compose(ctx, s2, NULL, Y, NULL) >= 0);
    assert_true(fx_maxrel(Y, in->V, 3 * (size_t)in->nv) < 1e-8);
    /* weighted, inverted composition == engine calls */
    assert_int_equal(lam_stack_set_weight(ctx, s, 1, 1.7), LAM_OK);
    assert_int_equal(lam_stack_set_inverted(ctx, s, 0, 1), LAM_OK);
    assert_true(lam_stack_compose(ctx, s, NULL, X, NULL) >= 0);
    expect_same(ctx, outs[2], X, in->nv, 1e-10);
    /* == `lamina compose` on the task's stack file */
    char cli_out[4096];
    snprintf(cli_out, sizeof cli_out, "%s/cli.ply", d);
    char *argv[] = {"compose", (char *)outs[1], "-o", cli_out, "--weight", "1=1.7", "--invert",
                    "0", NULL};
    assert_int_equal(lam_cmd_compose(8, argv), 0);
    lam_mesh *c = read_out(ctx, cli_out);
    expect_same(ctx, outs[2], c->V, c->nv, 1e-12);
    lam_mesh_free(c);
    /* the deform step == `lamina deform` on the same stack file */
    char *argv2[] = {"deform", (char *)outs[1], "--twist", "0,30", "--axis", "z", "--deform-factor",
                     "linear", "--levels", "1", "-o", cli_out, NULL};
    assert_int_equal(lam_cmd_deform(12, argv2), 0);
    c = read_out(ctx, cli_out);
    expect_same(ctx, outs[3], c->V, c->nv, 1e-12);
    lam_mesh_free(c);
    free(X);
    free(Y);
    lam_stack_free(s);
    lam_stack_free(s2);
    lam_mesh_free(in);
  }
  lam_recipe_free(r);
  lam_job_worker_free(w);
  lam_job_free(j);
  lam_ctx_free(ctx);
  fx_rmdir(d);
}

/* A corrupt input among good ones fails alone, with its error line, and
 * leaves no output of its own. */
static void test_corrupt_input(void **state) {
  (void)state;
  const char *d = fx_tmpdir();
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 2, 0.1), LAM_OK);
  write_mesh_file(ctx, m, d, "a.off");
  write_mesh_file(ctx, m, d, "c.off");
  /* a copy of the malformed corpus' truncated OFF */
  FILE *in = fopen(fx_data_path("malformed/off_truncated.off"), "rb");
  assert_non_null(in);
  char bytes[65536];
  size_t n = fread(bytes, 1, sizeof bytes, in);
  fclose(in);
  FILE *out = fopen(job_path(d, "b.off"), "wb");
  fwrite(bytes, 1, n, out);
  fclose(out);
  char buf[2048];
  snprintf(buf, sizeof buf,
           "{\"inputs\": {\"glob\": \"*.off\"}, \"output\": {\"dir\": \"out\"}, "
           "\"steps\": [{\"kind\": \"rebuild\"}, {\"kind\": \"decompose\", \"recipe\": [%s]}]}",
           RECIPE);
  lam_job *j = load_ok(d, buf);
  lam_job_worker *w = NULL;
  char err[512];
  assert_int_equal(lam_job_worker_new(j, 1, &w, err, sizeof err), LAM_OK);
  for (int64_t t = 0; t < 3; t++) {
    lam_task_result res;
    int st = lam_job_task_run(w, t, &res);
    const char *const *outs;
    int no = lam_job_task_outputs(j, t, &outs);
    assert_int_equal(no, 2);
    if (t == 1) {
      assert_true(st < 0);
      assert_int_equal(res.status, st);
      char want[4096];
      snprintf(want, sizeof want, "%s/b.off", d);
      assert_true(!strncmp(res.error, want, strlen(want))); /* named once, first */
      assert_null(strstr(res.error + 1, want));
      assert_non_null(strstr(res.error, "ends in face"));
      assert_null(strchr(res.error, '\n'));
      for (int k = 0; k < no; k++)
        assert_int_not_equal(access(outs[k], F_OK), 0);
    } else {
      assert_true(st >= 0);
      for (int k = 0; k < no; k++)
        assert_int_equal(access(outs[k], F_OK), 0);
    }
  }
  /* a failure after a first output was written removes it too: make the
     second step fail by replacing its target with a folder */
  lam_task_result res;
  const char *const *outs;
  lam_job_task_outputs(j, 0, &outs);
  unlink(outs[1]);
  assert_int_equal(mkdir(outs[1], 0777), 0);
  assert_true(lam_job_task_run(w, 0, &res) < 0);
  assert_int_not_equal(access(outs[0], F_OK), 0);
  assert_non_null(strstr(res.error, "a.off"));
  rmdir(outs[1]);
  lam_job_worker_free(w);
  lam_job_free(j);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
  fx_rmdir(d);
}

/* Re-targeting a source stack onto its own base gives back the source's
 * detailed surface; onto a rigidly moved base, the moved surface. Both
 * domains, several targets through one worker. */
static void test_retarget_round_trip(void **state) {
  (void)state;
  const char *d = fx_tmpdir();
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m = NULL, *base = NULL, *moved = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 3, 0.15), LAM_OK);
  lam_stack *s = NULL;
  assert_true(lam_decompose_implicit(ctx, &s, m, 2, 1.0) >= 0);
  assert_int_equal(lam_stack_write(ctx, s, job_path(d, "src.h5"), NULL), LAM_OK);
  assert_int_equal(lam_mesh_copy(ctx, &base, lam_domain_mesh(lam_stack_domain(s))), LAM_OK);
  write_mesh_file(ctx, base, d, "base.ply");
  const double c = cos(0.7), sn = sin(0.7);
  const double M[12] = {c, -sn, 0, 0.3, sn, c, 0, -1.2, 0, 0, 1, 2.5};
  assert_int_equal(lam_mesh_copy(ctx, &moved, base), LAM_OK);
  lam_affine_apply(M, moved->nv, base->V, moved->V);
  write_mesh_file(ctx, moved, d, "moved.ply");
  write_mesh_file(ctx, base, d, "base2.ply");
  write_mesh_file(ctx, moved, d, "moved2.ply");
  lam_job *j = load_ok(d,
                       "{\"inputs\": [\"base.ply\", \"moved.ply\"], \"source\": {\"stack\": \"src.h5\"}, "
                       "\"output\": {\"dir\": \"out\", \"pattern\": \"{stem}.{step}.{variant}.ply\"}, "
                       "\"steps\": [{\"kind\": \"retarget\", \"name\": \"src\", \"variants\": [{\"name\": \"full\"}, {\"name\": \"coarse\", \"levels\": [0]}]},"
                       "{\"kind\": \"retarget\", \"name\": \"tgt\", \"domain\": \"target\"}]}");
  /* planned with the given stack's 2 levels (read from its header) */
  assert_true(fabs(lam_job_task_mem_mb(j, 0) - (100 + (double)m->nf * (964 + 190 * 2) / 1e6)) <
              1e-9);
  const char *const *outs;
  assert_int_equal(lam_job_prepare_outputs(j, &outs), 0);
  lam_job_worker *w = NULL;
  char err[512];
  assert_int_equal(lam_job_worker_new(j, 1, &w, err, sizeof err), LAM_OK);
  double *Xm = malloc(sizeof(double) * 3 * (size_t)m->nv);
  lam_affine_apply(M, m->nv, m->V, Xm);
  /* the coarse variant: level 0 only, composed on the source's own base */
  double *C = malloc(sizeof(double) * 3 * (size_t)m->nv), *Cm = malloc(sizeof(double) * 3 * (size_t)m->nv);
  uint8_t use[2] = {1, 0};
  lam_compose_opts co = {use, NULL, LAM_DEFORM_AREA, NULL};
  assert_true(lam_stack_compose(ctx, s, &co, C, NULL) >= 0);
  lam_affine_apply(M, m->nv, C, Cm);
  for (int64_t t = 0; t < 2; t++) {
    lam_task_result res;
    assert_true(run_task(w, t, &res) >= 0);
    assert_int_equal(lam_job_task_outputs(j, t, &outs), 3);
    const double *want = t ? Xm : m->V;
    expect_same(ctx, outs[0], want, m->nv, 1e-8);
    expect_same(ctx, outs[1], t ? Cm : C, m->nv, 1e-8);
    expect_same(ctx, outs[2], want, m->nv, 1e-8);
  }
  lam_job_worker_free(w);
  lam_job_free(j);
  /* domain source: one factorization per worker serves every target */
  j = load_ok(d, "{\"inputs\": [\"base.ply\", \"moved.ply\", \"base2.ply\", \"moved2.ply\"], "
                 "\"source\": {\"stack\": \"src.h5\"}, \"output\": {\"dir\": \"out2\", "
                 "\"pattern\": \"{index}.ply\"}, \"steps\": [{\"kind\": \"retarget\"}]}");
  assert_int_equal(lam_job_worker_new(j, 1, &w, err, sizeof err), LAM_OK);
  for (int64_t t = 0; t < 4; t++) {
    lam_task_result res;
    assert_true(run_task(w, t, &res) >= 0);
    if (t == 0) assert_true(res.stage_ms[LAM_STAGE_FACTOR] > 0);
    else assert_true(res.stage_ms[LAM_STAGE_FACTOR] == 0);
    assert_true(res.stage_ms[LAM_STAGE_SOLVE] > 0);
    assert_int_equal(lam_job_task_outputs(j, t, &outs), 1);
    expect_same(ctx, outs[0], t % 2 ? Xm : m->V, m->nv, 1e-8);
  }
  free(C);
  free(Cm);
  free(Xm);
  lam_job_worker_free(w);
  lam_job_free(j);
  lam_stack_free(s);
  lam_mesh_free(m);
  lam_mesh_free(base);
  lam_mesh_free(moved);
  lam_ctx_free(ctx);
  fx_rmdir(d);
}

/* The prepare phase: decompose + edit + deform the source once, then tasks
 * re-target it; a target equal to the source base gives the edited surface. */
static void test_prepare(void **state) {
  (void)state;
  const char *d = fx_tmpdir();
  char buf[4096];
  snprintf(buf, sizeof buf,
           "{\"inputs\": [\"builtin:bumpy_sphere:3@twist=30\", \"builtin:bumpy_sphere:3@scale=2\"], "
           "\"source\": {\"mesh\": \"builtin:bumpy_sphere:3\", \"decompose\": [%s], "
           "\"edits\": [{\"op\": \"weight\", \"level\": 1, \"value\": 2.0}, {\"op\": \"invert\", \"level\": 0}],"
           " \"deform\": {\"twist\": \"0,45\", \"axis\": \"z\", \"factor\": \"area\"}}, "
           "\"output\": {\"dir\": \"out\"}, \"steps\": [{\"kind\": \"retarget\"}]}",
           RECIPE);
  lam_job *j = load_ok(d, buf);
  const char *const *pre;
  assert_int_equal(lam_job_prepare_outputs(j, &pre), 2);
  lam_job_worker *w = NULL;
  char err[512];
  assert_int_equal(lam_job_worker_new(j, 1, &w, err, sizeof err), LAM_OK);
  lam_task_result res;
  assert_true(lam_job_prepare_run(w, &res) >= 0);
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_stack *s = NULL;
  assert_true(lam_stack_read(ctx, &s, pre[0]) >= 0);
  lam_level_info li;
  assert_int_equal(lam_stack_level_info(s, 1, &li), LAM_OK);
  assert_true(li.weight == 2.0);
  assert_int_equal(lam_stack_level_info(s, 0, &li), LAM_OK);
  assert_true(li.inverted);
  lam_mesh *def = read_out(ctx, pre[1]);
  assert_int_equal(def->nv, lam_domain_mesh(lam_stack_domain(s))->nv);
  /* the deformed source == compose on the twisted base with area factors */
  int32_t nv = def->nv;
  const lam_mesh *sb = lam_domain_mesh(lam_stack_domain(s));
  double *P = malloc(sizeof(double) * 3 * (size_t)nv), *X = malloc(sizeof(double) * 3 * (size_t)nv);
  lam_warp tw = {LAM_WARP_TWIST, 2, 0, 45 * 3.141592653589793 / 180};
  assert_int_equal(lam_warp_apply(ctx, &tw, nv, sb->V, P), LAM_OK);
  lam_compose_opts co = {NULL, P, LAM_DEFORM_AREA, NULL};
  assert_true(lam_stack_compose(ctx, s, &co, X, NULL) >= 0);
  expect_same(ctx, pre[1], X, nv, 1e-10);
  /* a task re-targets onto its input (domain source): the deformation
     rebuild with the input as the deformed base (DESIGN 7) */
  lam_mesh *tg = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &tg, 3, 0.15), LAM_OK);
  for (size_t k = 0; k < 3 * (size_t)nv; k++)
    tg->V[k] *= 2;
  co.base = tg->V;
  assert_true(lam_stack_compose(ctx, s, &co, X, NULL) >= 0);
  assert_true(run_task(w, 1, &res) >= 0);
  const char *const *outs;
  lam_job_task_outputs(j, 1, &outs);
  expect_same(ctx, outs[0], X, nv, 1e-8);
  assert_true(run_task(w, 0, &res) >= 0);
  lam_mesh_free(tg);
  free(P);
  free(X);
  lam_mesh_free(def);
  lam_stack_free(s);
  lam_job_worker_free(w);
  lam_job_free(j);
  lam_ctx_free(ctx);
  fx_rmdir(d);
}

/* A prepare phase that fails (an extract edit whose face list turns out
 * malformed when read) leaves none of its outputs. */
static void test_prepare_failure(void **state) {
  (void)state;
  const char *d = fx_tmpdir();
  char buf[4096];
  write_text(d, "ids.txt", "0 1 2\nthree\n");
  snprintf(buf, sizeof buf,
           "{\"inputs\": [\"builtin:sphere:2\"], \"source\": {\"mesh\": \"builtin:bumpy_sphere:2\", "
           "\"decompose\": [%s], \"edits\": [{\"op\": \"weight\", \"level\": 1, \"value\": 2}, "
           "{\"op\": \"extract\", \"level\": 0, \"region\": \"faces:ids.txt\"}]}, "
           "\"output\": {\"dir\": \"out\"}, \"steps\": [{\"kind\": \"retarget\"}]}",
           RECIPE);
  lam_job *j = load_ok(d, buf);
  lam_job_worker *w = NULL;
  char err[512];
  assert_int_equal(lam_job_worker_new(j, 1, &w, err, sizeof err), LAM_OK);
  lam_task_result res;
  assert_true(lam_job_prepare_run(w, &res) < 0);
  assert_non_null(strstr(res.error, "builtin:bumpy_sphere:2: source.edits[1]: "));
  assert_non_null(strstr(res.error, "ids.txt:2: expected a non-negative integer id"));
  const char *const *pre;
  assert_int_equal(lam_job_prepare_outputs(j, &pre), 1);
  assert_int_not_equal(access(pre[0], F_OK), 0);
  lam_job_worker_free(w);
  lam_job_free(j);
  fx_rmdir(d);
}

/* The job hash's SHA-256 against FIPS 180-4's test vectors, fed in pieces. */
static void test_sha256(void **state) {
  (void)state;
  static const char *const msg[] = {"", "abc",
                                    "abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"};
  static const char *const want[] = {
      "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855",
      "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad",
      "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1"};
  for (int k = 0; k < 3; k++) {
    lam__sha256 h;
    char hex[65];
    lam__sha256_init(&h);
    size_t n = strlen(msg[k]);
    lam__sha256_add(&h, msg[k], n / 3);
    lam__sha256_add(&h, msg[k] + n / 3, n - n / 3);
    lam__sha256_hex(&h, hex);
    assert_string_equal(hex, want[k]);
  }
  /* a million 'a' crosses many blocks */
  lam__sha256 h;
  char hex[65], a[1000];
  memset(a, 'a', sizeof a);
  lam__sha256_init(&h);
  for (int k = 0; k < 1000; k++)
    lam__sha256_add(&h, a, sizeof a);
  lam__sha256_hex(&h, hex);
  assert_string_equal(hex, "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_malformed),     cmocka_unit_test(test_expansion),
      cmocka_unit_test(test_run_three),     cmocka_unit_test(test_corrupt_input),
      cmocka_unit_test(test_retarget_round_trip), cmocka_unit_test(test_prepare),
      cmocka_unit_test(test_prepare_failure), cmocka_unit_test(test_sha256),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
