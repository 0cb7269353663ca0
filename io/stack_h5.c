/*
 * stack_h5.c — a lam_stack in one HDF5 file: lam_stack_write and
 * lam_stack_read. The layout, its version rules and the measured float32
 * error are documented in io/FORMAT.md; keep the two in step.
 *
 * Writing. Objects use the HDF5 1.10 object format, whose metadata (superblock,
 * object headers with their attributes, chunk indexes, heaps) all carry
 * checksums; every dataset is chunked (~1 MiB chunks) and filtered through
 * shuffle + deflate (level from the options; none at level 0) + Fletcher32,
 * so a flipped bit anywhere in data or metadata fails the read instead of
 * returning wrong numbers. The filters run on all the context's threads
 * (our own implementation of exactly HDF5's three filters, see "The chunk
 * pipeline"); HDF5 itself only stores and finds chunks. Objects carry no
 * modification times, so two writes of one stack differ only in the
 * `created` attribute. The file is written under a temporary name in the
 * target's folder, closed, fsynced and renamed over the target (io/atomic.h):
 * a failure or a kill leaves the previous file as it was. A killed writer
 * leaves its temporary file (".NAME.tmp-PID-XXXXXXXX") behind; nothing ever
 * reads it and later writes use fresh names.
 *
 * Reading validates before anything is built: the format name and version,
 * every dataset's type and shape, the ranges (indices, sortedness, 0/1
 * flags, finite values) and every checksum (metadata by HDF5, data chunks by
 * our decoder or HDF5's). The domain is then rebuilt from the stored base
 * (lam__stack_init_domain) and the stored gauge (pins and their reference
 * triangles) must equal the recomputed one. Errors name the file and the
 * object; HDF5 prints nothing.
 *
 * Threads: HDF5 1.10 is called from the calling thread only (io/h5_priv.h);
 * OpenMP threads only shuffle, compress and checksum memory.
 */
#include "engine/stack_priv.h"
#include "io/atomic.h"
#include "io/h5_priv.h"

#include <errno.h>
#include <fcntl.h>
#include <float.h>
#include <math.h>
#include <signal.h>
#include <stddef.h>
#include <stdio.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>
#include <zlib.h>

#define LAM__FORMAT_NAME "lamina-stack"
#define LAM__FORMAT_VERSION 1
#define LAM__CHUNK_BYTES (1u << 20)
#define LAM__OBJ_MAX 320   /* object paths in messages */
#define LAM__LINK_MAX 256  /* level group names we accept */
#define LAM__LEVELS_MAX (1 << 20)

/* ------------------------------------------------------------------------ */
/* Shared HDF5 helpers (io/h5_priv.h)                                        */
/* ------------------------------------------------------------------------ */

static herr_t lasterr_cb(unsigned n, const H5E_error2_t *e, void *data) {
  lam__h5err *h = data;
  const char *d = e->desc ? e->desc : "";
  if (n == 0) snprintf(h->msg, sizeof h->msg, "%s", *d ? d : "unknown HDF5 error");
  /* the POSIX driver's "file write failed: time = ..., filename = ...,
   * errno = 28, error message = 'No space left on device', buf = ...":
   * its first words and the system's message */
  const char *sys = n == 0 ? strstr(d, "error message = '") : NULL, *colon = strchr(d, ':');
  if (sys && colon && colon < sys) {
    sys += strlen("error message = '");
    const char *end = strchr(sys, '\'');
    snprintf(h->msg, sizeof h->msg, "%.*s: %.*s", (int)(colon - d), d,
             (int)(end ? end - sys : (ptrdiff_t)strlen(sys)), sys);
  }
  if (strstr(d, "checksum")) h->checksum = 1;
  return 0;
}

void lam__h5_lasterr(lam__h5err *e) {
  memset(e, 0, sizeof *e);
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, lasterr_cb, e);
  if (!e->msg[0]) snprintf(e->msg, sizeof e->msg, "unknown HDF5 error");
  H5Eclear2(H5E_DEFAULT);
}

void lam__h5_quiet(lam__h5quiet *q) {
  q->fn = NULL;
  q->data = NULL;
  H5Eget_auto2(H5E_DEFAULT, &q->fn, &q->data);
  H5Eset_auto2(H5E_DEFAULT, NULL, NULL);
}

void lam__h5_loud(const lam__h5quiet *q) { H5Eset_auto2(H5E_DEFAULT, q->fn, q->data); }

void lam_h5_skip_exit_cleanup(void) { H5dont_atexit(); }

hid_t lam__h5_fapl(int modern) {
  hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
  if (fapl < 0) return fapl;
  if (H5Pset_fapl_sec2(fapl) < 0 || H5Pset_file_locking(fapl, 0, 1) < 0 ||
      (modern && H5Pset_libver_bounds(fapl, H5F_LIBVER_V110, H5F_LIBVER_V110) < 0)) {
    H5Pclose(fapl);
    return -1;
  }
  return fapl;
}

static int attr_write(hid_t obj, const char *name, hid_t ftype, hid_t mtype, hid_t space,
                      const void *v) {
  int rc = -1;
  hid_t a = H5Acreate2(obj, name, ftype, space, H5P_DEFAULT, H5P_DEFAULT);
  if (a >= 0 && H5Awrite(a, mtype, v) >= 0) rc = 0;
  if (a >= 0 && H5Aclose(a) < 0) rc = -1;
  return rc;
}

int lam__h5_attr_str(hid_t obj, const char *name, const char *value) {
  size_t n = strlen(value);
  int rc = -1;
  hid_t t = H5Tcopy(H5T_C_S1), sp = H5Screate(H5S_SCALAR);
  /* HDF5 has no zero-length fixed strings: "" is stored as one NUL. */
  if (t >= 0 && sp >= 0 && H5Tset_size(t, n ? n : 1) >= 0 && H5Tset_strpad(t, H5T_STR_NULLPAD) >= 0 &&
      H5Tset_cset(t, H5T_CSET_ASCII) >= 0)
    rc = attr_write(obj, name, t, t, sp, n ? value : "");
  if (t >= 0) H5Tclose(t);
  if (sp >= 0) H5Sclose(sp);
  return rc;
}

int lam__h5_attr_scalar(hid_t obj, const char *name, hid_t ftype, hid_t mtype, const void *v) {
  hid_t sp = H5Screate(H5S_SCALAR);
  int rc = sp >= 0 ? attr_write(obj, name, ftype, mtype, sp, v) : -1;
  if (sp >= 0) H5Sclose(sp);
  return rc;
}

int lam__h5_attr_vec(hid_t obj, const char *name, hid_t ftype, hid_t mtype, hsize_t n,
                     const void *v) {
  hid_t sp = H5Screate_simple(1, &n, NULL);
  int rc = sp >= 0 ? attr_write(obj, name, ftype, mtype, sp, v) : -1;
  if (sp >= 0) H5Sclose(sp);
  return rc;
}

void lam__h5_kill_hook(const char *where) {
  const char *e = getenv("LAMINA_TEST_KILL_WRITE");
  size_t n = strlen(where);
  if (!e || strncmp(e, where, n)) return;
  if (!e[n]) raise(SIGKILL);
  if (!strcmp(e + n, ":TERM")) raise(SIGTERM);
}

/* ------------------------------------------------------------------------ */
/* Writing                                                                   */
/* ------------------------------------------------------------------------ */

typedef struct wr {
  lam_ctx *ctx;
  const char *path;  /* the target, for messages */
  int deflate;
} wr;

static int wfail(wr *w, const char *obj) {
  lam__h5err e;
  lam__h5_lasterr(&e);
  return LAM_ERROR(w->ctx, LAM_EIO, "%s: cannot write %s: %s", w->path, obj, e.msg);
}

/* A group with a description attribute. */
static hid_t wr_group(wr *w, hid_t loc, const char *name, const char *desc) {
  hid_t gcpl = H5Pcreate(H5P_GROUP_CREATE), g = -1;
  if (gcpl >= 0 && H5Pset_obj_track_times(gcpl, 0) >= 0)
    g = H5Gcreate2(loc, name, H5P_DEFAULT, gcpl, H5P_DEFAULT);
  if (gcpl >= 0) H5Pclose(gcpl);
  if (g >= 0 && lam__h5_attr_str(g, "description", desc) < 0) {
    H5Gclose(g);
    g = -1;
  }
  return g;
}

/* ------------------------------------------------------------------------ */
/* The chunk pipeline, in parallel                                           */
/* ------------------------------------------------------------------------ */

/* HDF5 runs its filters one chunk at a time on the calling thread, and
 * deflate of float64 data runs at ~50 MB/s. So large datasets go through
 * the same pipeline here — shuffle, deflate, Fletcher32, byte for byte what
 * HDF5's filters produce (tests compare the chunks) — on all the context's
 * threads, and only the finished chunks pass through HDF5
 * (H5Dwrite_chunk / H5Dread_chunk, called from the calling thread alone:
 * HDF5's error stack and its quiet setting are per thread). Files written by
 * anything else with other filters are read by plain H5Dread. */

typedef struct lam__pipe {
  int shuffle, deflate, fletcher; /* filter index in the pipeline, or -1 */
  int level;                      /* deflate level */
} lam__pipe;

/* HDF5's H5_checksum_fletcher32: 16-bit big-endian words, sums reduced
 * every 360 words, an odd last byte as a high byte. */
