/*
 * test_stack_h5.c — HDF5 stack files (io/stack_h5.c, io/FORMAT.md), VTKHDF
 * output (io/vtkhdf.c) and id-list files (io/idlist.c).
 *
 * Round trips compare every field of the in-memory stack bit for bit. The
 * robustness tests cut, bit-flip and edit valid files (keeping HDF5's own
 * checksums valid where the point is our range checks) and require each
 * read to either fail cleanly with a message naming the file and the
 * object, or (for a flip in bytes nothing reads) return the identical stack.
 * Killed writers (a test hook inside the writer, and SIGKILL at random
 * moments) must leave the previous file intact.
 */
#include "fixtures.h"
#include "engine/stack_priv.h"

#include <dirent.h>
#include <errno.h>
#include <float.h>
#include <hdf5.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

/* HDF5 1.10.8 loses a few object-header blocks (its H5FL free-list
 * allocations) on the error paths of corrupt metadata, which the bit-flip
 * scan walks hundreds of times. Those are HDF5's own; that we close every
 * identifier we open is asserted after each read and write (h5_open_ids). */
const char *__lsan_default_suppressions(void);
const char *__lsan_default_suppressions(void) { return "leak:libhdf5\n"; }

/* ---- helpers ---------------------------------------------------------------- */

static char *path_in(const char *dir, const char *name) {
  static char bufs[8][4096];
  static int slot;
  char tmp[4096];
  snprintf(tmp, sizeof tmp, "%s/%s", dir, name); /* dir may be an earlier slot */
  char *b = bufs[slot++ % 8];
  memcpy(b, tmp, sizeof tmp);
  return b;
}

static unsigned char *file_bytes(const char *path, size_t *n) {
  FILE *fp = fopen(path, "rb");
  assert_non_null(fp);
  fseek(fp, 0, SEEK_END);
  long len = ftell(fp);
  assert_true(len > 0);
  fseek(fp, 0, SEEK_SET);
  unsigned char *b = malloc((size_t)len);
  assert_non_null(b);
  assert_int_equal(fread(b, 1, (size_t)len, fp), (size_t)len);
  fclose(fp);
  *n = (size_t)len;
  return b;
}

static void file_put(const char *path, const unsigned char *b, size_t n) {
  FILE *fp = fopen(path, "wb");
  assert_non_null(fp);
  assert_int_equal(fwrite(b, 1, n, fp), n);
  assert_int_equal(fclose(fp), 0);
}

static void file_copy(const char *from, const char *to) {
  size_t n;
  unsigned char *b = file_bytes(from, &n);
  file_put(to, b, n);
  free(b);
}

/* A displaced copy of V: smooth global wobble, plus (local != 0) a bump
 * that moves only vertices with z > 0.3, so triangles below keep K = I. */
static double *displaced(const lam_mesh *m, const double *V, int local, double amp) {
  double *B = malloc(sizeof(double) * 3 * (size_t)m->nv);
  assert_non_null(B);
  for (int32_t v = 0; v < m->nv; v++) {
    const double *p = V + 3 * (size_t)v;
    double f = local ? (p[2] > 0.3 ? amp * (p[2] - 0.3) * (p[2] - 0.3) : 0)
                     : amp * sin(3 * p[0] + 1) * cos(2 * p[1]);
    for (int c = 0; c < 3; c++) B[3 * (size_t)v + c] = p[c] * (1 + f);
  }
  return B;
}

/* A stack using every field of the layout: dense and sparse levels (one of
 * them storing nothing), per-triangle weights, mask and rank, inverted and
 * disabled levels, non-zero pin offsets, a name HDF5 links cannot hold. */
static lam_stack *make_stack(lam_ctx *ctx, int level) {
  lam_mesh *m = NULL;
  lam_stack *s = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, level, 0.2), LAM_OK);
  assert_true(lam_stack_new(ctx, &s, m, NULL) >= 0);
  int32_t nf = m->nf;
  double *B = displaced(m, m->V, 0, 0.05);
  double *C = displaced(m, B, 1, 0.4);
  double *D = displaced(m, C, 0, -0.03);
  assert_true(lam_stack_insert_encoded(ctx, s, 0, "coarse", m->V, B) >= 0);
  assert_int_equal(lam_stack_insert_identity(ctx, s, 1, "id / odd: \xc3\xbc"), LAM_OK);
  assert_int_equal(lam_stack_set_sparse(ctx, s, 1, 1, 0.0), LAM_OK);
  assert_true(lam_stack_insert_encoded(ctx, s, 2, "local", B, C) >= 0);
  assert_int_equal(lam_stack_set_sparse(ctx, s, 2, 1, 1e-12), LAM_OK);
  assert_true(lam_stack_insert_encoded(ctx, s, 3, "attributes", C, D) >= 0);
  double *w = malloc(sizeof(double) * (size_t)nf);
  uint8_t *mask = malloc((size_t)nf);
  int32_t *rank = malloc(sizeof(int32_t) * (size_t)nf);
  assert_true(w && mask && rank);
  for (int32_t f = 0; f < nf; f++) {
    w[f] = 0.25 + 1.5 * sin(0.37 * f) * sin(0.37 * f);
    mask[f] = (uint8_t)(f % 7 != 0);
    rank[f] = f % 11 == 0 ? -1 : (int32_t)(f % 5);
  }
  assert_int_equal(lam_stack_set_weights(ctx, s, 3, w), LAM_OK);
  assert_int_equal(lam_stack_set_mask(ctx, s, 3, mask), LAM_OK);
  assert_int_equal(lam_stack_set_rank(ctx, s, 3, rank), LAM_OK);
  assert_int_equal(lam_stack_set_inverted(ctx, s, 3, 1), LAM_OK);
  assert_int_equal(lam_stack_set_weight(ctx, s, 0, 1.25), LAM_OK);
  assert_int_equal(lam_stack_set_enabled(ctx, s, 1, 0), LAM_OK);
  /* the stack really has what the tests rely on */
  assert_int_equal(s->nlev, 4);
  assert_int_equal(s->lev[1].nstored, 0);
  assert_true(s->lev[2].sparse && s->lev[2].nstored > 0 && s->lev[2].nstored < nf);
  int nonzero = 0;
  for (int32_t p = 0; p < 3 * s->npins; p++) nonzero += s->lev[0].pin_offset[p] != 0;
  assert_true(nonzero > 0);
  free(w);
  free(mask);
  free(rank);
  free(B);
  free(C);
  free(D);
  lam_mesh_free(m);
  return s;
}

static int g_quiet; /* stacks_equal prints nothing */

static int same(const void *a, const void *b, size_t n) {
  if (!a || !b) return a == b;
  return n == 0 || memcmp(a, b, n) == 0;
}

/* Every field equal, bit for bit; f32 != 0: K and weights equal to the
 * float32 rounding of a's. Returns 1 when equal (prints the first
 * difference otherwise). */
static int stacks_equal(const lam_stack *a, const lam_stack *b, int f32) {
#define DIFF(what) do { if (!g_quiet) print_message("stacks differ: %s\n", what); return 0; } while (0)
  const lam_mesh *ma = a->base, *mb = b->base;
  if (ma->nv != mb->nv || ma->nf != mb->nf) DIFF("mesh counts");
  if (!same(ma->V, mb->V, sizeof(double) * 3 * (size_t)ma->nv)) DIFF("vertices");
  if (!same(ma->F, mb->F, sizeof(int32_t) * 3 * (size_t)ma->nf)) DIFF("faces");
  if (a->dopts.degenerate_eps != b->dopts.degenerate_eps || a->dopts.cot_max != b->dopts.cot_max)
    DIFF("domain options");
  if (a->npins != b->npins || !same(a->pins, b->pins, sizeof(int32_t) * (size_t)a->npins) ||
      !same(a->pin_tri, b->pin_tri, sizeof(int32_t) * (size_t)a->npins))
    DIFF("pins");
  if (a->nlev != b->nlev) DIFF("level count");
  size_t nf = (size_t)ma->nf;
  for (int j = 0; j < a->nlev; j++) {
    const lam__level *x = &a->lev[j], *y = &b->lev[j];
    if (strcmp(x->name, y->name)) DIFF("name");
    if (x->weight != y->weight || x->inverted != y->inverted || x->enabled != y->enabled ||
        x->sparse != y->sparse || x->nstored != y->nstored)
      DIFF("level attributes");
    /* an empty level's K and ids may be NULL or not: only contents count */
    if (x->nstored && !same(x->idx, y->idx, sizeof(int32_t) * (size_t)x->nstored))
      DIFF("sparse ids");
    if (!same(x->mask, y->mask, nf)) DIFF("mask");
    if (!same(x->rank, y->rank, sizeof(int32_t) * nf)) DIFF("rank");
    if (!same(x->pin_offset, y->pin_offset, sizeof(double) * 3 * (size_t)a->npins))
      DIFF("pin offsets");
    size_t nk = 9 * (size_t)x->nstored;
    if (!f32) {
      if (nk && !same(x->K, y->K, sizeof(double) * nk)) DIFF("K");
      if (!same(x->weights, y->weights, sizeof(double) * nf)) DIFF("weights");
    } else {
      for (size_t i = 0; i < nk; i++)
        if (y->K[i] != (double)(float)x->K[i]) DIFF("K (float32)");
      if (!x->weights != !y->weights) DIFF("weights presence");
      for (size_t i = 0; x->weights && i < nf; i++)
        if (y->weights[i] != (double)(float)x->weights[i]) DIFF("weights (float32)");
    }
  }
  return 1;
#undef DIFF
}

