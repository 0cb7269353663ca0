/* test_atomic.c — writes are atomic: a failed write leaves nothing behind
 * and a previous file intact; the stdio-less mode (for HDF5) works too. */
#include "io_test.h"
#include "io/atomic.h"

#include <errno.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

static lam_ctx *ctx;

static int setup(void **state) {
  ctx = fx_ctx(LAM_DEVICE_C);
  return 0;
}
static int teardown(void **state) {
  lam_ctx_free(ctx);
  return 0;
}

static lam_mesh *small_mesh(void) {
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_grid(ctx, &m, 4, 0.1), LAM_OK);
  return m;
}

/* Folders we cannot write to: missing, a file in the way, and (when not
 * root, who may write anywhere) a read-only folder. */
static void test_unwritable_folder(void **state) {
  const char *dir = fx_tmpdir();
  lam_mesh *m = small_mesh();
  char path[8400];
  snprintf(path, sizeof path, "%s/missing/out.off", dir);
  assert_int_equal(lam_mesh_write(ctx, m, path, LAM_FMT_AUTO), LAM_EIO);
  assert_non_null(strstr(lam_errmsg(ctx), path));
  assert_non_null(strstr(lam_errmsg(ctx), "No such file"));
  assert_int_equal(lam_errbackend(ctx), ENOENT);

  const char *file = iot_file(dir, "plain", "x", 1);
  snprintf(path, sizeof path, "%s/out.ply", file);
  assert_int_equal(lam_mesh_write(ctx, m, path, LAM_FMT_AUTO), LAM_EIO);
  assert_int_equal(fx_dir_count(dir), 1);

  if (geteuid() != 0) {
    char ro[4200];
    snprintf(ro, sizeof ro, "%s/ro", dir);
    assert_int_equal(mkdir(ro, 0555), 0);
    snprintf(path, sizeof path, "%s/out.obj", ro);
    assert_int_equal(lam_mesh_write(ctx, m, path, LAM_FMT_AUTO), LAM_EIO);
    assert_int_equal(fx_dir_count(ro), 0);
    chmod(ro, 0755);
  }
  lam_mesh_free(m);
  fx_rmdir(dir);
}

/* A write that fails halfway (the file size limit stops it, like a full
 * disk) reports LAM_EIO, removes its temporary file and keeps the old one. */
static void test_failed_write_keeps_previous(void **state) {
  const char *dir = fx_tmpdir();
  lam_mesh *m = small_mesh(), *big = NULL;
  assert_int_equal(lam_mesh_sphere(ctx, &big, 4, 1.0), LAM_OK);
  static const char *exts[] = {"off", "obj", "ply", "stl"};
  for (int e = 0; e < 4; e++) {
    char path[4200];
    snprintf(path, sizeof path, "%s/mesh.%s", dir, exts[e]);
    assert_int_equal(lam_mesh_write(ctx, m, path, LAM_FMT_AUTO), LAM_OK);
    size_t n0;
    unsigned char *before = iot_slurp(path, &n0);
    assert_true(n0 < 8192);

    struct rlimit old, lim;
    getrlimit(RLIMIT_FSIZE, &old);
    lim = old;
    lim.rlim_cur = 8192;
    void (*prev)(int) = signal(SIGXFSZ, SIG_IGN);
    assert_int_equal(setrlimit(RLIMIT_FSIZE, &lim), 0);
    int st = lam_mesh_write(ctx, big, path, LAM_FMT_AUTO);
    setrlimit(RLIMIT_FSIZE, &old);
    signal(SIGXFSZ, prev);
    assert_int_equal(st, LAM_EIO);
    assert_non_null(strstr(lam_errmsg(ctx), path));

    assert_int_equal(fx_dir_count(dir), 1); /* no temporary file left */
    size_t n1;
    unsigned char *after = iot_slurp(path, &n1);
    assert_int_equal(n0, n1);
    assert_memory_equal(before, after, n0);
    free(before);
    free(after);
    lam_mesh *r = NULL;
    assert_int_equal(lam_mesh_read(ctx, &r, path, LAM_FMT_AUTO, NULL), LAM_OK);
    assert_int_equal(r->nf, m->nf);
    lam_mesh_free(r);
    unlink(path);
  }
  lam_mesh_free(m);
  lam_mesh_free(big);
  fx_rmdir(dir);
}

/* The rename itself fails (a non-empty folder is in the way): LAM_EIO,
 * the folder untouched, no temporary file. */
static void test_rename_fails(void **state) {
  const char *dir = fx_tmpdir();
  char path[4200];
  snprintf(path, sizeof path, "%s/target.off", dir);
  assert_int_equal(mkdir(path, 0755), 0);
  iot_file(path, "inside", "keep", 4);
  lam_mesh *m = small_mesh();
  assert_int_equal(lam_mesh_write(ctx, m, path, LAM_FMT_AUTO), LAM_EIO);
  assert_non_null(strstr(lam_errmsg(ctx), "rename"));
  assert_int_equal(fx_dir_count(dir), 1);
  assert_int_equal(fx_dir_count(path), 1);
  lam_mesh_free(m);
  fx_rmdir(dir);
}

