/* atomic.c — atomic file replacement (see atomic.h). */
#define _GNU_SOURCE /* realpath */
#include "io/atomic.h"

#include <errno.h>
#include <fcntl.h>
#include <stdatomic.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

/* The temporary files in flight, for lam_atomic_remove_temps in a signal
 * handler: lock-free slots (a write beyond them is simply not tracked). */
#define LAM__TEMPS_MAX 64
static char *_Atomic lam__temps[LAM__TEMPS_MAX];

static void lam__temp_track(char *tmp) {
  for (int i = 0; i < LAM__TEMPS_MAX; i++) {
    char *none = NULL;
    if (atomic_compare_exchange_strong(&lam__temps[i], &none, tmp)) return;
  }
}

static void lam__temp_untrack(char *tmp) {
  for (int i = 0; i < LAM__TEMPS_MAX; i++) {
    char *was = tmp;
    if (atomic_compare_exchange_strong(&lam__temps[i], &was, NULL)) return;
  }
}

void lam_atomic_remove_temps(void) {
  for (int i = 0; i < LAM__TEMPS_MAX; i++) {
    char *p = atomic_load(&lam__temps[i]);
    if (p) unlink(p); /* async-signal-safe */
  }
}

long lam__atomic_temp_pid(const char *name) {
  if (name[0] != '.') return 0;
  const char *p = strstr(name + 1, ".tmp-");
  if (!p || p == name + 1) return 0;
  char *end;
  long pid = strtol(p + 5, &end, 10);
  if (!(pid > 0 && *end == '-')) return 0;
  for (int k = 1; k <= 8; k++) /* the %08x salt of lam__atomic_open */
    if (!((end[k] >= '0' && end[k] <= '9') || (end[k] >= 'a' && end[k] <= 'f'))) return 0;
  return end[9] ? 0 : pid;
}

/* The folder part of path ("." when there is none), in buf. */
static void lam__dirname(const char *path, char *buf, size_t cap) {
  const char *slash = strrchr(path, '/');
  size_t n = slash ? (size_t)(slash - path) : 0;
  if (slash && n == 0) n = 1; /* "/file" lives in "/" */
  if (!slash) {
    snprintf(buf, cap, ".");
  } else {
    snprintf(buf, cap, "%.*s", (int)n, path);
  }
}

/* lam__atomic_open on the resolved target; mode >= 0: the permission bits
 * of the file it replaces */