/* HDF5 identifiers still open (files, groups, datasets, types, ...): every
 * read and write, failed or not, must close all it opened. */
static ssize_t h5_open_ids(void) { return H5Fget_obj_count((hid_t)H5F_OBJ_ALL, H5F_OBJ_ALL); }

static lam_stack *read_ok(lam_ctx *ctx, const char *path) {
  lam_stack *r = NULL;
  int st = lam_stack_read(ctx, &r, path);
  if (st < 0) print_message("read %s: %s\n", path, lam_errmsg(ctx));
  assert_true(st >= 0);
  assert_non_null(r);
  return r;
}

/* A read that must fail with code (0: any error), a message naming the
 * file, and containing `needle` (nullable). */
static void read_fails(lam_ctx *ctx, const char *path, int code, const char *needle) {
  lam_stack *r = (lam_stack *)1;
  lam_errclear(ctx);
  int st = lam_stack_read(ctx, &r, path);
  if (st >= 0 || (code && st != code) || !strstr(lam_errmsg(ctx), path) ||
      (needle && !strstr(lam_errmsg(ctx), needle)))
    print_message("read %s gave %d: %s (wanted %d, \"%s\")\n", path, st, lam_errmsg(ctx), code,
                  needle ? needle : "");
  assert_true(st < 0);
  if (code) assert_int_equal(st, code);
  assert_null(r);
  assert_int_equal(h5_open_ids(), 0);
  assert_non_null(strstr(lam_errmsg(ctx), path));
  if (needle) assert_non_null(strstr(lam_errmsg(ctx), needle));
}

static void write_ok(lam_ctx *ctx, const lam_stack *s, const char *path,
                     const lam_stack_write_opts *o) {
  int st = lam_stack_write(ctx, s, path, o);
  if (st) print_message("write %s: %s\n", path, lam_errmsg(ctx));
  assert_int_equal(st, LAM_OK);
  assert_int_equal(h5_open_ids(), 0);
}

/* ---- round trips ------------------------------------------------------------- */

static void test_roundtrip(void **state) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  const char *dir = fx_tmpdir();
  lam_stack *s = make_stack(ctx, 3);
  const char *p = path_in(dir, "s.h5");
  for (int deflate = 0; deflate <= 9; deflate += 3) {
    lam_stack_write_opts o = {0, deflate};
    write_ok(ctx, s, p, &o);
    lam_stack *r = read_ok(ctx, p);
    assert_true(stacks_equal(s, r, 0));
    /* the public view agrees too */
    for (int j = 0; j < s->nlev; j++) {
      lam_level_info a, b;
      assert_int_equal(lam_stack_level_info(s, j, &a), LAM_OK);
      assert_int_equal(lam_stack_level_info(r, j, &b), LAM_OK);
      assert_string_equal(a.name, b.name);
      assert_int_equal(a.stored, b.stored);
      assert_int_equal(a.has_weights + a.has_mask + a.has_rank,
                       b.has_weights + b.has_mask + b.has_rank);
    }
    lam_stack_free(r);
    assert_int_equal(fx_dir_count(dir), 1); /* no temporary file left */
  }
  /* NULL options = defaults; a stack without levels */
  write_ok(ctx, s, p, NULL);
  lam_stack *r = read_ok(ctx, p);
  assert_true(stacks_equal(s, r, 0));
  lam_stack_free(r);
  while (lam_stack_nlevels(s) > 0) assert_int_equal(lam_stack_remove(ctx, s, 0), LAM_OK);
  write_ok(ctx, s, p, NULL);
  r = read_ok(ctx, p);
  assert_true(stacks_equal(s, r, 0));
  assert_int_equal(lam_stack_nlevels(r), 0);
  lam_stack_free(r);
  /* a bad option writes nothing */
  lam_stack_write_opts bad = {0, 10};
  assert_int_equal(lam_stack_write(ctx, s, path_in(dir, "bad.h5"), &bad), LAM_EINVAL);
  assert_int_equal(fx_dir_count(dir), 1);
  lam_stack_free(s);
  fx_rmdir(dir);
  lam_ctx_free(ctx);
}

/* A stack read back composes exactly like the one written. */
static void test_roundtrip_compose(void **state) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  const char *dir = fx_tmpdir();
  lam_stack *s = make_stack(ctx, 3);
  assert_int_equal(lam_stack_set_enabled(ctx, s, 1, 1), LAM_OK);
  const char *p = path_in(dir, "s.h5");
  write_ok(ctx, s, p, NULL);
  lam_stack *r = read_ok(ctx, p);
  size_t n = 3 * (size_t)s->base->nv;
  double *X = malloc(n * sizeof *X), *Y = malloc(n * sizeof *Y);
  assert_true(X && Y);
  assert_true(lam_stack_compose(ctx, s, NULL, X, NULL) >= 0);
  assert_true(lam_stack_compose(ctx, r, NULL, Y, NULL) >= 0);
  assert_memory_equal(X, Y, n * sizeof *X);
  free(X);
  free(Y);
  lam_stack_free(r);
  lam_stack_free(s);
  fx_rmdir(dir);
  lam_ctx_free(ctx);
}

/* Y_{p+1} = umbrella smoothing of Y_p (explicit, lambda = 1/2, `iters`
 * steps): a smoother of our own, so that this test needs nothing but the
 * stack operations. */
static double *smoothed(const lam_mesh *m, const double *Y, int iters) {
  size_t n = 3 * (size_t)m->nv;
  double *X = malloc(n * sizeof *X), *acc = malloc(n * sizeof *acc);
  int *deg = malloc(sizeof(int) * (size_t)m->nv);
  assert_true(X && acc && deg);
  memcpy(X, Y, n * sizeof *X);
  for (int it = 0; it < iters; it++) {
    memset(acc, 0, n * sizeof *acc);
    memset(deg, 0, sizeof(int) * (size_t)m->nv);
    for (int32_t f = 0; f < m->nf; f++)
      for (int c = 0; c < 3; c++) {
        int32_t a = m->F[3 * f + c], b = m->F[3 * f + (c + 1) % 3];
        for (int k = 0; k < 3; k++) {
          acc[3 * (size_t)a + k] += X[3 * (size_t)b + k];
          acc[3 * (size_t)b + k] += X[3 * (size_t)a + k];
        }
        deg[a]++;
        deg[b]++;
      }
    for (int32_t v = 0; v < m->nv; v++)
      for (int k = 0; k < 3; k++) {
        size_t i = 3 * (size_t)v + k;
        X[i] += 0.5 * (acc[i] / deg[v] - X[i]);
      }
  }
  free(acc);
  free(deg);
  return X;
}

/* An unsupervised decomposition of m by hand: Y_0 = m, Y_p = smoothed
 * Y_{p-1}; base Y_k, level i maps Y_{k-i} to Y_{k-i-1} (DESIGN §6). */
static lam_stack *decomposed(lam_ctx *ctx, const lam_mesh *m, int k) {
  double **Y = calloc((size_t)k + 1, sizeof *Y);
  assert_non_null(Y);
  Y[0] = malloc(sizeof(double) * 3 * (size_t)m->nv);
  memcpy(Y[0], m->V, sizeof(double) * 3 * (size_t)m->nv);
  for (int p = 1; p <= k; p++) Y[p] = smoothed(m, Y[p - 1], 4);
  lam_mesh *base = NULL;
  assert_int_equal(lam_mesh_copy(ctx, &base, m), LAM_OK);
  memcpy(base->V, Y[k], sizeof(double) * 3 * (size_t)m->nv);
  lam_stack *s = NULL;
  assert_true(lam_stack_new(ctx, &s, base, NULL) >= 0);
  for (int i = 0; i < k; i++) {
    char name[32];
    snprintf(name, sizeof name, "pass%d", k - i);
    assert_true(lam_stack_insert_encoded(ctx, s, i, name, Y[k - i], Y[k - i - 1]) >= 0);
  }
  for (int p = 0; p <= k; p++) free(Y[p]);
  free(Y);
  lam_mesh_free(base);
  return s;
}

/* float32 storage: K and weights are the float32 roundings (relative error
 * <= 2^-24), everything else exact; the rebuilt surface of a decomposed
 * stack moves by a small fraction of the bounding-box diagonal. */