static uint32_t fletcher32(const uint8_t *d, size_t n) {
  size_t len = n / 2;
  uint32_t s1 = 0, s2 = 0;
  while (len) {
    size_t t = len > 360 ? 360 : len;
    len -= t;
    do {
      s1 += (uint32_t)((uint32_t)d[0] << 8 | d[1]);
      d += 2;
      s2 += s1;
    } while (--t);
    s1 = (s1 & 0xffff) + (s1 >> 16);
    s2 = (s2 & 0xffff) + (s2 >> 16);
  }
  if (n % 2) {
    s1 += (uint32_t)*d << 8;
    s2 += s1;
    s1 = (s1 & 0xffff) + (s1 >> 16);
    s2 = (s2 & 0xffff) + (s2 >> 16);
  }
  s1 = (s1 & 0xffff) + (s1 >> 16);
  s2 = (s2 & 0xffff) + (s2 >> 16);
  return s2 << 16 | s1;
}

/* HDF5's shuffle: byte k of every element goes to plane k. A no-op for
 * one-byte types or a single element, like H5Z_filter_shuffle. */
static void shuffle(uint8_t *dst, const uint8_t *src, size_t n, size_t esz, int inverse) {
  size_t ne = n / esz;
  for (size_t k = 0; k < esz; k++)
    for (size_t i = 0; i < ne; i++) {
      if (inverse) dst[i * esz + k] = src[k * ne + i];
      else dst[k * ne + i] = src[i * esz + k];
    }
  memcpy(dst + ne * esz, src + ne * esz, n - ne * esz);
}

/* Encodes one chunk of n bytes (zero-padded to cb) from src into a or b
 * (each cap bytes); *out points at the result, *outn its size. Returns 0,
 * or -1 when zlib fails (out of memory). */
static int encode_chunk(const lam__pipe *p, size_t esz, const uint8_t *src, size_t n, size_t cb,
                        uint8_t *a, uint8_t *b, size_t cap, uint8_t **out, size_t *outn) {
  const uint8_t *cur = src;
  size_t len = cb;
  if (n < cb) { /* the edge chunk: HDF5 stores whole chunks */
    memcpy(a, src, n);
    memset(a + n, 0, cb - n);
    cur = a;
  }
  if (p->shuffle >= 0 && esz > 1 && cb / esz > 1) {
    uint8_t *dst = cur == a ? b : a;
    shuffle(dst, cur, cb, esz, 0);
    cur = dst;
  }
  if (p->deflate >= 0) {
    uint8_t *dst = cur == a ? b : a;
    uLongf zl = (uLongf)(cap - 4);
    if (compress2(dst, &zl, cur, (uLong)len, p->level) != Z_OK) return -1;
    cur = dst;
    len = zl;
  }
  if (p->fletcher >= 0) {
    uint8_t *dst = (uint8_t *)cur;
    if (cur == src) { /* never write into the caller's array */
      memcpy(a, src, len);
      dst = a;
    }
    uint32_t f = fletcher32(dst, len);
    for (int k = 0; k < 4; k++) dst[len + (size_t)k] = (uint8_t)(f >> (8 * k));
    cur = dst;
    len += 4;
  }
  *out = (uint8_t *)cur;
  *outn = len;
  return 0;
}

/* Writes all chunks of dataset d (first dimension `n0` rows of `rowb`
 * bytes, `crow` rows per chunk, element size esz) from data, already in the
 * file's byte order. */
static int put_chunks(wr *w, hid_t d, const char *obj, const lam__pipe *p, hsize_t n0,
                      size_t rowb, hsize_t crow, size_t esz, const void *data) {
  int st = LAM_OK;
  size_t cb = (size_t)crow * rowb, cap = compressBound((uLong)cb) + 8;
  hsize_t nch = (n0 + crow - 1) / crow;
  int T = w->ctx->threads > 0 ? w->ctx->threads : 1;
  int B = (hsize_t)(2 * T) < nch ? 2 * T : (int)nch;
  uint8_t *mem = lam__alloc(w->ctx, (size_t)B, 2 * cap, "chunk buffers");
  uint8_t **out = lam__alloc(w->ctx, (size_t)B, sizeof *out, "chunk list");
  size_t *outn = lam__alloc(w->ctx, (size_t)B, sizeof *outn, "chunk sizes");
  if (!mem || !out || !outn) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (hsize_t c0 = 0; c0 < nch && !st; c0 += (hsize_t)B) {
    int nb = (hsize_t)B < nch - c0 ? B : (int)(nch - c0), bad = 0;
#pragma omp parallel for num_threads(T) if (T > 1 && nb > 1) schedule(dynamic, 1) reduction(| : bad)
    for (int b = 0; b < nb; b++) {
      hsize_t r0 = (c0 + (hsize_t)b) * crow, rows = n0 - r0 < crow ? n0 - r0 : crow;
      uint8_t *a = mem + 2 * cap * (size_t)b;
      bad |= encode_chunk(p, esz, (const uint8_t *)data + (size_t)r0 * rowb, (size_t)rows * rowb,
                          cb, a, a + cap, cap, &out[b], &outn[b]);
    }
    if (bad) {
      st = LAM_ERROR(w->ctx, LAM_ENOMEM, "%s: out of memory compressing %s", w->path, obj);
      break;
    }
    for (int b = 0; b < nb; b++) {
      hsize_t off[3] = {(c0 + (hsize_t)b) * crow, 0, 0};
      if (H5Dwrite_chunk(d, H5P_DEFAULT, 0, off, outn[b], out[b]) < 0) {
        st = wfail(w, obj);
        break;
      }
    }
  }
cleanup:
  free(mem);
  free(out);
  free(outn);
  return st;
}

/* One chunked, filtered, checksummed dataset loc/name of `rank` dims from
 * memory `data` (type mtype), stored as ftype, with its three describing
 * attributes. obj is its full path, for messages. */
