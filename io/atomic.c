/* atomic.c — atomic file replacement (see atomic.h). */
#include "io/atomic.h"

#include <errno.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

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

int lam__atomic_open(lam_ctx *ctx, lam__atomic *a, const char *path, int stdio) {
  memset(a, 0, sizeof *a);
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
  if (fd < 0) {
    char dir[4096];
    lam__dirname(path, dir, sizeof dir);
    free(a->path);
    free(a->tmp);
    memset(a, 0, sizeof *a);
    return LAM_ERROR_BACKEND(ctx, LAM_EIO, err, "%s: cannot create a file in folder %s: %s",
                             path, dir, strerror(err));
  }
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

void lam__atomic_abort(lam__atomic *a) {
  if (a->fp) fclose(a->fp);
  if (a->tmp) unlink(a->tmp);
  free(a->tmp);
  free(a->path);
  memset(a, 0, sizeof *a);
}

int lam__atomic_commit(lam_ctx *ctx, lam__atomic *a) {
  int err = 0;
  const char *what = "";
  if (a->fp) {
    FILE *fp = a->fp;
    a->fp = NULL;
    if (fflush(fp) != 0 || ferror(fp)) {
      err = errno ? errno : EIO;
      what = "write";
    } else if (fsync(fileno(fp)) != 0) {
      err = errno;
      what = "fsync";
    }
    if (fclose(fp) != 0 && !err) {
      err = errno;
      what = "close";
    }
  } else {
    int fd = open(a->tmp, O_RDONLY | O_CLOEXEC);
    if (fd < 0 || fsync(fd) != 0) {
      err = errno;
      what = "fsync";
    }
    if (fd >= 0) close(fd);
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
  /* Make the rename durable. File systems that cannot fsync a folder say
   * EINVAL; that is no reason to fail a write that is already in place. */
  char dir[4096];
  lam__dirname(a->path, dir, sizeof dir);
  int dfd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    if (fsync(dfd) != 0 && errno != EINVAL && errno != EROFS) err = errno;
    close(dfd);
  }
  int code = LAM_OK;
  if (err)
    code = LAM_ERROR_BACKEND(ctx, LAM_EIO, err, "%s: written, but syncing folder %s failed: %s",
                             a->path, dir, strerror(err));
  free(a->tmp);
  free(a->path);
  memset(a, 0, sizeof *a);
  return code;
}