static void test_f32(void **state) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  const char *dir = fx_tmpdir();
  lam_stack *s = make_stack(ctx, 3);
  const char *p64 = path_in(dir, "s64.h5"), *p32 = path_in(dir, "s32.h5");
  lam_stack_write_opts o64 = {0, 4}, o32 = {1, 4};
  write_ok(ctx, s, p64, &o64);
  write_ok(ctx, s, p32, &o32);
  lam_stack *r = read_ok(ctx, p32);
  assert_true(stacks_equal(s, r, 1));
  lam_stack_free(r);
  struct stat a, b;
  assert_int_equal(stat(p64, &a), 0);
  assert_int_equal(stat(p32, &b), 0);
  assert_true(b.st_size < a.st_size);
  /* beyond float32's range: refused, nothing written */
  double keep = s->lev[0].K[0];
  s->lev[0].K[0] = 1e39;
  assert_int_equal(lam_stack_write(ctx, s, path_in(dir, "big.h5"), &o32), LAM_EINVAL);
  s->lev[0].K[0] = keep;
  assert_int_equal(fx_dir_count(dir), 2);
  lam_stack_free(s);

  /* geometric error of a decomposed stack stored as float32 */
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 4, 0.2), LAM_OK);
  s = decomposed(ctx, m, 3);
  write_ok(ctx, s, p32, &o32);
  r = read_ok(ctx, p32);
  size_t n = 3 * (size_t)m->nv;
  double *X = malloc(n * sizeof *X), *Y = malloc(n * sizeof *Y);
  assert_true(X && Y);
  assert_true(lam_stack_compose(ctx, s, NULL, X, NULL) >= 0);
  assert_true(lam_stack_compose(ctx, r, NULL, Y, NULL) >= 0);
  double lo[3], hi[3], diag = lam_mesh_bbox(m, lo, hi);
  double e32 = fx_maxabs(Y, X, n) / diag, ein = fx_maxabs(X, m->V, n) / diag;
  print_message("float32 stack: max vertex error %.3g of the diagonal (float64: %.3g vs input)\n",
                e32, ein);
  assert_true(e32 > 0);     /* float32 really was stored */
  assert_true(e32 < 1e-5);  /* io/FORMAT.md states the measured figure */
  free(X);
  free(Y);
  lam_stack_free(r);
  lam_stack_free(s);
  lam_mesh_free(m);
  fx_rmdir(dir);
  lam_ctx_free(ctx);
}

/* ---- damaged files ---------------------------------------------------------------- */

static void test_truncated(void **state) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  const char *dir = fx_tmpdir();
  lam_stack *s = make_stack(ctx, 2);
  const char *p = path_in(dir, "s.h5"), *q = path_in(dir, "cut.h5");
  write_ok(ctx, s, p, NULL);
  size_t n;
  unsigned char *b = file_bytes(p, &n);
  file_put(q, b, n / 2);
  read_fails(ctx, q, LAM_EFORMAT, NULL);
  /* every 1/97 of the file, the first bytes and the last */
  for (size_t k = 0; k <= 97; k++) {
    size_t cut = k == 97 ? n - 1 : n * k / 97;
    file_put(q, b, cut);
    read_fails(ctx, q, LAM_EFORMAT, NULL);
  }
  free(b);
  lam_stack_free(s);
  fx_rmdir(dir);
  lam_ctx_free(ctx);
}

/* File offset and size of the first chunk of a dataset. */
static void chunk_of(const char *path, const char *obj, haddr_t *addr, hsize_t *size) {
  hid_t f = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
  assert_true(f >= 0);
  hid_t d = H5Dopen2(f, obj, H5P_DEFAULT);
  assert_true(d >= 0);
  hsize_t off[3];
  unsigned fm;
  hid_t sp = H5Dget_space(d);
  assert_true(H5Dget_chunk_info(d, sp, 0, off, &fm, addr, size) >= 0);
  H5Sclose(sp);
  H5Dclose(d);
  H5Fclose(f);
}

/* A flipped bit in a dataset's data: HDF5's Fletcher32 catches it and the
 * message names the dataset. */
static void test_bitflip_data(void **state) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  const char *dir = fx_tmpdir();
  lam_stack *s = make_stack(ctx, 2);
  const char *p = path_in(dir, "s.h5"), *q = path_in(dir, "flip.h5");
  write_ok(ctx, s, p, NULL);
  size_t n;
  unsigned char *b = file_bytes(p, &n);
  static const char *objs[] = {"/levels/000_coarse/K", "/domain/vertices", "/domain/faces",
                               "/levels/003_attributes/mask", "/levels/002_local/triangles",
                               "/levels/000_coarse/pin_offsets"};
  for (size_t k = 0; k < sizeof objs / sizeof objs[0]; k++) {
    haddr_t addr;
    hsize_t size;
    chunk_of(p, objs[k], &addr, &size);
    assert_true(size > 4 && addr + size <= n);
    for (int where = 0; where < 3; where++) {
      size_t at = (size_t)addr + (where == 0 ? 0 : where == 1 ? size / 2 : size - 1);
      b[at] ^= 0x04;
      file_put(q, b, n);
      b[at] ^= 0x04;
      char needle[128];
      snprintf(needle, sizeof needle, "checksum mismatch in %s", objs[k]);
      read_fails(ctx, q, LAM_EFORMAT, needle);
    }
  }
  free(b);
  lam_stack_free(s);
  fx_rmdir(dir);
  lam_ctx_free(ctx);
}

/* Flips all over the file (metadata included): refused, or, for a byte no
 * reader uses, the identical stack. Never a crash, never a wrong stack. */
static void test_bitflip_scan(void **state) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  const char *dir = fx_tmpdir();
  lam_stack *s = make_stack(ctx, 2);
  const char *p = path_in(dir, "s.h5"), *q = path_in(dir, "flip.h5");
  write_ok(ctx, s, p, NULL);
  size_t n;
  unsigned char *b = file_bytes(p, &n);
  int trials = 0, refused = 0;
  unsigned seed = 12345;
  for (size_t at = 0; at < n; at += n / 200 + 1) {
    seed = seed * 1103515245u + 12345u;
    size_t pos = at + (seed >> 16) % (n / 200 + 1);
    if (pos >= n) pos = n - 1;
    unsigned char bit = (unsigned char)(1u << ((seed >> 8) & 7));
    b[pos] ^= bit;
    file_put(q, b, n);
    b[pos] ^= bit;
    lam_stack *r = NULL;
    int st = lam_stack_read(ctx, &r, q);
    assert_int_equal(h5_open_ids(), 0);
    trials++;
    if (st < 0) {
      refused++;
      assert_null(r);
      assert_non_null(strstr(lam_errmsg(ctx), q));
    } else {
      if (!stacks_equal(s, r, 0)) print_message("flip at byte %zu gave another stack\n", pos);
      assert_true(stacks_equal(s, r, 0));
      lam_stack_free(r);
    }
  }
  print_message("bit flips: %d of %d refused (the rest hit unused bytes)\n", refused, trials);
  assert_true(refused >= trials * 9 / 10);
  free(b);
  lam_stack_free(s);
  fx_rmdir(dir);
  lam_ctx_free(ctx);
}

/* Replaces dataset obj of file path by an unfiltered one of the given type,
 * shape and data (HDF5's checksums stay valid: only our checks can tell). */