static int wr_dset(wr *w, hid_t loc, const char *obj, const char *name, hid_t ftype,
                   hid_t mtype, int rank, const hsize_t *dims, const void *data,
                   const char *desc, const char *shape, const char *units) {
  int st = LAM_OK;
  hid_t space = -1, dcpl = -1, d = -1;
  hsize_t maxd[3], chunk[3];
  size_t row = H5Tget_size(ftype);
  for (int k = 1; k < rank; k++) row *= (size_t)dims[k];
  hsize_t rows = LAM__CHUNK_BYTES / row;
  if (rows < 1) rows = 1;
  if (rows > dims[0]) rows = dims[0] ? dims[0] : 1;
  for (int k = 0; k < rank; k++) {
    maxd[k] = dims[k];
    chunk[k] = k ? dims[k] : rows;
  }
  /* A chunk may not exceed a fixed dimension: an empty dataset (a sparse
   * level storing nothing) gets an unlimited first dimension instead. */
  if (dims[0] == 0) maxd[0] = H5S_UNLIMITED;
  if ((space = H5Screate_simple(rank, dims, maxd)) < 0 ||
      (dcpl = H5Pcreate(H5P_DATASET_CREATE)) < 0 || H5Pset_chunk(dcpl, rank, chunk) < 0 ||
      H5Pset_fill_time(dcpl, H5D_FILL_TIME_NEVER) < 0 || H5Pset_obj_track_times(dcpl, 0) < 0 ||
      (w->deflate > 0 && (H5Pset_shuffle(dcpl) < 0 || H5Pset_deflate(dcpl, (unsigned)w->deflate) < 0)) ||
      H5Pset_fletcher32(dcpl) < 0 ||
      (d = H5Dcreate2(loc, name, ftype, space, H5P_DEFAULT, dcpl, H5P_DEFAULT)) < 0 ||
      lam__h5_attr_str(d, "description", desc) < 0 || lam__h5_attr_str(d, "shape", shape) < 0 ||
      lam__h5_attr_str(d, "units", units) < 0) {
    st = wfail(w, obj);
  } else if (dims[0] > 0) {
    /* Our own pipeline when memory already has the file's byte order
     * (little-endian hosts); else HDF5 converts and filters. */
    lam__pipe pipe = {w->deflate > 0 ? 0 : -1, w->deflate > 0 ? 1 : -1, w->deflate > 0 ? 2 : 0,
                      w->deflate};
    if (H5Tequal(mtype, ftype) > 0)
      st = put_chunks(w, d, obj, &pipe, dims[0], row, rows, H5Tget_size(ftype), data);
    else if (H5Dwrite(d, mtype, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0)
      st = wfail(w, obj);
  }
  if (d >= 0 && H5Dclose(d) < 0 && !st) st = wfail(w, obj);
  if (dcpl >= 0) H5Pclose(dcpl);
  if (space >= 0) H5Sclose(space);
  return st;
}

/* A float array written as float64, or as float32 (rounded to nearest). */
static int wr_real(wr *w, hid_t loc, const char *obj, const char *name, int f32, int rank,
                   const hsize_t *dims, const double *x, const char *desc, const char *shape,
                   const char *units) {
  if (!f32)
    return wr_dset(w, loc, obj, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, rank, dims, x, desc,
                   shape, units);
  size_t n = 1;
  for (int k = 0; k < rank; k++) n *= (size_t)dims[k];
  float *y = lam__alloc(w->ctx, n, sizeof *y, "float32 copy of a level");
  if (!y) return LAM_ENOMEM;
  for (size_t i = 0; i < n; i++) y[i] = (float)x[i];
  int st = wr_dset(w, loc, obj, name, H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, rank, dims, y, desc,
                   shape, units);
  free(y);
  return st;
}

/* Link names allow anything but '/' and "."; we keep a readable subset so
 * h5ls output and shell paths stay simple. The `name` attribute is exact. */
static void level_link(char *buf, size_t cap, int j, const char *name) {
  int n = snprintf(buf, cap, "%03d", j);
  if (!name[0] || n < 0 || (size_t)n + 2 >= cap) return;
  size_t k = (size_t)n;
  buf[k++] = '_';
  for (const char *p = name; *p && k + 1 < cap && k < 4 + 48; p++) {
    unsigned char c = (unsigned char)*p;
    int ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
             c == '_' || c == '-' || c == '.' || c == '+';
    buf[k++] = ok ? (char)c : '_';
  }
  buf[k] = 0;
}

static int wr_root(wr *w, hid_t file, const lam_stack_write_opts *o) {
  int32_t version = LAM__FORMAT_VERSION;
  char lamver[32], created[32], creator[96];
  unsigned maj = 0, min = 0, rel = 0;
  H5get_libversion(&maj, &min, &rel);
  snprintf(lamver, sizeof lamver, "%d.%d.%d", LAM_VERSION_MAJOR, LAM_VERSION_MINOR,
           LAM_VERSION_PATCH);
  snprintf(creator, sizeof creator, "lamina %s with HDF5 %u.%u.%u", lamver, maj, min, rel);
  /* SOURCE_DATE_EPOCH (reproducible builds' convention) stands in for the
   * time: `lamina run` sets it so that shards write the same bytes */
  time_t now = time(NULL);
  const char *sde = getenv("SOURCE_DATE_EPOCH");
  char *end = NULL;
  long long e = sde ? strtoll(sde, &end, 10) : -1;
  if (sde && end != sde && !*end && e >= 0) now = (time_t)e;
  struct tm tm;
  if (!gmtime_r(&now, &tm) || !strftime(created, sizeof created, "%Y-%m-%dT%H:%M:%SZ", &tm))
    snprintf(created, sizeof created, "unknown");
  if (lam__h5_attr_str(file, "lamina_format", LAM__FORMAT_NAME) < 0 ||
      lam__h5_attr_scalar(file, "lamina_format_version", H5T_STD_I32LE, H5T_NATIVE_INT32,
                          &version) < 0 ||
      lam__h5_attr_str(file, "lamina_version", lamver) < 0 ||
      lam__h5_attr_str(file, "created", created) < 0 ||
      lam__h5_attr_str(file, "creator", creator) < 0 ||
      lam__h5_attr_str(file, "precision",
                       o->f32 ? "K and weights float32, everything else float64/int32"
                              : "float64") < 0 ||
      lam__h5_attr_str(file, "description",
                       "lamina detail stack: a base mesh with its gauge (/domain) and ordered "
                       "detail levels of per-triangle 3x3 transforms (/levels); layout in "
                       "io/FORMAT.md of the lamina sources") < 0)
    return wfail(w, "the root attributes");
  return LAM_OK;
}

static int wr_domain(wr *w, hid_t file, const lam_stack *s) {
  int st = LAM_OK;
  const lam_mesh *m = s->base;
  hid_t g = wr_group(w, file, "domain",
                     "the base surface S_0 on which every level is defined, and the gauge "
                     "(pins) of its Poisson solves");
  if (g < 0) return wfail(w, "/domain");
  if (lam__h5_attr_scalar(g, "degenerate_eps", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                          &s->dopts.degenerate_eps) < 0 ||
      lam__h5_attr_scalar(g, "cot_max", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                          &s->dopts.cot_max) < 0 ||
      lam__h5_attr_str(g, "options",
                       "degenerate_eps: a triangle with 2A <= eps * (longest edge)^2 is "
                       "dropped; cot_max: cotangents of a triangle with any |cot| above it are "
                       "clamped to [0, cot_max]") < 0) {
    st = wfail(w, "/domain attributes");
    goto cleanup;
  }
  hsize_t dv[2] = {(hsize_t)m->nv, 3}, df[2] = {(hsize_t)m->nf, 3}, dp[1] = {(hsize_t)s->npins};
  LAM_TRY(st = wr_dset(w, g, "/domain/vertices", "vertices", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                       2, dv, m->V, "positions of the base mesh vertices (S_0)",
                       "#V x 3 (x, y, z)", "mesh units"));
  LAM_TRY(st = wr_dset(w, g, "/domain/faces", "faces", H5T_STD_I32LE, H5T_NATIVE_INT32, 2, df,
                       m->F,
                       "triangles of the base mesh as 0-based vertex indices, counter-clockwise "
                       "seen from outside",
                       "#F x 3", "vertex index"));
  LAM_TRY(st = wr_dset(w, g, "/domain/pins", "pins", H5T_STD_I32LE, H5T_NATIVE_INT32, 1, dp,
                       s->pins,
                       "gauge: vertices held at their (offset) base position in every rebuild, "
                       "one per connected component plus vertices on no kept triangle; sorted "
                       "increasing",
                       "#pins", "vertex index"));
  LAM_TRY(st = wr_dset(w, g, "/domain/pin_triangles", "pin_triangles", H5T_STD_I32LE,
                       H5T_NATIVE_INT32, 1, dp, s->pin_tri,
                       "reference triangle of each pin: the levels' pin offsets are expressed in "
                       "its base frame Q0",
                       "#pins", "triangle index"));
cleanup:
  if (H5Gclose(g) < 0 && !st) st = wfail(w, "/domain");
  return st;
}

static int wr_level(wr *w, hid_t levels, const lam_stack *s, int j, int f32) {
  const lam__level *l = &s->lev[j];
  int st = LAM_OK;
  char link[80], obj[96], what[128];
  level_link(link, sizeof link, j, l->name);
  snprintf(obj, sizeof obj, "/levels/%.80s", link);
  hid_t g = wr_group(w, levels, link,
                     "one detail level: a 3x3 transform per triangle in the base frames, and "
                     "its attributes");
  if (g < 0) return wfail(w, obj);
  int32_t idx = j, inv = l->inverted ? 1 : 0, en = l->enabled ? 1 : 0, sp = l->sparse ? 1 : 0;
  int64_t stored = l->nstored;
  if (lam__h5_attr_str(g, "name", l->name) < 0 ||
      lam__h5_attr_scalar(g, "index", H5T_STD_I32LE, H5T_NATIVE_INT32, &idx) < 0 ||
      lam__h5_attr_scalar(g, "weight", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &l->weight) < 0 ||
      lam__h5_attr_scalar(g, "inverted", H5T_STD_I32LE, H5T_NATIVE_INT32, &inv) < 0 ||
      lam__h5_attr_scalar(g, "enabled", H5T_STD_I32LE, H5T_NATIVE_INT32, &en) < 0 ||
      lam__h5_attr_scalar(g, "sparse", H5T_STD_I32LE, H5T_NATIVE_INT32, &sp) < 0 ||
      lam__h5_attr_scalar(g, "stored", H5T_STD_I64LE, H5T_NATIVE_INT64, &stored) < 0) {
    snprintf(what, sizeof what, "%.96s attributes", obj);
    st = wfail(w, what);
    goto cleanup;
  }
  hsize_t dk[3] = {(hsize_t)l->nstored, 3, 3}, df[1] = {(hsize_t)s->base->nf},
          dp[2] = {(hsize_t)s->npins, 3};
#define LVL(name) (snprintf(what, sizeof what, "%.96s/%.16s", obj, name), what)
  LAM_TRY(st = wr_real(w, g, LVL("K"), "K", f32, 3, dk, l->K,
                       l->sparse ? "per-triangle detail transform K = Q0^T H Q0 in the base "
                                   "triangle's orthonormal frame Q0 = [t, n x t, n], for the "
                                   "triangles listed in `triangles` (all others: K = I)"
                                 : "per-triangle detail transform K = Q0^T H Q0 in the base "
                                   "triangle's orthonormal frame Q0 = [t, n x t, n]",
                       l->sparse ? "#stored x 3 x 3 (row, column)" : "#F x 3 x 3 (row, column)",
                       "1 (dimensionless)"));
  if (l->sparse)
    LAM_TRY(st = wr_dset(w, g, LVL("triangles"), "triangles", H5T_STD_I32LE, H5T_NATIVE_INT32,
                         1, dk, l->idx,
                         "sparse storage: the triangles whose K is stored, increasing; every "
                         "other triangle has K = I",
                         "#stored", "triangle index"));
  if (l->weights)
    LAM_TRY(st = wr_real(w, g, LVL("weights"), "weights", f32, 1, df, l->weights,
                         "per-triangle influence weight a (replaces the level's `weight` "
                         "attribute)",
                         "#F", "1 (dimensionless)"));
  if (l->mask)
    LAM_TRY(st = wr_dset(w, g, LVL("mask"), "mask", H5T_STD_U8LE, H5T_NATIVE_UINT8, 1, df,
                         l->mask,
                         "per-triangle visibility delta: 1 applies the level, 0 leaves the "
                         "triangle as the other levels make it",
                         "#F", "0 or 1"));
  if (l->rank)
    LAM_TRY(st = wr_dset(w, g, LVL("rank"), "rank", H5T_STD_I32LE, H5T_NATIVE_INT32, 1, df,
                         l->rank,
                         "per-triangle logical order key: on each triangle the levels apply in "
                         "increasing rank; negative = this level is omitted there",
                         "#F", "order key"));
  LAM_TRY(st = wr_dset(w, g, LVL("pin_offsets"), "pin_offsets", H5T_IEEE_F64LE,
                       H5T_NATIVE_DOUBLE, 2, dp, l->pin_offset,
                       "d: motion of each pin from the level's source to its target surface, in "
                       "the base frame Q0 of the pin's reference triangle",
                       "#pins x 3", "mesh units"));
#undef LVL
cleanup:
  if (H5Gclose(g) < 0 && !st) st = wfail(w, obj);
  return st;
}

/* float32 stores finite values only up to FLT_MAX; refuse rather than write
 * an Inf the reader would reject. */
static int check_f32(lam_ctx *ctx, const char *path, const lam_stack *s) {
  for (int j = 0; j < s->nlev; j++) {
    const lam__level *l = &s->lev[j];
    size_t nk = 9 * (size_t)l->nstored, nw = l->weights ? (size_t)s->base->nf : 0;
    for (size_t i = 0; i < nk + nw; i++) {
      double x = i < nk ? l->K[i] : l->weights[i - nk];
      if (!(fabs(x) <= FLT_MAX))
        return LAM_ERROR(ctx, LAM_EINVAL,
                         "%s: level %d (%s) holds %g, beyond float32; write it as float64", path,
                         j, l->name, x);
    }
  }
  return LAM_OK;
}

int lam_stack_write(lam_ctx *ctx, const lam_stack *s, const char *path,
                    const lam_stack_write_opts *opts) {
  lam_stack_write_opts o = {0, 4};
  if (opts) o = *opts;
  if (o.deflate < 0 || o.deflate > 9)
    return LAM_ERROR(ctx, LAM_EINVAL, "%s: deflate level %d is not in 0..9", path, o.deflate);
  int st = LAM_OK;
  if (o.f32 && (st = check_f32(ctx, path, s))) return st;
  wr w = {ctx, path, o.deflate};
  lam__h5quiet q;
  lam__h5_quiet(&q);
  lam__atomic a;
  memset(&a, 0, sizeof a);
  hid_t fapl = -1, fcpl = -1, file = -1, levels = -1;
  if ((st = lam__atomic_open(ctx, &a, path, 0))) goto cleanup;
  if ((fapl = lam__h5_fapl(1)) < 0 || (fcpl = H5Pcreate(H5P_FILE_CREATE)) < 0 ||
      H5Pset_obj_track_times(fcpl, 0) < 0 ||
      (file = H5Fcreate(a.tmp, H5F_ACC_TRUNC, fcpl, fapl)) < 0) {
    st = wfail(&w, "a new HDF5 file");
    goto cleanup;
  }
  LAM_TRY(st = wr_root(&w, file, &o));
  LAM_TRY(st = wr_domain(&w, file, s));
  lam__h5_kill_hook("after_domain");
  int32_t count = s->nlev;
  if ((levels = wr_group(&w, file, "levels",
                         "detail levels in stack order; level k is the group whose name starts "
                         "with k as three or more digits")) < 0 ||
      lam__h5_attr_scalar(levels, "count", H5T_STD_I32LE, H5T_NATIVE_INT32, &count) < 0) {
    st = wfail(&w, "/levels");
    goto cleanup;
  }
  for (int j = 0; j < s->nlev; j++) LAM_TRY(st = wr_level(&w, levels, s, j, o.f32));
  lam__h5_kill_hook("after_levels");
  herr_t rc = H5Gclose(levels);
  levels = -1;
  if (rc < 0 || H5Fclose(file) < 0) {
    file = -1;
    st = wfail(&w, "the file (closing)");
    goto cleanup;
  }
  file = -1;
  lam__h5_kill_hook("before_rename");
  st = lam__atomic_commit(ctx, &a); /* releases a either way */
cleanup:
  if (levels >= 0) H5Gclose(levels);
  if (file >= 0) H5Fclose(file);
  if (fcpl >= 0) H5Pclose(fcpl);
  if (fapl >= 0) H5Pclose(fapl);
  if (st < 0) lam__atomic_abort(&a);
  lam__h5_loud(&q);
  return st;
}

/* ------------------------------------------------------------------------ */
/* Reading                                                                   */
/* ------------------------------------------------------------------------ */

typedef struct rd {
  lam_ctx *ctx;
  const char *path;
  uint64_t fsize;
  int saw_f32;   /* a float32 dataset was read (K or weights) */
} rd;

/* An error about object obj of the file, with HDF5's own message appended
 * when there is one; checksum failures say so. */
static int rfail_h5(rd *r, const char *obj, const char *what) {
  lam__h5err e;
  lam__h5_lasterr(&e);
  if (e.checksum)
    return LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: checksum mismatch in %s (the file is corrupt)",
                     r->path, obj);
  return LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: %s (%s)", r->path, obj, what, e.msg);
}