/* Replacing an existing file works and a relative path (no folder part)
 * is written in the current folder. */
static void test_replace_and_relative(void **state) {
  const char *dir = fx_tmpdir();
  char cwd[4096];
  assert_non_null(getcwd(cwd, sizeof cwd));
  assert_int_equal(chdir(dir), 0);
  lam_mesh *m = small_mesh(), *r = NULL;
  iot_file(".", "rel.obj", "garbage", 7);
  assert_int_equal(lam_mesh_write(ctx, m, "rel.obj", LAM_FMT_AUTO), LAM_OK);
  assert_int_equal(lam_mesh_read(ctx, &r, "rel.obj", LAM_FMT_AUTO, NULL), LAM_OK);
  assert_int_equal(r->nv, m->nv);
  assert_int_equal(fx_dir_count("."), 1);
  struct stat sb;
  assert_int_equal(stat("rel.obj", &sb), 0);
  assert_true(sb.st_mode & S_IRUSR);
  assert_int_equal(chdir(cwd), 0);
  lam_mesh_free(m);
  lam_mesh_free(r);
  fx_rmdir(dir);
}

/* Replacing keeps the file's permission bits; a symbolic link is written
 * through (the file it names is replaced, the link stays a link); a
 * dangling one is replaced by the file. */
static void test_links_and_mode(void **state) {
  const char *dir = fx_tmpdir();
  char real[4200], link[4200], dang[4200];
  snprintf(real, sizeof real, "%s/real.obj", dir);
  snprintf(link, sizeof link, "%s/link.obj", dir);
  snprintf(dang, sizeof dang, "%s/dangling.obj", dir);
  lam_mesh *m = small_mesh(), *r = NULL;
  iot_file(dir, "real.obj", "garbage", 7);
  assert_int_equal(chmod(real, 0640), 0);
  assert_int_equal(symlink("real.obj", link), 0);
  assert_int_equal(lam_mesh_write(ctx, m, link, LAM_FMT_AUTO), LAM_OK);
  struct stat sb;
  assert_int_equal(lstat(link, &sb), 0);
  assert_true(S_ISLNK(sb.st_mode));
  assert_int_equal(stat(real, &sb), 0);
  assert_int_equal(sb.st_mode & 07777, 0640);
  assert_int_equal(lam_mesh_read(ctx, &r, real, LAM_FMT_AUTO, NULL), LAM_OK);
  assert_int_equal(r->nv, m->nv);
  lam_mesh_free(r);
  assert_int_equal(fx_dir_count(dir), 2); /* no temporary left */
  /* the same through the by-name mode (HDF5's) */
  assert_int_equal(chmod(real, 0600), 0);
  lam__atomic a;
  assert_int_equal(lam__atomic_open(ctx, &a, link, 0), LAM_OK);
  assert_int_equal(lam__atomic_commit(ctx, &a), LAM_OK);
  assert_int_equal(lstat(link, &sb), 0);
  assert_true(S_ISLNK(sb.st_mode));
  assert_int_equal(stat(real, &sb), 0);
  assert_int_equal(sb.st_mode & 07777, 0600);
  assert_int_equal(sb.st_size, 0);
  /* a name the temporary file could not extend is refused up front */
  char longp[4600];
  int nl = snprintf(longp, sizeof longp, "%s/", dir);
  for (int k = 0; k < LAM__ATOMIC_NAME_MAX - 3; k++) longp[nl++] = 'n';
  snprintf(longp + nl, sizeof longp - (size_t)nl, ".obj"); /* one byte too long */
  assert_int_equal(lam_mesh_write(ctx, m, longp, LAM_FMT_AUTO), LAM_EIO);
  assert_non_null(strstr(lam_errmsg(ctx), "lamina writes names of at most 230"));
  longp[strlen(longp) - 5] = 0; /* then the longest name: 226 + ".obj" */
  snprintf(longp + strlen(longp), 8, ".obj");
  assert_int_equal(lam_mesh_write(ctx, m, longp, LAM_FMT_AUTO), LAM_OK);
  assert_int_equal(unlink(longp), 0);
  assert_int_equal(symlink("nowhere/x.obj", dang), 0);
  assert_int_equal(lam_mesh_write(ctx, m, dang, LAM_FMT_AUTO), LAM_OK);
  assert_int_equal(lstat(dang, &sb), 0);
  assert_true(S_ISREG(sb.st_mode));
  lam_mesh_free(m);
  fx_rmdir(dir);
}

/* The mode for libraries that open files by name: create, let "them"
 * write through the temporary name, commit; and abort removes it all. */