static void replace_dset(const char *path, const char *obj, hid_t type, int rank,
                         const hsize_t *dims, const void *data) {
  hid_t f = H5Fopen(path, H5F_ACC_RDWR, H5P_DEFAULT);
  assert_true(f >= 0);
  if (H5Lexists(f, obj, H5P_DEFAULT) > 0) assert_true(H5Ldelete(f, obj, H5P_DEFAULT) >= 0);
  if (data) {
    hid_t sp = H5Screate_simple(rank, dims, NULL);
    hid_t d = H5Dcreate2(f, obj, type, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    assert_true(d >= 0);
    assert_true(H5Dwrite(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) >= 0);
    H5Dclose(d);
    H5Sclose(sp);
  }
  assert_true(H5Fclose(f) >= 0);
}

static void set_attr_int(const char *path, const char *obj, const char *name, int64_t v) {
  hid_t f = H5Fopen(path, H5F_ACC_RDWR, H5P_DEFAULT);
  assert_true(f >= 0);
  hid_t o = H5Oopen(f, obj, H5P_DEFAULT);
  assert_true(o >= 0);
  if (H5Aexists(o, name) > 0) assert_true(H5Adelete(o, name) >= 0);
  hid_t sp = H5Screate(H5S_SCALAR);
  hid_t a = H5Acreate2(o, name, H5T_STD_I64LE, sp, H5P_DEFAULT, H5P_DEFAULT);
  assert_true(a >= 0);
  assert_true(H5Awrite(a, H5T_NATIVE_INT64, &v) >= 0);
  H5Aclose(a);
  H5Sclose(sp);
  H5Oclose(o);
  assert_true(H5Fclose(f) >= 0);
}

static void set_attr_str(const char *path, const char *obj, const char *name, const char *v) {
  hid_t f = H5Fopen(path, H5F_ACC_RDWR, H5P_DEFAULT);
  assert_true(f >= 0);
  hid_t o = H5Oopen(f, obj, H5P_DEFAULT);
  assert_true(o >= 0);
  if (H5Aexists(o, name) > 0) assert_true(H5Adelete(o, name) >= 0);
  hid_t sp = H5Screate(H5S_SCALAR), t = H5Tcopy(H5T_C_S1);
  H5Tset_size(t, H5T_VARIABLE); /* as h5py writes str */
  H5Tset_cset(t, H5T_CSET_UTF8);
  hid_t a = H5Acreate2(o, name, t, sp, H5P_DEFAULT, H5P_DEFAULT);
  assert_true(a >= 0);
  assert_true(H5Awrite(a, t, &v) >= 0);
  H5Aclose(a);
  H5Tclose(t);
  H5Sclose(sp);
  H5Oclose(o);
  assert_true(H5Fclose(f) >= 0);
}

/* Like replace_dset, chunked by `crow` rows and filtered by HDF5 itself. */
static void replace_dset_filtered(const char *path, const char *obj, hid_t type, int rank,
                                  const hsize_t *dims, const void *data, hsize_t crow,
                                  int shuffle, int deflate, int fletcher) {
  hid_t f = H5Fopen(path, H5F_ACC_RDWR, H5P_DEFAULT);
  assert_true(f >= 0);
  if (H5Lexists(f, obj, H5P_DEFAULT) > 0) assert_true(H5Ldelete(f, obj, H5P_DEFAULT) >= 0);
  hsize_t cd[3] = {crow, rank > 1 ? dims[1] : 0, rank > 2 ? dims[2] : 0};
  hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
  assert_true(H5Pset_chunk(dcpl, rank, cd) >= 0);
  if (shuffle) H5Pset_shuffle(dcpl);
  if (deflate) H5Pset_deflate(dcpl, (unsigned)deflate);
  if (fletcher) H5Pset_fletcher32(dcpl);
  hid_t sp = H5Screate_simple(rank, dims, NULL);
  hid_t d = H5Dcreate2(f, obj, type, sp, H5P_DEFAULT, dcpl, H5P_DEFAULT);
  assert_true(d >= 0);
  assert_true(H5Dwrite(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) >= 0);
  H5Dclose(d);
  H5Sclose(sp);
  H5Pclose(dcpl);
  assert_true(H5Fclose(f) >= 0);
}

/* All stored chunks of two datasets are byte-identical. Returns the count. */
static int same_chunks(const char *pa, const char *pb, const char *obj) {
  hid_t fa = H5Fopen(pa, H5F_ACC_RDONLY, H5P_DEFAULT), fb = H5Fopen(pb, H5F_ACC_RDONLY, H5P_DEFAULT);
  assert_true(fa >= 0 && fb >= 0);
  hid_t da = H5Dopen2(fa, obj, H5P_DEFAULT), db = H5Dopen2(fb, obj, H5P_DEFAULT);
  assert_true(da >= 0 && db >= 0);
  hid_t sa = H5Dget_space(da), sb = H5Dget_space(db);
  hsize_t na = 0, nb = 0;
  assert_true(H5Dget_num_chunks(da, sa, &na) >= 0 && H5Dget_num_chunks(db, sb, &nb) >= 0);
  assert_int_equal(na, nb);
  for (hsize_t k = 0; k < na; k++) {
    hsize_t oa[3], ob[3], za, zb;
    unsigned ma, mb;
    haddr_t aa, ab;
    assert_true(H5Dget_chunk_info(da, sa, k, oa, &ma, &aa, &za) >= 0);
    assert_true(H5Dget_chunk_info(db, sb, k, ob, &mb, &ab, &zb) >= 0);
    assert_int_equal(oa[0], ob[0]);
    assert_int_equal(za, zb);
    assert_int_equal(ma, mb);
    unsigned char *ba = malloc(za), *bb = malloc(zb);
    uint32_t fm;
    assert_true(H5Dread_chunk(da, H5P_DEFAULT, oa, &fm, ba) >= 0);
    assert_true(H5Dread_chunk(db, H5P_DEFAULT, ob, &fm, bb) >= 0);
    assert_memory_equal(ba, bb, za);
    free(ba);
    free(bb);
  }
  H5Sclose(sa);
  H5Sclose(sb);
  H5Dclose(da);
  H5Dclose(db);
  H5Fclose(fa);
  H5Fclose(fb);
  return (int)na;
}

static hsize_t chunk_rows(const char *path, const char *obj) {
  hid_t f = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
  hid_t d = H5Dopen2(f, obj, H5P_DEFAULT), dcpl = H5Dget_create_plist(d);
  hsize_t cd[3] = {0};
  assert_true(H5Pget_chunk(dcpl, 3, cd) >= 1);
  H5Pclose(dcpl);
  H5Dclose(d);
  H5Fclose(f);
  return cd[0];
}

/* Our parallel chunk pipeline writes exactly the chunks HDF5's own filters
 * write, plain H5Dread reads our files, and our reader reads datasets that
 * HDF5 filtered (other chunk sizes, other filter subsets, contiguous). */
static void test_pipeline_compat(void **state) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  const char *dir = fx_tmpdir();
  lam_stack *s = make_stack(ctx, 5); /* K: 20480 x 72 bytes, two chunks */
  int32_t nf = s->base->nf;
  hsize_t dk[3] = {(hsize_t)nf, 3, 3}, dw[1] = {(hsize_t)nf};
  const char *p = path_in(dir, "s.h5"), *q = path_in(dir, "q.h5"), *p32 = path_in(dir, "f.h5");
  for (int deflate = 0; deflate <= 4; deflate += 4) {
    lam_stack_write_opts o = {0, deflate};
    write_ok(ctx, s, p, &o);
    hsize_t crow = chunk_rows(p, "/levels/000_coarse/K");
    file_copy(p, q);
    replace_dset_filtered(q, "/levels/000_coarse/K", H5T_IEEE_F64LE, 3, dk, s->lev[0].K, crow,
                          deflate > 0, deflate, 1);
    assert_int_equal(same_chunks(p, q, "/levels/000_coarse/K"), 2);
    replace_dset_filtered(q, "/levels/003_attributes/weights", H5T_IEEE_F64LE, 1, dw,
                          s->lev[3].weights, (hsize_t)nf, deflate > 0, deflate, 1);
    assert_int_equal(same_chunks(p, q, "/levels/003_attributes/weights"), 1);
  }
  lam_stack_write_opts o32 = {1, 4};
  write_ok(ctx, s, p32, &o32);
  float *k32 = malloc(sizeof(float) * 9 * (size_t)nf);
  for (size_t i = 0; i < 9 * (size_t)nf; i++) k32[i] = (float)s->lev[0].K[i];
  file_copy(p32, q);
  replace_dset_filtered(q, "/levels/000_coarse/K", H5T_IEEE_F32LE, 3, dk, k32,
                        chunk_rows(p32, "/levels/000_coarse/K"), 1, 4, 1);
  assert_true(same_chunks(p32, q, "/levels/000_coarse/K") >= 1);

  /* HDF5's own reader on our chunks */
  hid_t f = H5Fopen(p32, H5F_ACC_RDONLY, H5P_DEFAULT);
  hid_t d = H5Dopen2(f, "/levels/000_coarse/K", H5P_DEFAULT);
  float *back = malloc(sizeof(float) * 9 * (size_t)nf);
  assert_true(H5Dread(d, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, back) >= 0);
  assert_memory_equal(back, k32, sizeof(float) * 9 * (size_t)nf);
  H5Dclose(d);
  H5Fclose(f);
  free(back);
  free(k32);

  /* our reader on what HDF5 filtered, in other ways */
  write_ok(ctx, s, p, NULL);
  static const struct { hsize_t crow; int shuffle, deflate, fletcher; } v[] = {
      {1000, 1, 6, 1}, {777, 0, 1, 0}, {4096, 0, 0, 1}, {20480, 1, 0, 0}, {97, 1, 9, 1}};
  for (size_t k = 0; k < sizeof v / sizeof v[0]; k++) {
    file_copy(p, q);
    replace_dset_filtered(q, "/levels/000_coarse/K", H5T_IEEE_F64LE, 3, dk, s->lev[0].K,
                          v[k].crow, v[k].shuffle, v[k].deflate, v[k].fletcher);
    replace_dset_filtered(q, "/levels/003_attributes/mask", H5T_STD_U8LE, 1, dw, s->lev[3].mask,
                          v[k].crow, v[k].shuffle, v[k].deflate, v[k].fletcher);
    lam_stack *r = read_ok(ctx, q);
    assert_true(stacks_equal(s, r, 0));
    lam_stack_free(r);
  }
  file_copy(p, q);
  replace_dset(q, "/levels/000_coarse/K", H5T_IEEE_F64LE, 3, dk, s->lev[0].K);
  lam_stack *r = read_ok(ctx, q);
  assert_true(stacks_equal(s, r, 0));
  lam_stack_free(r);
  /* a flipped byte in the second chunk of a multi-chunk dataset */
  haddr_t addr;
  hsize_t size;
  {
    hid_t f2 = H5Fopen(p, H5F_ACC_RDONLY, H5P_DEFAULT);
    hid_t d2 = H5Dopen2(f2, "/levels/000_coarse/K", H5P_DEFAULT), sp = H5Dget_space(d2);
    hsize_t off[3];
    unsigned fm;
    assert_true(H5Dget_chunk_info(d2, sp, 1, off, &fm, &addr, &size) >= 0);
    H5Sclose(sp);
    H5Dclose(d2);
    H5Fclose(f2);
  }
  size_t n;
  unsigned char *b = file_bytes(p, &n);
  b[addr + size / 3] ^= 0x80;
  file_put(q, b, n);
  free(b);
  read_fails(ctx, q, LAM_EFORMAT, "checksum mismatch in /levels/000_coarse/K");
  lam_stack_free(s);
  fx_rmdir(dir);
  lam_ctx_free(ctx);
}