/* A stack file holds its own data only: an external link (to an object of
 * another file) or a user-defined one is refused before it is followed.
 * Soft links stay inside the file. name absent: 0 (the open says so). */
static int rd_own_link(rd *r, hid_t loc, const char *name, const char *obj) {
  H5L_info_t li;
  if (H5Lexists(loc, name, H5P_DEFAULT) <= 0 || H5Lget_info(loc, name, &li, H5P_DEFAULT) < 0 ||
      li.type == H5L_TYPE_HARD || li.type == H5L_TYPE_SOFT)
    return 0;
  return LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s is %s link, which a stack file never holds "
                   "(its data would come from another file)", r->path, obj,
                   li.type == H5L_TYPE_EXTERNAL ? "an external" : "a user-defined");
}

static const char *type_desc(hid_t t, char *buf, size_t cap) {
  H5T_class_t c = H5Tget_class(t);
  size_t sz = H5Tget_size(t);
  const char *name = c == H5T_INTEGER ? (H5Tget_sign(t) == H5T_SGN_NONE ? "uint" : "int")
                     : c == H5T_FLOAT ? "float"
                     : c == H5T_STRING ? "string"
                                       : "non-numeric type";
  snprintf(buf, cap, "%s%zu", name, 8 * sz);
  return buf;
}

/* Opens attribute name of obj and checks it holds one element. */
static int rd_attr_open(rd *r, hid_t obj, const char *objpath, const char *name, hid_t *a,
                        hid_t *t) {
  *a = *t = -1;
  htri_t ex = H5Aexists(obj, name);
  if (ex < 0) return rfail_h5(r, objpath, "cannot list attributes");
  if (ex == 0)
    return LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: missing attribute %s", r->path, objpath, name);
  hid_t sp = -1;
  if ((*a = H5Aopen(obj, name, H5P_DEFAULT)) < 0 || (*t = H5Aget_type(*a)) < 0 ||
      (sp = H5Aget_space(*a)) < 0) {
    if (sp >= 0) H5Sclose(sp);
    return rfail_h5(r, objpath, "cannot open an attribute");
  }
  hssize_t np = H5Sget_simple_extent_npoints(sp);
  H5Sclose(sp);
  if (np != 1)
    return LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: attribute %s holds %lld values, expected 1",
                     r->path, objpath, name, (long long)np);
  return LAM_OK;
}

static int rd_attr_str(rd *r, hid_t obj, const char *objpath, const char *name, char *buf,
                       size_t cap) {
  hid_t a, t, mt = -1;
  memset(buf, 0, cap);
  int st = rd_attr_open(r, obj, objpath, name, &a, &t);
  if (st) goto cleanup;
  if (H5Tget_class(t) != H5T_STRING) {
    char tb[32];
    st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: attribute %s is %s, expected a string",
                   r->path, objpath, name, type_desc(t, tb, sizeof tb));
    goto cleanup;
  }
  int vlen = H5Tis_variable_str(t) > 0;
  size_t sz = H5Tget_size(t);
  if ((mt = H5Tcopy(H5T_C_S1)) < 0 || H5Tset_cset(mt, H5Tget_cset(t)) < 0 ||
      H5Tset_size(mt, vlen ? H5T_VARIABLE : sz) < 0) {
    st = rfail_h5(r, objpath, "cannot read an attribute");
    goto cleanup;
  }
  if (vlen) { /* h5py writes str attributes as variable-length UTF-8 */
    char *v = NULL;
    if (H5Aread(a, mt, &v) < 0) {
      st = rfail_h5(r, objpath, "cannot read an attribute");
      goto cleanup;
    }
    size_t n = v ? strlen(v) : 0;
    if (n < cap) memcpy(buf, v ? v : "", n + 1);
    if (v) H5free_memory(v);
    if (n >= cap) st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: attribute %s is too long",
                                 r->path, objpath, name);
  } else if (sz >= cap) {
    st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: attribute %s is too long (%zu bytes)", r->path,
                   objpath, name, sz);
  } else if (H5Tset_strpad(mt, H5T_STR_NULLPAD) < 0 || H5Aread(a, mt, buf) < 0) {
    st = rfail_h5(r, objpath, "cannot read an attribute");
  } else {
    /* padding only after the first NUL: text past it would be dropped */
    for (size_t i = strnlen(buf, sz); i < sz; i++)
      if (buf[i]) {
        st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: attribute %s holds a NUL byte inside its "
                       "text", r->path, objpath, name);
        break;
      }
  }
cleanup:
  buf[cap - 1] = 0;
  if (mt >= 0) H5Tclose(mt);
  if (t >= 0) H5Tclose(t);
  if (a >= 0) H5Aclose(a);
  return st;
}