static int lam__atomic_open_at(lam_ctx *ctx, lam__atomic *a, const char *path, int stdio,
                               int mode) {
  size_t n = strlen(path);
  a->path = lam__alloc(ctx, n + 1, 1, "output path");
  a->tmp = lam__alloc(ctx, n + 64, 1, "temporary path");
  if (!a->path || !a->tmp) {
    lam__atomic_abort(a);
    return LAM_ENOMEM;
  }
  memcpy(a->path, path, n + 1);
  const char *slash = strrchr(path, '/');
  int dlen = slash ? (int)(slash - path + 1) : 0;
  const char *base = path + dlen;
  if (strlen(base) > LAM__ATOMIC_NAME_MAX) {
    lam__atomic_abort(a);
    return LAM_ERROR(ctx, LAM_EIO, "%s: the file name is %zu bytes, lamina writes names of at "
                     "most %d (its temporary file beside it needs the rest of 255)", path,
                     strlen(base), LAM__ATOMIC_NAME_MAX);
  }
  /* A hidden name beside the target; O_EXCL and a fresh suffix per try so
   * concurrent writers never share a temporary file. */
  int fd = -1, err = 0;
  for (unsigned tries = 0; tries < 64 && fd < 0; tries++) {
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    unsigned salt = (unsigned)ts.tv_nsec ^ (unsigned)(uintptr_t)a ^ (tries * 2654435761u);
    snprintf(a->tmp, n + 64, "%.*s.%s.tmp-%ld-%08x", dlen, path, base, (long)getpid(), salt);
    fd = open(a->tmp, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    err = errno;
    if (fd < 0 && err != EEXIST) break;
  }
  if (fd >= 0) lam__temp_track(a->tmp);
  if (fd < 0) {
    char dir[4096];
    lam__dirname(path, dir, sizeof dir);
    free(a->path);
    free(a->tmp);
    memset(a, 0, sizeof *a);
    return LAM_ERROR_BACKEND(ctx, LAM_EIO, err, "%s: cannot create a file in folder %s: %s",
                             path, dir, strerror(err));
  }
  if (mode >= 0) (void)fchmod(fd, (mode_t)mode); /* best effort (setgid, say) */
  if (stdio) {
    a->fp = fdopen(fd, "wb");
    if (!a->fp) {
      err = errno;
      close(fd);
      lam__atomic_abort(a);
      return LAM_ERROR_BACKEND(ctx, LAM_EIO, err, "%s: cannot open a stream: %s", path,
                               strerror(err));
    }
    setvbuf(a->fp, NULL, _IOFBF, 1 << 20);
  } else if (close(fd) != 0) {
    err = errno;
    lam__atomic_abort(a);
    return LAM_ERROR_BACKEND(ctx, LAM_EIO, err, "%s: %s", path, strerror(err));
  }
  return LAM_OK;
}

int lam__atomic_open(lam_ctx *ctx, lam__atomic *a, const char *path, int stdio) {
  memset(a, 0, sizeof *a);
  /* A symbolic link to a file is written through (the file it names is
   * replaced, the link stays: an in-place edit of a linked stack edits the
   * stack), and a replaced file keeps its permission bits. */
  struct stat lsb, sb;
  char *real = lstat(path, &lsb) == 0 && S_ISLNK(lsb.st_mode) ? realpath(path, NULL) : NULL;
  if (real) path = real;
  int mode = stat(path, &sb) == 0 && S_ISREG(sb.st_mode) ? (int)(sb.st_mode & 07777) : -1;
  int st = lam__atomic_open_at(ctx, a, path, stdio, mode);
  free(real);
  return st;
}

void lam__atomic_abort(lam__atomic *a) {
  if (a->fp) fclose(a->fp);
  if (a->tmp) {
    unlink(a->tmp);
    lam__temp_untrack(a->tmp);
  }
  free(a->tmp);
  free(a->path);
  memset(a, 0, sizeof *a);
}

/* fsync of a closed file, by name: 0 or errno. */
static int lam__fsync_path(const char *path) {
  int fd = open(path, O_RDONLY | O_CLOEXEC);
  int err = fd < 0 || fsync(fd) != 0 ? errno : 0;
  if (fd >= 0) close(fd);
  return err;
}

/* Makes renames in path's folder (in dir) durable: 0 or errno. File
 * systems that cannot fsync a folder say EINVAL; that is no reason to fail
 * a write that is already in place. */
static int lam__fsync_dir(const char *path, char *dir, size_t cap) {
  lam__dirname(path, dir, cap);
  int dfd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC), err = 0;
  if (dfd >= 0) {
    if (fsync(dfd) != 0 && errno != EINVAL && errno != EROFS) err = errno;
    close(dfd);
  }
  return err;
}

struct lam__atomic_batch {
  size_t n, cap;
  char **tmp, **path; /* owned; tmp[k] NULL once renamed */
};

lam__atomic_batch *lam__atomic_batch_new(void) { return calloc(1, sizeof(lam__atomic_batch)); }

void lam__atomic_defer(lam_ctx *ctx, lam__atomic_batch *b) { ctx->atomic_batch = b; }

/* Moves a's names into b. Returns 0, or -1 when out of memory (a kept). */
static int lam__batch_push(lam__atomic_batch *b, lam__atomic *a) {
  if (b->n == b->cap) {
    size_t nc = b->cap ? 2 * b->cap : 8;
    char **t = realloc(b->tmp, nc * sizeof *t);
    if (t) b->tmp = t;
    char **p = t ? realloc(b->path, nc * sizeof *p) : NULL;
    if (!p) return -1;
    b->path = p;
    b->cap = nc;
  }
  b->tmp[b->n] = a->tmp;
  b->path[b->n++] = a->path;
  memset(a, 0, sizeof *a);
  return 0;
}

