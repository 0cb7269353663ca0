/*
 * idlist.c — lists of triangle or vertex ids in a text file (region
 * selections for extract: `--faces FILE`, `--vertices FILE`).
 *
 * Format: non-negative decimal integers separated by blanks or newlines;
 * '#' starts a comment that runs to the end of the line. The ids are
 * returned in file order (duplicates kept: the region code decides what a
 * repeated id means). Anything else is an error naming the file and line.
 */
#include "engine/internal.h"
#include "io/textscan.h"

#include <errno.h>
#include <stdio.h>
#include <sys/stat.h>

/* Reads the whole file into a malloc'ed buffer (not NUL-terminated). Works
 * for regular files and pipes alike. */
static int read_all(lam_ctx *ctx, const char *path, char **buf, size_t *len) {
  *buf = NULL;
  *len = 0;
  FILE *fp = lam__fopen_read(path);
  if (!fp)
    return LAM_ERROR_BACKEND(ctx, LAM_EIO, errno, "%s: cannot open: %s", path, strerror(errno));
  int st = LAM_OK;
  struct stat sb;
  size_t cap = 1 << 16, n = 0;
  /* a pipe is read to its end, but not a device without one (/dev/zero) */
  const size_t stream_max = (size_t)1 << 28;
  int regular = fstat(fileno(fp), &sb) == 0 && S_ISREG(sb.st_mode);
  if (regular && sb.st_size > 0) {
    if ((uint64_t)sb.st_size > (uint64_t)SIZE_MAX - 1) {
      st = LAM_ERROR(ctx, LAM_ENOMEM, "%s: file of %lld bytes is too large", path,
                     (long long)sb.st_size);
      goto cleanup;
    }
    cap = (size_t)sb.st_size + 1; /* +1 so reading to EOF needs no regrowth */
  }
  char *b = lam__alloc(ctx, cap, 1, "id list file");
  if (!b) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (;;) {
    size_t got = fread(b + n, 1, cap - n, fp);
    n += got;
    if (got == 0) break;
    if (n == cap) {
      if (!regular && cap >= stream_max) {
        free(b);
        st = LAM_ERROR(ctx, LAM_EFORMAT, "%s: more than %zu MiB and no end: not an id list",
                       path, stream_max >> 20);
        goto cleanup;
      }
      if (cap > SIZE_MAX / 2) {
        free(b);
        st = LAM_ERROR(ctx, LAM_ENOMEM, "%s: file too large", path);
        goto cleanup;
      }
      char *nb = realloc(b, cap * 2);
      if (!nb) {
        free(b);
        st = LAM_ERROR(ctx, LAM_ENOMEM, "out of memory reading %s", path);
        goto cleanup;
      }
      b = nb;
      cap *= 2;
    }
  }
  if (ferror(fp)) {
    int err = errno;
    free(b);
    st = LAM_ERROR_BACKEND(ctx, LAM_EIO, err, "%s: read error: %s", path, strerror(err));
    goto cleanup;
  }
  *buf = b;
  *len = n;
cleanup:
  fclose(fp);
  return st;
}

int lam_idlist_read(lam_ctx *ctx, const char *path, int32_t **ids, int32_t *n) {
  *ids = NULL;
  *n = 0;
  char *buf = NULL;
  size_t len = 0;
  int32_t *out = NULL;
  int st = read_all(ctx, path, &buf, &len);
  if (st) return st;
  /* Every id takes at least two bytes (a digit and a separator) except the
   * last: len/2 + 1 bounds the count without a counting pass. */
  size_t cap = len / 2 + 1;
  out = lam__alloc(ctx, cap, sizeof *out, "id list");
  if (!out) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  size_t count = 0;
  lam__text t = {buf, buf + len, 1};
  for (;;) {
    lam__text_ws(&t, '#');
    if (t.p >= t.end) break;
    char tok[32];
    int64_t v = 0;
    const char *q = lam__is_digit((unsigned char)*t.p) ? lam__parse_int(t.p, t.end, &v) : NULL;
    if (!q || (q < t.end && !lam__is_space((unsigned char)*q) && *q != '#')) {
      st = LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: expected a non-negative integer id, found %s",
                     path, (long long)t.line, lam__text_tok(&t, tok));
      goto cleanup;
    }
    if (v > INT32_MAX) {
      st = LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: id %s is out of range (at most %d)", path,
                     (long long)t.line, lam__text_tok(&t, tok), INT32_MAX);
      goto cleanup;
    }
    if (count == (size_t)INT32_MAX) {
      st = LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: more than %d ids", path, (long long)t.line,
                     INT32_MAX);
      goto cleanup;
    }
    out[count++] = (int32_t)v;
    t.p = q;
  }
  if (count == 0) {
    st = LAM_ERROR(ctx, LAM_EEMPTY, "%s: no ids in the file", path);
    goto cleanup;
  }
  int32_t *fit = realloc(out, count * sizeof *out);
  if (fit) out = fit;
  *ids = out;
  *n = (int32_t)count;
  out = NULL;
cleanup:
  free(out);
  free(buf);
  return st;
}