/* Valid HDF5, wrong content: every range / shape / type check. */
static void test_bad_content(void **state) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  const char *dir = fx_tmpdir();
  lam_stack *s = make_stack(ctx, 2);
  const char *p = path_in(dir, "s.h5"), *q = path_in(dir, "bad.h5");
  write_ok(ctx, s, p, NULL);
  int32_t nv = s->base->nv, nf = s->base->nf;
  size_t n9 = 9 * (size_t)nf;

  /* editing with h5py-style attributes that still mean the same is fine */
  file_copy(p, q);
  set_attr_str(q, "/levels/000_coarse", "name", "coarse");
  lam_stack *r = read_ok(ctx, q);
  assert_true(stacks_equal(s, r, 0));
  lam_stack_free(r);

  int32_t *F = malloc(sizeof(int32_t) * 3 * (size_t)nf);
  memcpy(F, s->base->F, sizeof(int32_t) * 3 * (size_t)nf);
  F[3 * 5 + 1] = nv;
  hsize_t df[2] = {(hsize_t)nf, 3};
  file_copy(p, q);
  replace_dset(q, "/domain/faces", H5T_NATIVE_INT32, 2, df, F);
  read_fails(ctx, q, LAM_EFORMAT, "/domain/faces");
  free(F);

  double *K = malloc(sizeof(double) * n9);
  memcpy(K, s->lev[0].K, sizeof(double) * n9);
  hsize_t dk9[2] = {(hsize_t)nf, 9}, dk[3] = {(hsize_t)nf, 3, 3};
  file_copy(p, q);
  replace_dset(q, "/levels/000_coarse/K", H5T_NATIVE_DOUBLE, 2, dk9, K);
  read_fails(ctx, q, LAM_EFORMAT, "/levels/000_coarse/K has 2 dimensions, expected 3");
  K[40] = NAN;
  file_copy(p, q);
  replace_dset(q, "/levels/000_coarse/K", H5T_NATIVE_DOUBLE, 3, dk, K);
  read_fails(ctx, q, LAM_EFORMAT, "non-finite");
  int32_t *Ki = calloc(n9, sizeof(int32_t));
  file_copy(p, q);
  replace_dset(q, "/levels/000_coarse/K", H5T_NATIVE_INT32, 3, dk, Ki);
  read_fails(ctx, q, LAM_EFORMAT, "int32");
  free(Ki);
  free(K);

  uint8_t *mask = malloc((size_t)nf);
  memcpy(mask, s->lev[3].mask, (size_t)nf);
  mask[3] = 2;
  hsize_t d1[1] = {(hsize_t)nf};
  file_copy(p, q);
  replace_dset(q, "/levels/003_attributes/mask", H5T_NATIVE_UINT8, 1, d1, mask);
  read_fails(ctx, q, LAM_EFORMAT, "/levels/003_attributes/mask");
  free(mask);

  const lam__level *loc = &s->lev[2];
  int32_t *ids = malloc(sizeof(int32_t) * (size_t)loc->nstored);
  memcpy(ids, loc->idx, sizeof(int32_t) * (size_t)loc->nstored);
  int32_t t = ids[0];
  ids[0] = ids[1];
  ids[1] = t;
  hsize_t di[1] = {(hsize_t)loc->nstored};
  file_copy(p, q);
  replace_dset(q, "/levels/002_local/triangles", H5T_NATIVE_INT32, 1, di, ids);
  read_fails(ctx, q, LAM_EFORMAT, "increasing");
  free(ids);

  file_copy(p, q);
  replace_dset(q, "/levels/001_id___odd____/pin_offsets", 0, 0, NULL, NULL);
  read_fails(ctx, q, LAM_EFORMAT, "missing dataset /levels/001_id___odd____/pin_offsets");

  /* a gauge that is valid but not the one the base gives */
  assert_int_equal(s->npins, 1);
  int32_t pins[2] = {0, 1}, ptri[2] = {s->pin_tri[0], s->pin_tri[0]};
  hsize_t d2[1] = {2};
  double off[6] = {0};
  hsize_t do2[2] = {2, 3};
  file_copy(p, q);
  replace_dset(q, "/domain/pins", H5T_NATIVE_INT32, 1, d2, pins);
  replace_dset(q, "/domain/pin_triangles", H5T_NATIVE_INT32, 1, d2, ptri);
  for (int j = 0; j < s->nlev; j++) {
    char obj[128];
    static const char *links[] = {"000_coarse", "001_id___odd____", "002_local",
                                  "003_attributes"};
    snprintf(obj, sizeof obj, "/levels/%s/pin_offsets", links[j]);
    replace_dset(q, obj, H5T_NATIVE_DOUBLE, 2, do2, off);
  }
  read_fails(ctx, q, LAM_EFORMAT, "differ from the gauge");

  /* level groups are found by their number, whatever follows it */
  static const struct { const char *to, *why; } ren[] = {
      {"/levels/0002", NULL}, {"/levels/002_renamed_by_hand", NULL},
      {"/levels/2_local", "/levels/2_local: not a level name"},
      {"/levels/local", "/levels/local: not a level name"},
      {"/levels/001_again", "level index repeated"},
      {"/levels/004_beyond", "/levels/004_beyond: level index repeated or not below"}};
  for (size_t k = 0; k < sizeof ren / sizeof ren[0]; k++) {
    file_copy(p, q);
    hid_t f = H5Fopen(q, H5F_ACC_RDWR, H5P_DEFAULT);
    assert_true(H5Lmove(f, "/levels/002_local", f, ren[k].to, H5P_DEFAULT, H5P_DEFAULT) >= 0);
    H5Fclose(f);
    if (!ren[k].why) {
      r = read_ok(ctx, q);
      assert_true(stacks_equal(s, r, 0));
      lam_stack_free(r);
    } else {
      read_fails(ctx, q, LAM_EFORMAT, ren[k].why);
    }
  }

  /* attributes */
  file_copy(p, q);
  set_attr_int(q, "/levels", "count", 5);
  read_fails(ctx, q, LAM_EFORMAT, "/levels");
  file_copy(p, q);
  set_attr_int(q, "/levels/002_local", "enabled", 3);
  read_fails(ctx, q, LAM_EFORMAT, "enabled");
  file_copy(p, q);
  set_attr_int(q, "/levels/002_local", "index", 1);
  read_fails(ctx, q, LAM_EFORMAT, "index");
  file_copy(p, q);
  set_attr_int(q, "/levels/002_local", "stored", 3);
  read_fails(ctx, q, LAM_EFORMAT, "/levels/002_local/K has shape");
  file_copy(p, q);
  set_attr_int(q, "/levels/000_coarse", "sparse", 1); /* dense data, no triangles */
  read_fails(ctx, q, LAM_EFORMAT, "/levels/000_coarse");
  file_copy(p, q);
  set_attr_str(q, "/domain", "cot_max", "57");
  read_fails(ctx, q, LAM_EFORMAT, "cot_max");
  file_copy(p, q); /* a name that would break a listing's line or the terminal */
  set_attr_str(q, "/levels/000_coarse", "name", "co\narse\033[31m");
  read_fails(ctx, q, LAM_EFORMAT, "/levels/000_coarse: attribute name has a control character");
  file_copy(p, q);
  set_attr_int(q, "/levels/002_local", "weight", 101); /* past LAM_WEIGHT_MAX */
  read_fails(ctx, q, LAM_EFORMAT, "weight 101 is outside [-100, 100]");

  lam_stack_free(s);
  fx_rmdir(dir);
  lam_ctx_free(ctx);
}

/* A stack file holds its own data: a dataset whose values live in an
 * external raw file (holding the right values), an external link to the
 * same object of an identical stack, for a dataset or a whole level, and a
 * NUL byte inside a text attribute are each refused, naming the object. */