/* A numeric scalar attribute read as double (integer or float stored) or as
 * int64 (integer stored). */
static int rd_attr_num(rd *r, hid_t obj, const char *objpath, const char *name, int integer,
                       double *dv, int64_t *iv) {
  hid_t a, t;
  int st = rd_attr_open(r, obj, objpath, name, &a, &t);
  if (!st) {
    H5T_class_t c = H5Tget_class(t);
    if (c != H5T_INTEGER && (integer || c != H5T_FLOAT)) {
      char tb[32];
      st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: attribute %s is %s, expected %s", r->path,
                     objpath, name, type_desc(t, tb, sizeof tb),
                     integer ? "an integer" : "a number");
    } else if (H5Aread(a, integer ? H5T_NATIVE_INT64 : H5T_NATIVE_DOUBLE,
                       integer ? (void *)iv : (void *)dv) < 0) {
      st = rfail_h5(r, objpath, "cannot read an attribute");
    }
  }
  if (t >= 0) H5Tclose(t);
  if (a >= 0) H5Aclose(a);
  return st;
}

static int rd_attr_flag(rd *r, hid_t obj, const char *objpath, const char *name, int *out) {
  int64_t v = 0;
  int st = rd_attr_num(r, obj, objpath, name, 1, NULL, &v);
  if (!st && v != 0 && v != 1)
    st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: attribute %s is %lld, expected 0 or 1",
                   r->path, objpath, name, (long long)v);
  *out = (int)v;
  return st;
}

/* Decodes one stored chunk (n bytes at in; filters skipped per HDF5's mask)
 * into rows*rowb bytes at dst, widening float32 to float64 when widen.
 * Returns 0, 1 (checksum mismatch) or 2 (corrupt data). */
static int decode_chunk(const lam__pipe *p, unsigned mask, size_t esz, const uint8_t *in, size_t n,
                        size_t cb, uint8_t *wa, uint8_t *wb, void *dst, size_t bytes, int widen) {
  const uint8_t *cur = in;
  size_t len = n;
  if (p->fletcher >= 0 && !(mask & 1u << p->fletcher)) {
    if (len < 4) return 2;
    len -= 4;
    uint32_t f = (uint32_t)cur[len] | (uint32_t)cur[len + 1] << 8 | (uint32_t)cur[len + 2] << 16 |
                 (uint32_t)cur[len + 3] << 24;
    if (fletcher32(cur, len) != f) return 1;
  }
  if (p->deflate >= 0 && !(mask & 1u << p->deflate)) {
    uLongf dl = (uLongf)cb;
    if (uncompress(wa, &dl, cur, (uLong)len) != Z_OK || dl != cb) return 2;
    cur = wa;
    len = cb;
  }
  if (len != cb) return 2;
  if (p->shuffle >= 0 && !(mask & 1u << p->shuffle) && esz > 1 && cb / esz > 1) {
    uint8_t *o = cur == wa ? wb : wa;
    shuffle(o, cur, cb, esz, 1);
    cur = o;
  }
  if (widen) {
    double *d = dst;
    for (size_t i = 0; i < bytes / 4; i++) {
      float x;
      memcpy(&x, cur + 4 * i, 4);
      d[i] = x;
    }
  } else {
    memcpy(dst, cur, bytes);
  }
  return 0;
}

/* The pipeline of dataset d if we can decode it ourselves: chunked along
 * the first dimension only, at most shuffle, deflate and Fletcher32 in this
 * order, chunks of at most 64 MiB. *crow = rows per chunk. */
static int pipe_of(hid_t d, int rank, const hsize_t *dims, size_t rowb, size_t esz, lam__pipe *p,
                   hsize_t *crow) {
  int ok = 0;
  hid_t dcpl = H5Dget_create_plist(d);
  if (dcpl < 0) return 0;
  hsize_t cd[4];
  int nf;
  if (H5Pget_layout(dcpl) != H5D_CHUNKED || H5Pget_chunk(dcpl, rank, cd) != rank || cd[0] < 1 ||
      cd[0] > (64u << 20) / rowb || (nf = H5Pget_nfilters(dcpl)) < 0 || nf > 3)
    goto done;
  for (int k = 1; k < rank; k++)
    if (cd[k] != dims[k]) goto done;
  p->shuffle = p->deflate = p->fletcher = -1;
  int last = -1; /* stage order: shuffle 0, deflate 1, fletcher 2 */
  for (int i = 0; i < nf; i++) {
    unsigned flags, cdv[4] = {0}, cfg;
    size_t nel = 4;
    H5Z_filter_t id = H5Pget_filter2(dcpl, (unsigned)i, &flags, &nel, cdv, 0, NULL, &cfg);
    int stage = id == H5Z_FILTER_SHUFFLE ? 0 : id == H5Z_FILTER_DEFLATE ? 1
                : id == H5Z_FILTER_FLETCHER32 ? 2 : -1;
    if (stage <= last) goto done;
    last = stage;
    if (stage == 0) {
      if (nel >= 1 && cdv[0] != esz) goto done;
      p->shuffle = i;
    } else if (stage == 1) {
      p->deflate = i;
    } else {
      p->fletcher = i;
    }
  }
  *crow = cd[0];
  ok = 1;
done:
  H5Pclose(dcpl);
  return ok;
}

/* Reads all chunks of d into out (n0 rows of rowb file bytes; out holds
 * float64 when widen, else the file's bytes). */
static int get_chunks(rd *r, hid_t d, const char *obj, const lam__pipe *p, hsize_t n0,
                      size_t rowb, hsize_t crow, size_t esz, int widen, void *out) {
  int st = LAM_OK;
  size_t cb = (size_t)crow * rowb, cap = (p->deflate >= 0 ? compressBound((uLong)cb) : cb) + 8;
  size_t slot = cap + 2 * cb;
  hsize_t nch = (n0 + crow - 1) / crow;
  int T = r->ctx->threads > 0 ? r->ctx->threads : 1;
  int B = (hsize_t)(2 * T) < nch ? 2 * T : (int)nch;
  uint8_t *mem = lam__alloc(r->ctx, (size_t)B, slot, "chunk buffers");
  size_t *len = lam__alloc(r->ctx, (size_t)B, sizeof *len, "chunk sizes");
  unsigned *mask = lam__alloc(r->ctx, (size_t)B, sizeof *mask, "chunk masks");
  int *err = lam__alloc(r->ctx, (size_t)B, sizeof *err, "chunk status");
  if (!mem || !len || !mask || !err) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (hsize_t c0 = 0; c0 < nch && !st; c0 += (hsize_t)B) {
    int nb = (hsize_t)B < nch - c0 ? B : (int)(nch - c0);
    for (int b = 0; b < nb && !st; b++) {
      hsize_t off[4] = {(c0 + (hsize_t)b) * crow, 0, 0, 0}, sz = 0;
      uint32_t fm = 0;
      if (H5Dget_chunk_storage_size(d, off, &sz) < 0) {
        st = rfail_h5(r, obj, "cannot locate a chunk");
      } else if (sz == 0 || sz > cap) {
        st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: chunk %llu holds %llu bytes, impossible for "
                       "%zu bytes of data (corrupt file)", r->path, obj,
                       (unsigned long long)(c0 + (hsize_t)b), (unsigned long long)sz, cb);
      } else if (H5Dread_chunk(d, H5P_DEFAULT, off, &fm, mem + slot * (size_t)b) < 0) {
        st = rfail_h5(r, obj, "cannot read a chunk");
      }
      len[b] = (size_t)sz;
      mask[b] = fm;
    }
    if (st) break;
#pragma omp parallel for num_threads(T) if (T > 1 && nb > 1) schedule(dynamic, 1)
    for (int b = 0; b < nb; b++) {
      hsize_t r0 = (c0 + (hsize_t)b) * crow, rows = n0 - r0 < crow ? n0 - r0 : crow;
      uint8_t *s0 = mem + slot * (size_t)b;
      size_t at = (size_t)r0 * rowb;
      void *dst = widen ? (void *)((double *)out + at / 4) : (void *)((uint8_t *)out + at);
      err[b] = decode_chunk(p, mask[b], esz, s0, len[b], cb, s0 + cap, s0 + cap + cb, dst,
                            (size_t)rows * rowb, widen);
    }
    for (int b = 0; b < nb; b++)
      if (err[b]) {
        st = err[b] == 1
                 ? LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: checksum mismatch in %s (the file is "
                             "corrupt)", r->path, obj)
                 : LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: chunk %llu does not decompress to "
                             "its size (corrupt file)", r->path, obj,
                             (unsigned long long)(c0 + (hsize_t)b));
        break;
      }
  }
cleanup:
  free(mem);
  free(len);
  free(mask);
  free(err);
  return st;
}

typedef enum dkind { DK_F64, DK_REAL, DK_I32, DK_U8 } dkind; /* REAL: float64 or float32 */
#define DIM_ANY ((hsize_t)-1)

/* Reads dataset grp/name after checking its type (kind) and shape (want,
 * DIM_ANY matches any extent) into a new array *out (caller frees; memory
 * type double, int32 or uint8 by kind). *n0 (nullable) = first extent. */