static void test_by_name_mode(void **state) {
  const char *dir = fx_tmpdir();
  char path[4200];
  snprintf(path, sizeof path, "%s/stack.h5", dir);
  lam__atomic a;
  assert_int_equal(lam__atomic_open(ctx, &a, path, 0), LAM_OK);
  assert_null(a.fp);
  assert_int_equal(fx_dir_count(dir), 1);
  assert_string_not_equal(a.tmp, path);
  FILE *f = fopen(a.tmp, "wb");
  assert_non_null(f);
  fputs("payload", f);
  fclose(f);
  assert_int_equal(access(path, F_OK), -1); /* not visible before the commit */
  assert_int_equal(lam__atomic_commit(ctx, &a), LAM_OK);
  size_t n;
  unsigned char *b = iot_slurp(path, &n);
  assert_int_equal(n, 7);
  assert_memory_equal(b, "payload", 7);
  free(b);
  assert_int_equal(fx_dir_count(dir), 1);

  assert_int_equal(lam__atomic_open(ctx, &a, path, 1), LAM_OK);
  fputs("partial", a.fp);
  lam__atomic_abort(&a);
  lam__atomic_abort(&a); /* released: a second abort is harmless */
  assert_int_equal(fx_dir_count(dir), 1);
  b = iot_slurp(path, &n);
  assert_memory_equal(b, "payload", 7);
  free(b);
  fx_rmdir(dir);
}

/* Deferred commits: written files stay under their temporary names until
 * the batch commits (then byte-identical to an immediate write); a batch
 * freed without a commit leaves nothing; a failing rename is reported. */
static void test_deferred_batch(void **state) {
  const char *dir = fx_tmpdir();
  lam_mesh *m = small_mesh();
  char now[4200], later[4200], stack[4200], gone[4200];
  snprintf(now, sizeof now, "%s/now.off", dir);
  snprintf(later, sizeof later, "%s/later.off", dir);
  snprintf(stack, sizeof stack, "%s/later.h5", dir);
  snprintf(gone, sizeof gone, "%s/gone.off", dir);
  assert_int_equal(lam_mesh_write(ctx, m, now, LAM_FMT_AUTO), LAM_OK);

  lam__atomic_batch *b = lam__atomic_batch_new();
  assert_non_null(b);
  lam__atomic_defer(ctx, b);
  assert_int_equal(lam_mesh_write(ctx, m, later, LAM_FMT_AUTO), LAM_OK);
  lam__atomic a;
  assert_int_equal(lam__atomic_open(ctx, &a, stack, 0), LAM_OK); /* the by-name mode */
  FILE *f = fopen(a.tmp, "wb");
  fputs("payload", f);
  fclose(f);
  assert_int_equal(lam__atomic_commit(ctx, &a), LAM_OK);
  lam__atomic_defer(ctx, NULL);
  assert_int_equal(access(later, F_OK), -1); /* queued, not visible */
  assert_int_equal(access(stack, F_OK), -1);
  assert_int_equal(fx_dir_count(dir), 3);    /* now.off + two temporary files */
  char err[512];
  assert_int_equal(lam__atomic_batch_commit(b, err, sizeof err), 0);
  lam__atomic_batch_free(b);
  assert_int_equal(fx_dir_count(dir), 3);
  size_t n1, n2;
  unsigned char *b1 = iot_slurp(now, &n1), *b2 = iot_slurp(later, &n2);
  assert_int_equal(n1, n2);
  assert_memory_equal(b1, b2, n1);
  free(b1);
  free(b2);
  b1 = iot_slurp(stack, &n1);
  assert_int_equal(n1, 7);
  assert_memory_equal(b1, "payload", 7);
  free(b1);

  /* freed without a commit: the temporary file goes, nothing appears */
  b = lam__atomic_batch_new();
  lam__atomic_defer(ctx, b);
  assert_int_equal(lam_mesh_write(ctx, m, gone, LAM_FMT_AUTO), LAM_OK);
  lam__atomic_defer(ctx, NULL);
  assert_int_equal(fx_dir_count(dir), 4);
  lam__atomic_batch_free(b);
  assert_int_equal(fx_dir_count(dir), 3);
  assert_int_equal(access(gone, F_OK), -1);

  /* a rename that fails (a folder in the target's way) names the target */
  assert_int_equal(mkdir(gone, 0777), 0);
  char inner[4300];
  snprintf(inner, sizeof inner, "%s/x", gone);
  f = fopen(inner, "w");
  fclose(f);
  b = lam__atomic_batch_new();
  lam__atomic_defer(ctx, b);
  assert_int_equal(lam_mesh_write(ctx, m, gone, LAM_FMT_AUTO), LAM_OK);
  lam__atomic_defer(ctx, NULL);
  assert_int_equal(lam__atomic_batch_commit(b, err, sizeof err), -1);
  assert_non_null(strstr(err, gone));
  assert_non_null(strstr(err, "rename"));
  lam__atomic_batch_free(b);
  assert_int_equal(fx_dir_count(dir), 4); /* the folder, no temporary file */
  lam_mesh_free(m);
  fx_rmdir(dir);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_unwritable_folder),
      cmocka_unit_test(test_failed_write_keeps_previous),
      cmocka_unit_test(test_rename_fails),
      cmocka_unit_test(test_replace_and_relative),
      cmocka_unit_test(test_by_name_mode),
      cmocka_unit_test(test_links_and_mode),
      cmocka_unit_test(test_deferred_batch),
  };
  return cmocka_run_group_tests(tests, setup, teardown);
}