static void test_foreign_storage(void **state) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  const char *dir = fx_tmpdir();
  lam_stack *s = make_stack(ctx, 2);
  const char *p = path_in(dir, "s.h5"), *q = path_in(dir, "bad.h5");
  const char *o = path_in(dir, "other.h5"), *raw = path_in(dir, "K.raw");
  write_ok(ctx, s, p, NULL);
  write_ok(ctx, s, o, NULL);
  size_t n9 = 9 * (size_t)s->base->nf;
  FILE *fp = fopen(raw, "wb");
  assert_non_null(fp);
  assert_int_equal(fwrite(s->lev[0].K, sizeof(double), n9, fp), n9);
  fclose(fp);
  file_copy(p, q);
  hid_t f = H5Fopen(q, H5F_ACC_RDWR, H5P_DEFAULT);
  assert_true(f >= 0 && H5Ldelete(f, "/levels/000_coarse/K", H5P_DEFAULT) >= 0);
  hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
  assert_true(H5Pset_external(dcpl, raw, 0, (hsize_t)(n9 * sizeof(double))) >= 0);
  hsize_t dk[2] = {(hsize_t)s->base->nf, 9};
  hid_t sp = H5Screate_simple(2, dk, NULL);
  hid_t d = H5Dcreate2(f, "/levels/000_coarse/K", H5T_NATIVE_DOUBLE, sp, H5P_DEFAULT, dcpl,
                       H5P_DEFAULT);
  assert_true(d >= 0);
  H5Dclose(d);
  H5Sclose(sp);
  H5Pclose(dcpl);
  assert_true(H5Fclose(f) >= 0);
  read_fails(ctx, q, LAM_EFORMAT, "/levels/000_coarse/K keeps its values in 1 external file");

  static const struct { const char *obj, *why; } ext[] = {
      {"/levels/000_coarse/K", "/levels/000_coarse/K is an external link"},
      {"/levels/002_local", "/levels/002_local: an external or user-defined link"},
      {"/domain", "/domain is an external link"}};
  for (size_t k = 0; k < sizeof ext / sizeof ext[0]; k++) {
    file_copy(p, q);
    f = H5Fopen(q, H5F_ACC_RDWR, H5P_DEFAULT);
    assert_true(f >= 0 && H5Ldelete(f, ext[k].obj, H5P_DEFAULT) >= 0);
    assert_true(H5Lcreate_external(o, ext[k].obj, f, ext[k].obj, H5P_DEFAULT, H5P_DEFAULT) >= 0);
    assert_true(H5Fclose(f) >= 0);
    read_fails(ctx, q, LAM_EFORMAT, ext[k].why);
  }

  /* "co\0arse" as a fixed-size string: not read as "co" */
  file_copy(p, q);
  f = H5Fopen(q, H5F_ACC_RDWR, H5P_DEFAULT);
  hid_t g = H5Oopen(f, "/levels/000_coarse", H5P_DEFAULT);
  assert_true(g >= 0 && H5Adelete(g, "name") >= 0);
  hid_t t = H5Tcopy(H5T_C_S1);
  H5Tset_size(t, 7);
  H5Tset_strpad(t, H5T_STR_NULLPAD);
  sp = H5Screate(H5S_SCALAR);
  hid_t a = H5Acreate2(g, "name", t, sp, H5P_DEFAULT, H5P_DEFAULT);
  assert_true(a >= 0 && H5Awrite(a, t, "co\0arse") >= 0);
  H5Aclose(a);
  H5Sclose(sp);
  H5Tclose(t);
  H5Oclose(g);
  assert_true(H5Fclose(f) >= 0);
  read_fails(ctx, q, LAM_EFORMAT, "attribute name holds a NUL byte");

  lam_stack_free(s);
  fx_rmdir(dir);
  lam_ctx_free(ctx);
}

static void test_foreign_and_version(void **state) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  const char *dir = fx_tmpdir();
  /* valid HDF5, not ours */
  const char *f5 = path_in(dir, "foreign.h5");
  hid_t f = H5Fcreate(f5, H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  assert_true(f >= 0);
  double v[4] = {1, 2, 3, 4};
  hsize_t d[1] = {4};
  hid_t sp = H5Screate_simple(1, d, NULL);
  hid_t ds = H5Dcreate2(f, "data", H5T_IEEE_F64LE, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v);
  H5Dclose(ds);
  H5Sclose(sp);
  H5Fclose(f);
  read_fails(ctx, f5, LAM_EFORMAT, "not a lamina stack");
  set_attr_str(f5, "/", "lamina_format", "something-else");
  read_fails(ctx, f5, LAM_EFORMAT, "not a lamina stack");
  /* not HDF5 at all; missing; a folder */
  const char *txt = path_in(dir, "text.h5");
  file_put(txt, (const unsigned char *)"OFF\n3 1 0\n", 10);
  read_fails(ctx, txt, LAM_EFORMAT, "not an HDF5 file");
  read_fails(ctx, path_in(dir, "missing.h5"), LAM_EIO, NULL);
  read_fails(ctx, dir, LAM_EIO, NULL);

  /* versions */
  lam_stack *s = make_stack(ctx, 1);
  const char *p = path_in(dir, "s.h5"), *q = path_in(dir, "v.h5");
  write_ok(ctx, s, p, NULL);
  file_copy(p, q);
  set_attr_int(q, "/", "lamina_format_version", 2);
  read_fails(ctx, q, LAM_EUNSUPPORTED, "newer");
  file_copy(p, q);
  set_attr_int(q, "/", "lamina_format_version", 0);
  read_fails(ctx, q, LAM_EFORMAT, "lamina_format_version");
  file_copy(p, q);
  set_attr_int(q, "/", "lamina_format_version", 1); /* int64 instead of int32: fine */
  lam_stack *r = read_ok(ctx, q);
  assert_true(stacks_equal(s, r, 0));
  lam_stack_free(r);
  lam_stack_free(s);
  fx_rmdir(dir);
  lam_ctx_free(ctx);
}

/* The same stack gives the same bytes whatever the thread count (the
 * parallel pipeline is deterministic; objects carry no times). Only the
 * `created` attribute can differ, so the two writes are retried until they
 * fall in the same second. */
static void test_deterministic(void **state) {
  lam_ctx *c1 = NULL, *c2 = NULL;
  lam_ctx_opts o;
  lam_ctx_opts_default(&o);
  o.device = LAM_DEVICE_C;
  o.threads = 1;
  assert_int_equal(lam_ctx_new(&c1, &o), LAM_OK);
  o.threads = 2;
  assert_int_equal(lam_ctx_new(&c2, &o), LAM_OK);
  const char *dir = fx_tmpdir();
  lam_stack *s = make_stack(c2, 5);
  const char *p1 = path_in(dir, "t1.h5"), *p2 = path_in(dir, "t2.h5");
  int same_bytes = 0;
  for (int tries = 0; tries < 4 && !same_bytes; tries++) {
    write_ok(c1, s, p1, NULL);
    write_ok(c2, s, p2, NULL);
    size_t n1, n2;
    unsigned char *b1 = file_bytes(p1, &n1), *b2 = file_bytes(p2, &n2);
    same_bytes = n1 == n2 && memcmp(b1, b2, n1) == 0;
    assert_int_equal(n1, n2); /* the size never depends on the second */
    free(b1);
    free(b2);
  }
  assert_true(same_bytes);
  lam_stack_free(s);
  fx_rmdir(dir);
  lam_ctx_free(c1);
  lam_ctx_free(c2);
}

/* ---- atomicity ---------------------------------------------------------------- */

/* Entries of dir other than `keep` must be temporary files of the given
 * (dead) writers; returns how many there are. */
static int stray_files(const char *dir, const char *keep, const pid_t *dead, int ndead) {
  DIR *d = opendir(dir);
  assert_non_null(d);
  struct dirent *e;
  int n = 0;
  while ((e = readdir(d))) {
    if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, "..") || !strcmp(e->d_name, keep)) continue;
    int ours = 0;
    for (int k = 0; k < ndead; k++) {
      char tag[64];
      snprintf(tag, sizeof tag, ".tmp-%ld-", (long)dead[k]);
      ours |= e->d_name[0] == '.' && strstr(e->d_name, tag) != NULL;
    }
    if (!ours) print_message("unexpected file %s\n", e->d_name);
    assert_true(ours);
    n++;
  }
  closedir(d);
  return n;
}

/* The context of a forked writer: one thread, because libgomp's thread pool
 * does not survive fork (a parallel region in the child would hang). */
static lam_ctx *child_ctx(void) {
  lam_ctx_opts o;
  lam_ctx_opts_default(&o);
  o.device = LAM_DEVICE_C;
  o.threads = 1;
  lam_ctx *c = NULL;
  if (lam_ctx_new(&c, &o)) _exit(3);
  return c;
}

static void test_kill_hook(void **state) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  const char *dir = fx_tmpdir();
  lam_stack *a = make_stack(ctx, 2), *b = make_stack(ctx, 3);
  const char *p = path_in(dir, "s.h5");
  static const char *where[] = {"after_domain", "after_levels", "before_rename"};
  pid_t dead[3];
  for (int k = 0; k < 3; k++) {
    write_ok(ctx, a, p, NULL);
    fflush(NULL);
    pid_t pid = fork();
    assert_true(pid >= 0);
    if (pid == 0) {
      setenv("LAMINA_TEST_KILL_WRITE", where[k], 1);
      lam_stack_write(child_ctx(), b, p, NULL);
      _exit(0); /* the hook did not fire */
    }
    int status = 0;
    assert_int_equal(waitpid(pid, &status, 0), pid);
    assert_true(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
    dead[k] = pid;
    lam_stack *r = read_ok(ctx, p);
    assert_true(stacks_equal(a, r, 0));
    lam_stack_free(r);
    assert_int_equal(stray_files(dir, "s.h5", dead, k + 1), k + 1);
  }
  /* the next write does not trip over the dead writers' files */
  write_ok(ctx, b, p, NULL);
  lam_stack *r = read_ok(ctx, p);
  assert_true(stacks_equal(b, r, 0));
  lam_stack_free(r);
  assert_int_equal(stray_files(dir, "s.h5", dead, 3), 3);
  lam_stack_free(a);
  lam_stack_free(b);
  fx_rmdir(dir);
  lam_ctx_free(ctx);
}