static int rd_dset(rd *r, hid_t grp, const char *gpath, const char *name, dkind kind, int rank,
                   const hsize_t *want, void **out, hsize_t *n0) {
  char obj[LAM__OBJ_MAX], tb[32];
  snprintf(obj, sizeof obj, "%.256s/%.48s", gpath, name);
  *out = NULL;
  int st = LAM_OK;
  hid_t d = -1, t = -1, sp = -1;
  htri_t ex = H5Lexists(grp, name, H5P_DEFAULT);
  if (ex < 0) return rfail_h5(r, gpath, "cannot list the group");
  if (ex == 0) return LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: missing dataset %s", r->path, obj);
  if ((st = rd_own_link(r, grp, name, obj))) return st;
  if ((d = H5Dopen2(grp, name, H5P_DEFAULT)) < 0 || (t = H5Dget_type(d)) < 0 ||
      (sp = H5Dget_space(d)) < 0) {
    st = rfail_h5(r, obj, "cannot open the dataset");
    goto cleanup;
  }
  /* its values in this file: not in external raw files (which HDF5 would
   * open by the names the file gives, FIFOs and devices included) nor
   * mapped from other datasets */
  hid_t dcpl = H5Dget_create_plist(d);
  int next = dcpl >= 0 ? H5Pget_external_count(dcpl) : -1;
  H5D_layout_t lay = dcpl >= 0 ? H5Pget_layout(dcpl) : H5D_LAYOUT_ERROR;
  if (dcpl >= 0) H5Pclose(dcpl);
  if (next != 0 || (lay != H5D_CHUNKED && lay != H5D_CONTIGUOUS && lay != H5D_COMPACT)) {
    st = next > 0 ? LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s keeps its values in %d external "
                              "file%s, which a stack file never does", r->path, obj, next,
                              next > 1 ? "s" : "")
         : next < 0 ? rfail_h5(r, obj, "cannot read the dataset's storage")
                    : LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s is a virtual dataset (values mapped "
                                "from elsewhere), which a stack file never holds", r->path, obj);
    goto cleanup;
  }
  H5T_class_t c = H5Tget_class(t);
  size_t sz = H5Tget_size(t);
  int ok = kind == DK_F64   ? c == H5T_FLOAT && sz == 8
           : kind == DK_REAL ? c == H5T_FLOAT && (sz == 8 || sz == 4)
           : kind == DK_I32  ? c == H5T_INTEGER && sz == 4 && H5Tget_sign(t) == H5T_SGN_2
                             : c == H5T_INTEGER && sz == 1 && H5Tget_sign(t) == H5T_SGN_NONE;
  if (!ok) {
    st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s is stored as %s, expected %s", r->path, obj,
                   type_desc(t, tb, sizeof tb),
                   kind == DK_F64    ? "float64"
                   : kind == DK_REAL ? "float64 or float32"
                   : kind == DK_I32  ? "int32"
                                     : "uint8");
    goto cleanup;
  }
  hsize_t dims[4] = {0};
  int nd = H5Sget_simple_extent_type(sp) == H5S_SIMPLE ? H5Sget_simple_extent_ndims(sp) : -1;
  if (nd != rank || nd > 4 || H5Sget_simple_extent_dims(sp, dims, NULL) < 0) {
    st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s has %d dimensions, expected %d", r->path, obj, nd,
                   rank);
    goto cleanup;
  }
  size_t count = 1;
  for (int k = 0; k < rank; k++) {
    if (want[k] != DIM_ANY && dims[k] != want[k]) {
      char got[64], exp[64];
      int gl = 0, el = 0;
      for (int q = 0; q < rank; q++) {
        gl += snprintf(got + gl, sizeof got - (size_t)gl, q ? " x %llu" : "%llu",
                       (unsigned long long)dims[q]);
        if (want[q] == DIM_ANY)
          el += snprintf(exp + el, sizeof exp - (size_t)el, q ? " x any" : "any");
        else
          el += snprintf(exp + el, sizeof exp - (size_t)el, q ? " x %llu" : "%llu",
                         (unsigned long long)want[q]);
      }
      st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s has shape %s, expected %s", r->path, obj, got,
                     exp);
      goto cleanup;
    }
    if (dims[k] > (hsize_t)SIZE_MAX || lam__mul(count, (size_t)dims[k], &count)) {
      st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s has an absurd shape", r->path, obj);
      goto cleanup;
    }
  }
  /* Deflate shrinks at most ~1032:1, so a header announcing far more data
   * than the file could hold is corrupt: refuse before allocating for it. */
  hsize_t stored = H5Dget_storage_size(d);
  size_t bytes;
  if (lam__mul(count, sz, &bytes) || stored > r->fsize ||
      (double)bytes > 1100.0 * (double)stored + 65536.0) {
    st = LAM_ERROR(r->ctx, LAM_EFORMAT,
                   "%s: %s announces %zu values but the file holds %llu bytes for it (corrupt "
                   "or truncated file)",
                   r->path, obj, count, (unsigned long long)stored);
    goto cleanup;
  }
  hid_t mem = kind == DK_I32 ? H5T_NATIVE_INT32 : kind == DK_U8 ? H5T_NATIVE_UINT8
                                                                : H5T_NATIVE_DOUBLE;
  size_t msz = kind == DK_I32 ? 4 : kind == DK_U8 ? 1 : 8;
  void *buf = lam__alloc(r->ctx, count, msz, obj);
  if (!buf) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  if (count) {
    /* Our parallel decoder for our own pipeline when no conversion but
     * float32 -> float64 is needed; else HDF5 converts and filters. */
    size_t rowb = sz;
    for (int k = 1; k < rank; k++) rowb *= (size_t)dims[k];
    int widen = kind == DK_REAL && sz == 4 && H5Tequal(t, H5T_NATIVE_FLOAT) > 0;
    r->saw_f32 |= kind == DK_REAL && sz == 4;
    lam__pipe p;
    hsize_t crow = 0;
    if ((widen || H5Tequal(t, mem) > 0) && pipe_of(d, rank, dims, rowb, sz, &p, &crow)) {
      st = get_chunks(r, d, obj, &p, dims[0], rowb, crow, sz, widen, buf);
    } else if (H5Dread(d, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf) < 0) {
      st = rfail_h5(r, obj, "cannot read the data");
    }
    if (st) {
      free(buf);
      goto cleanup;
    }
  }
  *out = buf;
  if (n0) *n0 = dims[0];
cleanup:
  if (sp >= 0) H5Sclose(sp);
  if (t >= 0) H5Tclose(t);
  if (d >= 0) H5Dclose(d);
  return st;
}

static int check_finite(rd *r, const char *obj, const double *x, size_t n) {
  for (size_t i = 0; i < n; i++)
    if (!isfinite(x[i]))
      return LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s holds a non-finite value at element %zu",
                       r->path, obj, i);
  return LAM_OK;
}

/* Every value in [0, hi) and, when increasing, strictly increasing. */
static int check_ids(rd *r, const char *obj, const int32_t *x, size_t n, int64_t hi,
                     const char *what, int increasing) {
  for (size_t i = 0; i < n; i++) {
    if (x[i] < 0 || x[i] >= hi)
      return LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: element %zu is %d, not a %s in [0, %lld)",
                       r->path, obj, i, x[i], what, (long long)hi);
    if (increasing && i && x[i] <= x[i - 1])
      return LAM_ERROR(r->ctx, LAM_EFORMAT,
                       "%s: %s is not strictly increasing (element %zu is %d after %d)", r->path,
                       obj, i, x[i], x[i - 1]);
  }
  return LAM_OK;
}

/* Level groups in /levels: "<index>" or "<index>_<name>", index as >= 3
 * digits. Collects the link names so they can be opened by index. */
typedef struct links {
  char **name; /* count entries, malloc'ed strings */
  int count, seen;
  int bad;  /* 1: a name that is no level; 2: a repeated or out-of-range index;
               3: out of memory */
  char badname[LAM__LINK_MAX];
} links;

static herr_t links_cb(hid_t g, const char *name, const H5L_info_t *info, void *data) {
  links *L = data;
  L->seen++;
  const char *p = name;
  int64_t k = 0;
  int digits = 0;
  while (*p >= '0' && *p <= '9' && digits < 10) k = 10 * k + (*p++ - '0'), digits++;
  if (info->type != H5L_TYPE_HARD && info->type != H5L_TYPE_SOFT) {
    L->bad = 4;
  } else if (digits < 3 || (*p && *p != '_') || strlen(name) >= LAM__LINK_MAX) {
    L->bad = 1;
  } else if (k >= L->count || L->name[k]) {
    L->bad = 2;
  } else {
    size_t n = strlen(name) + 1;
    if (!(L->name[k] = malloc(n))) {
      L->bad = 3;
      return 1;
    }
    memcpy(L->name[k], name, n);
    return 0;
  }
  snprintf(L->badname, sizeof L->badname, "%.200s", name);
  return 1; /* stop */
}