int lam__atomic_batch_commit(lam__atomic_batch *b, char *err, size_t errlen) {
  /* every file's data first, then the renames, then each folder once */
  for (size_t k = 0; k < b->n; k++) {
    int e = b->tmp[k] ? lam__fsync_path(b->tmp[k]) : 0;
    if (e) {
      snprintf(err, errlen, "%s: fsync failed: %s", b->path[k], strerror(e));
      return -1;
    }
  }
  for (size_t k = 0; k < b->n; k++) {
    if (!b->tmp[k]) continue;
    if (rename(b->tmp[k], b->path[k]) != 0) {
      snprintf(err, errlen, "%s: rename failed: %s", b->path[k], strerror(errno));
      return -1;
    }
    lam__temp_untrack(b->tmp[k]);
    free(b->tmp[k]);
    b->tmp[k] = NULL;
  }
  char dir[4096], prev[4096] = "";
  for (size_t k = 0; k < b->n; k++) {
    lam__dirname(b->path[k], dir, sizeof dir);
    if (!strcmp(dir, prev)) continue; /* a task's outputs share a folder */
    int e = lam__fsync_dir(b->path[k], dir, sizeof dir);
    if (e) {
      snprintf(err, errlen, "%s: written, but syncing folder %s failed: %s", b->path[k], dir,
               strerror(e));
      return -1;
    }
    snprintf(prev, sizeof prev, "%s", dir);
  }
  return 0;
}

void lam__atomic_batch_free(lam__atomic_batch *b) {
  if (!b) return;
  for (size_t k = 0; k < b->n; k++) {
    if (b->tmp[k]) {
      unlink(b->tmp[k]);
      lam__temp_untrack(b->tmp[k]);
    }
    free(b->tmp[k]);
    free(b->path[k]);
  }
  free(b->tmp);
  free(b->path);
  free(b);
}

int lam__atomic_commit(lam_ctx *ctx, lam__atomic *a) {
  int err = 0;
  const char *what = "";
  lam__atomic_batch *defer = ctx ? ctx->atomic_batch : NULL;
  if (a->fp) {
    FILE *fp = a->fp;
    a->fp = NULL;
    if (fflush(fp) != 0 || ferror(fp)) {
      err = errno ? errno : EIO;
      what = "write";
    } else if (!defer && fsync(fileno(fp)) != 0) {
      err = errno;
      what = "fsync";
    }
    if (fclose(fp) != 0 && !err) {
      err = errno;
      what = "close";
    }
  } else if (!defer && (err = lam__fsync_path(a->tmp))) {
    what = "fsync";
  }
  if (!err && defer) { /* synced and renamed by lam__atomic_batch_commit */
    if (lam__batch_push(defer, a) == 0) return LAM_OK;
    err = ENOMEM;
    what = "queueing";
  }
  if (!err && rename(a->tmp, a->path) != 0) {
    err = errno;
    what = "rename";
  }
  if (err) {
    int code = LAM_ERROR_BACKEND(ctx, LAM_EIO, err, "%s: %s failed: %s", a->path, what,
                                 strerror(err));
    lam__atomic_abort(a);
    return code;
  }
  char dir[4096];
  err = lam__fsync_dir(a->path, dir, sizeof dir);
  int code = LAM_OK;
  if (err)
    code = LAM_ERROR_BACKEND(ctx, LAM_EIO, err, "%s: written, but syncing folder %s failed: %s",
                             a->path, dir, strerror(err));
  lam__temp_untrack(a->tmp);
  free(a->tmp);
  free(a->path);
  memset(a, 0, sizeof *a);
  return code;
}