/* SIGKILL at arbitrary moments of a loop of writes: the file is always
 * either the previous or a complete new stack. */
static void test_kill_timed(void **state) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  const char *dir = fx_tmpdir();
  lam_stack *a = make_stack(ctx, 2), *b = make_stack(ctx, 4);
  const char *p = path_in(dir, "s.h5");
  /* kills spread over one write's duration, and some after it */
  double t0 = lam__now_ms();
  write_ok(ctx, b, path_in(dir, "timing.h5"), NULL);
  double tw = lam__now_ms() - t0;
  assert_int_equal(unlink(path_in(dir, "timing.h5")), 0);
  write_ok(ctx, a, p, NULL);
  pid_t dead[7];
  int new_seen = 0;
  static const double frac[7] = {0.05, 0.2, 0.4, 0.6, 0.8, 1.5, 3.0};
  for (int k = 0; k < 7; k++) {
    fflush(NULL);
    pid_t pid = fork();
    assert_true(pid >= 0);
    if (pid == 0) {
      lam_ctx *c = child_ctx();
      for (;;) lam_stack_write(c, b, p, NULL);
    }
    long ns = (long)(frac[k] * tw * 1e6);
    struct timespec ts = {ns / 1000000000L, ns % 1000000000L};
    nanosleep(&ts, NULL);
    kill(pid, SIGKILL);
    int status = 0;
    assert_int_equal(waitpid(pid, &status, 0), pid);
    dead[k] = pid;
    lam_stack *r = read_ok(ctx, p);
    g_quiet = 1;
    int old_file = stacks_equal(a, r, 0), new_file = stacks_equal(b, r, 0);
    g_quiet = 0;
    assert_true(old_file || new_file);
    new_seen += new_file;
    lam_stack_free(r);
    assert_true(stray_files(dir, "s.h5", dead, k + 1) <= k + 1);
  }
  print_message("timed kills over writes of %.0f ms: the new stack was seen %d times of 7\n", tw,
                new_seen);
  lam_stack_free(a);
  lam_stack_free(b);
  fx_rmdir(dir);
  lam_ctx_free(ctx);
}

static void test_unwritable(void **state) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  const char *dir = fx_tmpdir();
  lam_stack *s = make_stack(ctx, 1);
  lam_mesh *m = s->base;
  /* no such folder */
  const char *p = path_in(dir, "nope/s.h5");
  assert_int_equal(lam_stack_write(ctx, s, p, NULL), LAM_EIO);
  assert_non_null(strstr(lam_errmsg(ctx), "nope"));
  assert_int_equal(lam_vtkhdf_write(ctx, m, path_in(dir, "nope/s.hdf")), LAM_EIO);
  /* the "folder" is a file */
  const char *file = path_in(dir, "plain");
  file_put(file, (const unsigned char *)"x", 1);
  assert_int_equal(lam_stack_write(ctx, s, path_in(dir, "plain/s.h5"), NULL), LAM_EIO);
  /* the target is a folder: the rename fails, the temporary file goes */
  const char *sub = path_in(dir, "sub.h5");
  assert_int_equal(mkdir(sub, 0755), 0);
  assert_int_equal(lam_stack_write(ctx, s, sub, NULL), LAM_EIO);
  assert_non_null(strstr(lam_errmsg(ctx), "rename"));
  assert_int_equal(lam_vtkhdf_write(ctx, m, path_in(dir, "sub.h5/../sub2.hdf")), LAM_OK);
  assert_int_equal(fx_dir_count(dir), 3); /* plain, sub.h5, sub2.hdf */
  /* a folder without write permission (root ignores permissions) */
  const char *ro = path_in(dir, "ro");
  assert_int_equal(mkdir(ro, 0555), 0);
  if (geteuid() != 0) {
    assert_int_equal(lam_stack_write(ctx, s, path_in(ro, "s.h5"), NULL), LAM_EIO);
    assert_int_equal(lam_vtkhdf_write(ctx, m, path_in(ro, "s.hdf")), LAM_EIO);
    assert_int_equal(fx_dir_count(ro), 0);
  }
  chmod(ro, 0755);
  /* root writes anywhere permissions allow, but not into sysfs */
  struct stat sb;
  if (geteuid() == 0 && stat("/sys/kernel", &sb) == 0) {
    assert_int_equal(lam_stack_write(ctx, s, "/sys/kernel/lamina-test.h5", NULL), LAM_EIO);
    assert_non_null(strstr(lam_errmsg(ctx), "/sys/kernel"));
    assert_int_equal(lam_vtkhdf_write(ctx, m, "/sys/kernel/lamina-test.hdf"), LAM_EIO);
    assert_int_equal(access("/sys/kernel/lamina-test.h5", F_OK), -1);
  }
  lam_stack_free(s);
  fx_rmdir(dir);
  lam_ctx_free(ctx);
}

/* ---- VTKHDF ---------------------------------------------------------------------- */

static int64_t read_i64_1(hid_t g, const char *name) {
  hid_t d = H5Dopen2(g, name, H5P_DEFAULT);
  assert_true(d >= 0);
  hid_t sp = H5Dget_space(d);
  assert_int_equal(H5Sget_simple_extent_npoints(sp), 1);
  hid_t t = H5Dget_type(d);
  assert_int_equal(H5Tget_class(t), H5T_INTEGER);
  assert_int_equal(H5Tget_size(t), 8); /* VTK reads these as vtkIdType */
  int64_t v = -1;
  assert_true(H5Dread(d, H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, &v) >= 0);
  H5Tclose(t);
  H5Sclose(sp);
  H5Dclose(d);
  return v;
}

static void *read_all(hid_t g, const char *name, hid_t mem, size_t esz, hsize_t *n) {
  hid_t d = H5Dopen2(g, name, H5P_DEFAULT);
  assert_true(d >= 0);
  hid_t sp = H5Dget_space(d);
  *n = (hsize_t)H5Sget_simple_extent_npoints(sp);
  void *b = malloc(*n * esz + 1);
  assert_true(H5Dread(d, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, b) >= 0);
  H5Sclose(sp);
  H5Dclose(d);
  return b;
}