static int rd_level(rd *r, hid_t levels, const char *link, int j, lam_stack *s,
                    const int32_t *npins_ptr) {
  char obj[LAM__OBJ_MAX];
  snprintf(obj, sizeof obj, "/levels/%.240s", link);
  int32_t nf = s->base->nf, npins = *npins_ptr;
  lam__level *l = &s->lev[j];
  int st = LAM_OK;
  hid_t g = H5Gopen2(levels, link, H5P_DEFAULT);
  if (g < 0) return rfail_h5(r, obj, "cannot open the level group");
  int64_t index = -1, stored = -1;
  LAM_TRY(st = rd_attr_str(r, g, obj, "name", l->name, sizeof l->name));
  char why[64]; /* the writer's rule: a name prints as one line of a listing */
  if (lam__level_name_check(l->name, why, sizeof why)) {
    st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: attribute name %s", r->path, obj, why);
    goto cleanup;
  }
  LAM_TRY(st = rd_attr_num(r, g, obj, "index", 1, NULL, &index));
  LAM_TRY(st = rd_attr_num(r, g, obj, "weight", 0, &l->weight, NULL));
  LAM_TRY(st = rd_attr_flag(r, g, obj, "inverted", &l->inverted));
  LAM_TRY(st = rd_attr_flag(r, g, obj, "enabled", &l->enabled));
  LAM_TRY(st = rd_attr_flag(r, g, obj, "sparse", &l->sparse));
  LAM_TRY(st = rd_attr_num(r, g, obj, "stored", 1, NULL, &stored));
  if (index != j) {
    st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: attribute index is %lld, the group name says %d",
                   r->path, obj, (long long)index, j);
    goto cleanup;
  }
  if (!(fabs(l->weight) <= LAM_WEIGHT_MAX)) {
    st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: weight %.15g is outside [-%g, %g]", r->path, obj,
                   l->weight, LAM_WEIGHT_MAX, LAM_WEIGHT_MAX);
    goto cleanup;
  }
  if (stored < 0 || stored > nf || (!l->sparse && stored != nf)) {
    st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: stored = %lld is impossible for a %s level on "
                   "%d triangles", r->path, obj, (long long)stored, l->sparse ? "sparse" : "dense",
                   nf);
    goto cleanup;
  }
  l->nstored = stored;
  char sub[LAM__OBJ_MAX];
  hsize_t wk[3] = {(hsize_t)stored, 3, 3}, wf[1] = {(hsize_t)nf}, wp[2] = {(hsize_t)npins, 3};
  LAM_TRY(st = rd_dset(r, g, obj, "K", DK_REAL, 3, wk, (void **)&l->K, NULL));
  snprintf(sub, sizeof sub, "%.256s/K", obj);
  LAM_TRY(st = check_finite(r, sub, l->K, 9 * (size_t)stored));
  htri_t has_tri = H5Lexists(g, "triangles", H5P_DEFAULT);
  if (has_tri < 0) {
    st = rfail_h5(r, obj, "cannot list the group");
    goto cleanup;
  }
  if (l->sparse) {
    LAM_TRY(st = rd_dset(r, g, obj, "triangles", DK_I32, 1, wk, (void **)&l->idx, NULL));
    snprintf(sub, sizeof sub, "%.256s/triangles", obj);
    LAM_TRY(st = check_ids(r, sub, l->idx, (size_t)stored, nf, "triangle id", 1));
  } else if (has_tri) {
    st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s is dense (sparse = 0) but has a triangles list",
                   r->path, obj);
    goto cleanup;
  }
  /* Optional per-triangle arrays. */
  static const char *opt[3] = {"weights", "mask", "rank"};
  for (int k = 0; k < 3; k++) {
    htri_t ex = H5Lexists(g, opt[k], H5P_DEFAULT);
    if (ex < 0) {
      st = rfail_h5(r, obj, "cannot list the group");
      goto cleanup;
    }
    if (!ex) continue;
    snprintf(sub, sizeof sub, "%.256s/%.16s", obj, opt[k]);
    if (k == 0) {
      LAM_TRY(st = rd_dset(r, g, obj, opt[k], DK_REAL, 1, wf, (void **)&l->weights, NULL));
      LAM_TRY(st = check_finite(r, sub, l->weights, (size_t)nf));
      for (int32_t f = 0; f < nf; f++)
        if (!(fabs(l->weights[f]) <= LAM_WEIGHT_MAX)) {
          st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: weight %.15g of triangle %d is outside "
                         "[-%g, %g]", r->path, sub, l->weights[f], (int)f, LAM_WEIGHT_MAX,
                         LAM_WEIGHT_MAX);
          goto cleanup;
        }
    } else if (k == 1) {
      LAM_TRY(st = rd_dset(r, g, obj, opt[k], DK_U8, 1, wf, (void **)&l->mask, NULL));
      for (int32_t f = 0; f < nf; f++)
        if (l->mask[f] > 1) {
          st = LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: %s: element %d is %u, expected 0 or 1",
                         r->path, sub, f, l->mask[f]);
          goto cleanup;
        }
    } else {
      LAM_TRY(st = rd_dset(r, g, obj, opt[k], DK_I32, 1, wf, (void **)&l->rank, NULL));
    }
  }
  LAM_TRY(st = rd_dset(r, g, obj, "pin_offsets", DK_F64, 2, wp, (void **)&l->pin_offset, NULL));
  snprintf(sub, sizeof sub, "%.256s/pin_offsets", obj);
  LAM_TRY(st = check_finite(r, sub, l->pin_offset, 3 * (size_t)npins));
cleanup:
  H5Gclose(g);
  return st;
}

/* Root attributes: is this our file, and a version we read? */
static int rd_root(rd *r, hid_t file) {
  char fmt[64];
  htri_t ex = H5Aexists(file, "lamina_format");
  if (ex < 0) return rfail_h5(r, "/", "cannot read the root attributes");
  if (ex == 0)
    return LAM_ERROR(r->ctx, LAM_EFORMAT,
                     "%s: not a lamina stack file (an HDF5 file without the root attribute "
                     "lamina_format)", r->path);
  int st = rd_attr_str(r, file, "/", "lamina_format", fmt, sizeof fmt);
  if (st) return st;
  if (strcmp(fmt, LAM__FORMAT_NAME) != 0)
    return LAM_ERROR(r->ctx, LAM_EFORMAT,
                     "%s: not a lamina stack file (lamina_format is \"%s\", expected \"%s\")",
                     r->path, fmt, LAM__FORMAT_NAME);
  int64_t v = 0;
  if ((st = rd_attr_num(r, file, "/", "lamina_format_version", 1, NULL, &v))) return st;
  if (v > LAM__FORMAT_VERSION)
    return LAM_ERROR(r->ctx, LAM_EUNSUPPORTED,
                     "%s: lamina stack format version %lld is newer than this lamina (%d.%d.%d) "
                     "reads (up to %d); use a newer lamina",
                     r->path, (long long)v, LAM_VERSION_MAJOR, LAM_VERSION_MINOR,
                     LAM_VERSION_PATCH, LAM__FORMAT_VERSION);
  if (v < 1)
    return LAM_ERROR(r->ctx, LAM_EFORMAT, "%s: invalid lamina_format_version %lld", r->path,
                     (long long)v);
  return LAM_OK;
}

/* Opens a stack file for reading (with HDF5's messages quieted by the
 * caller): a regular HDF5 file with lamina's root attributes. r->fsize is
 * set; *fapl and *file are to be closed by the caller, also on failure. */
static int rd_open(rd *r, hid_t *fapl, hid_t *file) {
  lam_ctx *ctx = r->ctx;
  const char *path = r->path;
  struct stat sb;
  /* O_NONBLOCK: a FIFO is refused below instead of waiting for a writer */
  int fd = open(path, O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0)
    return LAM_ERROR_BACKEND(ctx, LAM_EIO, errno, "%s: cannot open: %s", path, strerror(errno));
  if (fstat(fd, &sb) != 0 || !S_ISREG(sb.st_mode)) {
    int err = errno;
    close(fd);
    return LAM_ERROR_BACKEND(ctx, LAM_EIO, err, "%s: not a regular file", path);
  }
  r->fsize = (uint64_t)sb.st_size;
  /* HDF5's signature, at 0 or after a user block of 512 * 2^k bytes. Checked
   * here rather than by H5Fis_hdf5, which opens the file with locking and
   * can fail for that reason alone on NFS. */
  static const unsigned char sig[8] = {0x89, 'H', 'D', 'F', '\r', '\n', 0x1a, '\n'};
  int is5 = 0;
  for (uint64_t at = 0; at + 8 <= r->fsize && !is5; at = at ? 2 * at : 512) {
    unsigned char b[8];
    is5 = pread(fd, b, 8, (off_t)at) == 8 && memcmp(b, sig, 8) == 0;
  }
  close(fd);
  if (!is5)
    return LAM_ERROR(ctx, LAM_EFORMAT, "%s: not an HDF5 file, hence not a lamina stack file", path);
  if ((*fapl = lam__h5_fapl(0)) < 0 || (*file = H5Fopen(path, H5F_ACC_RDONLY, *fapl)) < 0) {
    lam__h5err e;
    lam__h5_lasterr(&e);
    return e.checksum ? LAM_ERROR(ctx, LAM_EFORMAT, "%s: checksum mismatch in the file's "
                                  "superblock (the file is corrupt)", path)
                      : LAM_ERROR(ctx, LAM_EFORMAT, "%s: damaged or truncated HDF5 file: %s",
                                  path, e.msg);
  }
  return rd_root(r, *file);
}