static void test_vtkhdf(void **state) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  const char *dir = fx_tmpdir();
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 3, 0.2), LAM_OK);
  assert_int_equal(lam_vtkhdf_write(ctx, m, path_in(dir, "x.h5")), LAM_EUNSUPPORTED);
  assert_non_null(strstr(lam_errmsg(ctx), ".hdf"));
  assert_int_equal(lam_vtkhdf_write(ctx, m, path_in(dir, "x.vtkhdf")), LAM_EUNSUPPORTED);
  assert_int_equal(fx_dir_count(dir), 0);
  const char *p = path_in(dir, "x.hdf");
  assert_int_equal(lam_vtkhdf_write(ctx, m, p), LAM_OK);
  assert_int_equal(fx_dir_count(dir), 1);

  hid_t f = H5Fopen(p, H5F_ACC_RDONLY, H5P_DEFAULT);
  assert_true(f >= 0);
  hid_t g = H5Gopen2(f, "/VTKHDF", H5P_DEFAULT);
  assert_true(g >= 0);
  /* Version = [1, 0] as two integers */
  hid_t a = H5Aopen(g, "Version", H5P_DEFAULT);
  assert_true(a >= 0);
  hid_t sp = H5Aget_space(a);
  assert_int_equal(H5Sget_simple_extent_npoints(sp), 2);
  int ver[2] = {-1, -1};
  assert_true(H5Aread(a, H5T_NATIVE_INT, ver) >= 0);
  assert_int_equal(ver[0], 1);
  assert_int_equal(ver[1], 0);
  H5Sclose(sp);
  H5Aclose(a);
  /* Type = "UnstructuredGrid", a fixed string of exactly that length */
  a = H5Aopen(g, "Type", H5P_DEFAULT);
  assert_true(a >= 0);
  hid_t t = H5Aget_type(a);
  assert_int_equal(H5Tget_class(t), H5T_STRING);
  assert_int_equal(H5Tis_variable_str(t), 0);
  assert_int_equal(H5Tget_size(t), strlen("UnstructuredGrid"));
  char type[32] = {0};
  assert_true(H5Aread(a, t, type) >= 0);
  assert_string_equal(type, "UnstructuredGrid");
  H5Tclose(t);
  H5Aclose(a);

  assert_int_equal(read_i64_1(g, "NumberOfPoints"), m->nv);
  assert_int_equal(read_i64_1(g, "NumberOfCells"), m->nf);
  assert_int_equal(read_i64_1(g, "NumberOfConnectivityIds"), 3 * (int64_t)m->nf);
  hsize_t n;
  double *P = read_all(g, "Points", H5T_NATIVE_DOUBLE, 8, &n);
  assert_int_equal(n, 3 * (hsize_t)m->nv);
  assert_memory_equal(P, m->V, n * 8);
  free(P);
  int64_t *C = read_all(g, "Connectivity", H5T_NATIVE_INT64, 8, &n);
  assert_int_equal(n, 3 * (hsize_t)m->nf);
  for (hsize_t i = 0; i < n; i++) assert_int_equal(C[i], m->F[i]);
  free(C);
  int64_t *O = read_all(g, "Offsets", H5T_NATIVE_INT64, 8, &n);
  assert_int_equal(n, (hsize_t)m->nf + 1);
  for (hsize_t i = 0; i < n; i++) assert_int_equal(O[i], 3 * (int64_t)i);
  free(O);
  uint8_t *T = read_all(g, "Types", H5T_NATIVE_UINT8, 1, &n);
  assert_int_equal(n, (hsize_t)m->nf);
  for (hsize_t i = 0; i < n; i++) assert_int_equal(T[i], 5); /* VTK_TRIANGLE */
  free(T);
  H5Gclose(g);
  H5Fclose(f);

  /* points without cells are a valid (if dull) VTKHDF file */
  lam_mesh *pts = NULL;
  assert_int_equal(lam_mesh_new(ctx, &pts, 4, 0), LAM_OK);
  memcpy(pts->V, m->V, sizeof(double) * 12);
  const char *pp = path_in(dir, "points.hdf");
  assert_int_equal(lam_vtkhdf_write(ctx, pts, pp), LAM_OK);
  f = H5Fopen(pp, H5F_ACC_RDONLY, H5P_DEFAULT);
  g = H5Gopen2(f, "/VTKHDF", H5P_DEFAULT);
  assert_int_equal(read_i64_1(g, "NumberOfPoints"), 4);
  assert_int_equal(read_i64_1(g, "NumberOfCells"), 0);
  int64_t *O1 = read_all(g, "Offsets", H5T_NATIVE_INT64, 8, &n);
  assert_int_equal(n, 1);
  assert_int_equal(O1[0], 0);
  free(O1);
  H5Gclose(g);
  H5Fclose(f);
  assert_int_equal(unlink(pp), 0);
  lam_mesh_free(pts);

  /* a bad face index is refused before anything is written */
  m->F[7] = m->nv;
  assert_int_equal(lam_vtkhdf_write(ctx, m, path_in(dir, "bad.hdf")), LAM_EINDEX);
  assert_int_equal(fx_dir_count(dir), 1);
  lam_mesh_free(m);
  fx_rmdir(dir);
  lam_ctx_free(ctx);
}

/* The standard tools read the files and show our self-describing names. */
static int tool_output_has(const char *cmd, const char *needle) {
  FILE *fp = popen(cmd, "r");
  if (!fp) return -1;
  char line[4096];
  int found = 0;
  while (fgets(line, sizeof line, fp)) found |= strstr(line, needle) != NULL;
  int rc = pclose(fp);
  if (WIFEXITED(rc) && WEXITSTATUS(rc) == 127) return -1; /* tool missing */
  return WIFEXITED(rc) && WEXITSTATUS(rc) == 0 ? found : 0;
}

static void test_tools(void **state) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  const char *dir = fx_tmpdir();
  lam_stack *s = make_stack(ctx, 1);
  const char *p = path_in(dir, "s.h5");
  write_ok(ctx, s, p, NULL);
  char cmd[8192];
  snprintf(cmd, sizeof cmd, "h5ls -r '%s' 2>&1", p);
  int rc = tool_output_has(cmd, "/levels/002_local/triangles");
  if (rc < 0) {
    print_message("h5ls/h5dump not installed: skipped\n");
  } else {
    assert_int_equal(rc, 1);
    snprintf(cmd, sizeof cmd, "h5dump -a /lamina_format '%s' 2>&1", p);
    assert_int_equal(tool_output_has(cmd, "\"lamina-stack\""), 1);
    snprintf(cmd, sizeof cmd, "h5dump -p -H -d /levels/000_coarse/K '%s' 2>&1", p);
    assert_int_equal(tool_output_has(cmd, "CHECKSUM FLETCHER32"), 1);
    snprintf(cmd, sizeof cmd, "h5dump -a /levels/003_attributes/name '%s' 2>&1", p);
    assert_int_equal(tool_output_has(cmd, "\"attributes\""), 1);
    assert_int_equal(lam_vtkhdf_write(ctx, s->base, path_in(dir, "b.hdf")), LAM_OK);
    snprintf(cmd, sizeof cmd, "h5dump -A '%s' 2>&1", path_in(dir, "b.hdf"));
    assert_int_equal(tool_output_has(cmd, "\"UnstructuredGrid\""), 1);
  }
  lam_stack_free(s);
  fx_rmdir(dir);
  lam_ctx_free(ctx);
}

/* ---- id lists ------------------------------------------------------------------- */

static void idlist_bad(lam_ctx *ctx, const char *path, const char *text, int code,
                       const char *needle) {
  file_put(path, (const unsigned char *)text, strlen(text));
  int32_t *ids = (int32_t *)1, n = -1;
  int st = lam_idlist_read(ctx, path, &ids, &n);
  if (st != code || !strstr(lam_errmsg(ctx), needle))
    print_message("%s gave %d: %s\n", text, st, lam_errmsg(ctx));
  assert_int_equal(st, code);
  assert_null(ids);
  assert_int_equal(n, 0);
  assert_non_null(strstr(lam_errmsg(ctx), path));
  assert_non_null(strstr(lam_errmsg(ctx), needle));
}

static void test_idlist(void **state) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  const char *dir = fx_tmpdir();
  const char *p = path_in(dir, "ids.txt");
  const char *good = "# triangles of the nose\n12 7\t0\r\n\n  # indented comment\n"
                     "2147483647#tail comment\n5 5\n";
  file_put(p, (const unsigned char *)good, strlen(good));
  int32_t *ids = NULL, n = 0;
  assert_int_equal(lam_idlist_read(ctx, p, &ids, &n), LAM_OK);
  int32_t want[] = {12, 7, 0, 2147483647, 5, 5};
  assert_int_equal(n, 6);
  assert_memory_equal(ids, want, sizeof want);
  free(ids);
  /* no trailing newline, a single id */
  file_put(p, (const unsigned char *)"42", 2);
  assert_int_equal(lam_idlist_read(ctx, p, &ids, &n), LAM_OK);
  assert_int_equal(n, 1);
  assert_int_equal(ids[0], 42);
  free(ids);

  idlist_bad(ctx, p, "1 2\n3 x4\n", LAM_EFORMAT, ":2:");
  idlist_bad(ctx, p, "1\n2\n-3\n", LAM_EFORMAT, ":3:");
  idlist_bad(ctx, p, "1 2.5\n", LAM_EFORMAT, "'2.5'");
  idlist_bad(ctx, p, "# a\n\n2147483648\n", LAM_EFORMAT, ":3: id");
  idlist_bad(ctx, p, "99999999999999999999999\n", LAM_EFORMAT, "out of range");
  idlist_bad(ctx, p, "+4\n", LAM_EFORMAT, ":1:");
  idlist_bad(ctx, p, "7,8\n", LAM_EFORMAT, ":1:");
  idlist_bad(ctx, p, "# only a comment\n   \n", LAM_EEMPTY, "no ids");
  idlist_bad(ctx, p, "", LAM_EEMPTY, "no ids");
  const unsigned char nul[] = {'1', ' ', 0, '2', '\n'};
  file_put(p, nul, sizeof nul);
  assert_int_equal(lam_idlist_read(ctx, p, &ids, &n), LAM_EFORMAT);
  assert_null(ids);
  const char *missing = path_in(dir, "missing.txt");
  assert_int_equal(lam_idlist_read(ctx, missing, &ids, &n), LAM_EIO);
  assert_non_null(strstr(lam_errmsg(ctx), missing));
  fx_rmdir(dir);
  lam_ctx_free(ctx);
}

int main(int argc, char **argv) {
  if (argc > 1) cmocka_set_test_filter(argv[1]); /* e.g. test_kill* */
  /* the raw HDF5 calls of the tests themselves print nothing either */
  H5Eset_auto2(H5E_DEFAULT, NULL, NULL);
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_roundtrip),        cmocka_unit_test(test_roundtrip_compose),
      cmocka_unit_test(test_f32),              cmocka_unit_test(test_truncated),
      cmocka_unit_test(test_bitflip_data),     cmocka_unit_test(test_bitflip_scan),
      cmocka_unit_test(test_bad_content),      cmocka_unit_test(test_pipeline_compat),      cmocka_unit_test(test_foreign_and_version),
      cmocka_unit_test(test_foreign_storage), cmocka_unit_test(test_deterministic),
      cmocka_unit_test(test_kill_hook),        cmocka_unit_test(test_kill_timed),
      cmocka_unit_test(test_unwritable),       cmocka_unit_test(test_vtkhdf),
      cmocka_unit_test(test_tools),            cmocka_unit_test(test_idlist),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