int lam_stack_peek(lam_ctx *ctx, const char *path, int32_t *nlevels, int64_t *nfaces) {
  rd r = {ctx, path, 0, 0};
  lam__h5quiet q;
  lam__h5_quiet(&q);
  hid_t fapl = -1, file = -1, d = -1, sp = -1, levels = -1;
  int64_t count = 0;
  hsize_t dims[2] = {0, 0};
  int st = rd_open(&r, &fapl, &file);
  if (st || (st = rd_own_link(&r, file, "domain", "/domain")) ||
      (st = rd_own_link(&r, file, "levels", "/levels")))
    goto cleanup;
  if ((d = H5Dopen2(file, "domain/faces", H5P_DEFAULT)) < 0 || (sp = H5Dget_space(d)) < 0 ||
      H5Sget_simple_extent_ndims(sp) != 2 || H5Sget_simple_extent_dims(sp, dims, NULL) < 0 ||
      dims[1] != 3) {
    st = rfail_h5(&r, "/domain/faces", "missing, or not #F by 3");
    goto cleanup;
  }
  if ((levels = H5Gopen2(file, "levels", H5P_DEFAULT)) < 0) {
    st = rfail_h5(&r, "/levels", "cannot open the group");
    goto cleanup;
  }
  if ((st = rd_attr_num(&r, levels, "/levels", "count", 1, NULL, &count))) goto cleanup;
  if (count < 0 || count > LAM__LEVELS_MAX) {
    st = LAM_ERROR(ctx, LAM_EFORMAT, "%s: /levels: count = %lld out of range", path,
                   (long long)count);
    goto cleanup;
  }
  *nlevels = (int32_t)count;
  *nfaces = (int64_t)dims[0];
cleanup:
  if (levels >= 0) H5Gclose(levels);
  if (sp >= 0) H5Sclose(sp);
  if (d >= 0) H5Dclose(d);
  if (file >= 0) H5Fclose(file);
  if (fapl >= 0) H5Pclose(fapl);
  lam__h5_loud(&q);
  return st;
}

int lam_stack_read(lam_ctx *ctx, lam_stack **out, const char *path) {
  *out = NULL;
  int st = LAM_OK;
  rd r = {ctx, path, 0, 0};
  lam__h5quiet q;
  lam__h5_quiet(&q);
  hid_t fapl = -1, file = -1, dom = -1, levels = -1;
  lam_stack *s = NULL;
  int32_t *pins = NULL, *pin_tri = NULL;
  links L = {0};
  int32_t npins = 0;

  LAM_TRY(st = rd_open(&r, &fapl, &file));

  /* The base mesh and its gauge. */
  s = lam__calloc(ctx, 1, sizeof *s, "stack");
  if (!s) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  lam_domain_opts_default(&s->dopts);
  LAM_TRY(st = rd_own_link(&r, file, "domain", "/domain"));
  LAM_TRY(st = rd_own_link(&r, file, "levels", "/levels"));
  if ((dom = H5Gopen2(file, "domain", H5P_DEFAULT)) < 0) {
    st = rfail_h5(&r, "/domain", "cannot open the group");
    goto cleanup;
  }
  LAM_TRY(st = rd_attr_num(&r, dom, "/domain", "degenerate_eps", 0, &s->dopts.degenerate_eps,
                           NULL));
  LAM_TRY(st = rd_attr_num(&r, dom, "/domain", "cot_max", 0, &s->dopts.cot_max, NULL));
  if (!(s->dopts.degenerate_eps >= 0 && isfinite(s->dopts.degenerate_eps)) ||
      !(s->dopts.cot_max > 0 && isfinite(s->dopts.cot_max))) {
    st = LAM_ERROR(ctx, LAM_EFORMAT, "%s: /domain: degenerate_eps = %g, cot_max = %g out of range",
                   path, s->dopts.degenerate_eps, s->dopts.cot_max);
    goto cleanup;
  }
  s->base = lam__calloc(ctx, 1, sizeof *s->base, "mesh");
  if (!s->base) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  hsize_t any3[2] = {DIM_ANY, 3}, nv = 0, nf = 0, np = 0;
  LAM_TRY(st = rd_dset(&r, dom, "/domain", "vertices", DK_F64, 2, any3, (void **)&s->base->V,
                       &nv));
  LAM_TRY(st = rd_dset(&r, dom, "/domain", "faces", DK_I32, 2, any3, (void **)&s->base->F, &nf));
  if (nv > INT32_MAX || nf > INT32_MAX) {
    st = LAM_ERROR(ctx, LAM_EFORMAT, "%s: /domain: %llu vertices, %llu faces exceed int32", path,
                   (unsigned long long)nv, (unsigned long long)nf);
    goto cleanup;
  }
  s->base->nv = (int32_t)nv;
  s->base->nf = (int32_t)nf;
  if (nf == 0) {
    st = LAM_ERROR(ctx, LAM_EFORMAT, "%s: /domain/faces is empty", path);
    goto cleanup;
  }
  LAM_TRY(st = check_finite(&r, "/domain/vertices", s->base->V, 3 * (size_t)nv));
  LAM_TRY(st = check_ids(&r, "/domain/faces", s->base->F, 3 * (size_t)nf, (int64_t)nv,
                         "vertex id", 0));
  hsize_t anyn[1] = {DIM_ANY};
  LAM_TRY(st = rd_dset(&r, dom, "/domain", "pins", DK_I32, 1, anyn, (void **)&pins, &np));
  LAM_TRY(st = check_ids(&r, "/domain/pins", pins, (size_t)np, (int64_t)nv, "vertex id", 1));
  npins = (int32_t)np; /* np <= nv by the check */
  hsize_t wp[1] = {np};
  LAM_TRY(st = rd_dset(&r, dom, "/domain", "pin_triangles", DK_I32, 1, wp, (void **)&pin_tri,
                       NULL));
  LAM_TRY(st = check_ids(&r, "/domain/pin_triangles", pin_tri, (size_t)np, (int64_t)nf,
                         "triangle id", 0));

  /* The levels, by the index their group names start with. */
  if ((levels = H5Gopen2(file, "levels", H5P_DEFAULT)) < 0) {
    st = rfail_h5(&r, "/levels", "cannot open the group");
    goto cleanup;
  }
  int64_t count = 0;
  LAM_TRY(st = rd_attr_num(&r, levels, "/levels", "count", 1, NULL, &count));
  H5G_info_t gi;
  if (H5Gget_info(levels, &gi) < 0) {
    st = rfail_h5(&r, "/levels", "cannot list the group");
    goto cleanup;
  }
  if (count < 0 || count > LAM__LEVELS_MAX || (hsize_t)count != gi.nlinks) {
    st = LAM_ERROR(ctx, LAM_EFORMAT, "%s: /levels: count = %lld but the group holds %llu levels",
                   path, (long long)count, (unsigned long long)gi.nlinks);
    goto cleanup;
  }
  L.count = (int)count;
  L.name = lam__calloc(ctx, (size_t)count ? (size_t)count : 1, sizeof *L.name, "level names");
  if (!L.name) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  hsize_t it = 0;
  herr_t ir = H5Literate(levels, H5_INDEX_NAME, H5_ITER_INC, &it, links_cb, &L);
  if (L.bad == 3) {
    st = LAM_ERROR(ctx, LAM_ENOMEM, "%s: out of memory listing /levels", path);
    goto cleanup;
  }
  if (L.bad) {
    st = LAM_ERROR(ctx, LAM_EFORMAT, "%s: /levels/%s: %s", path, L.badname,
                   L.bad == 1   ? "not a level name (index of >= 3 digits, then _name or nothing)"
                   : L.bad == 4 ? "an external or user-defined link, which a stack file never "
                                  "holds (its data would come from another file)"
                                : "level index repeated or not below /levels count");
    goto cleanup;
  }
  if (ir < 0 || L.seen != L.count) {
    st = rfail_h5(&r, "/levels", "cannot list the group");
    goto cleanup;
  }
  for (int j = 0; j < L.count; j++) {
    int idx = lam__stack_grow(ctx, s);
    if (idx < 0) {
      st = idx;
      goto cleanup;
    }
    LAM_TRY(st = rd_level(&r, levels, L.name[j], idx, s, &npins));
  }
  H5Gclose(levels);
  levels = -1;
  H5Gclose(dom);
  dom = -1;
  if (H5Fclose(file) < 0) {
    file = -1;
    st = rfail_h5(&r, "the file", "cannot close");
    goto cleanup;
  }
  file = -1;

  /* The domain from the stored base; its gauge must be the stored one,
   * because every pin offset in the file refers to it. */
  if ((st = lam__stack_init_domain(ctx, s)) < 0) {
    char m[sizeof ctx->err_msg];
    snprintf(m, sizeof m, "%s", lam_errmsg(ctx));
    st = LAM_ERROR(ctx, st, "%s: /domain: %s", path, m);
    goto cleanup;
  }
  int wst = st; /* a warning (degenerate triangles) is passed on */
  if (s->npins != npins || memcmp(s->pins, pins, sizeof *pins * (size_t)npins) != 0 ||
      memcmp(s->pin_tri, pin_tri, sizeof *pin_tri * (size_t)npins) != 0) {
    st = LAM_ERROR(ctx, LAM_EFORMAT,
                   "%s: /domain/pins or /domain/pin_triangles (%d pins) differ from the gauge "
                   "recomputed from /domain (%d pins): the file was altered",
                   path, npins, s->npins);
    goto cleanup;
  }
  s->read_f32 = r.saw_f32;
  *out = s;
  s = NULL;
  st = wst;
cleanup:
  if (levels >= 0) H5Gclose(levels);
  if (dom >= 0) H5Gclose(dom);
  if (file >= 0) H5Fclose(file);
  if (fapl >= 0) H5Pclose(fapl);
  lam__h5_loud(&q);
  for (int j = 0; L.name && j < L.count; j++) free(L.name[j]);
  free(L.name);
  free(pins);
  free(pin_tri);
  lam_stack_free(s); /* NULL-safe, and frees a partly read stack */
  return st;
}
