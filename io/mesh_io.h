/*
 * mesh_io.h — library-internal interface between the mesh file dispatcher
 * (mesh_io.c) and the per-format readers and writers (off.c, obj.c, ply.c,
 * stl.c).
 *
 * Readers parse a whole file held in memory: buf[0..size) is NOT
 * NUL-terminated and is never read outside those bounds. name is what
 * messages call the file. They return LAM_OK with *out set, or an error
 * code with *out NULL and the message "name:line: ..." (text) or
 * "name: <element> N ..." (binary). info is never NULL and arrives zeroed
 * except for format and bytes.
 */
#ifndef LAM_IO_MESH_IO_H
#define LAM_IO_MESH_IO_H

#include "engine/internal.h"

#include <stdio.h>

/* Reads a mesh from memory (the file-less core of lam_mesh_read, also the
 * entry point of the fuzz tests). fmt LAM_FMT_AUTO: from name's extension. */
int lam__mesh_read_mem(lam_ctx *ctx, lam_mesh **out, const char *name, const void *buf,
                       size_t size, lam_mesh_format fmt, lam_read_info *info);

/* The format named by path's extension (case-insensitive), or
 * LAM_FMT_AUTO if none matches. */
lam_mesh_format lam__mesh_format_of(const char *path);

int lam__read_off(lam_ctx *ctx, lam_mesh **out, const char *name, const char *buf,
                  size_t size, lam_read_info *info);
int lam__read_obj(lam_ctx *ctx, lam_mesh **out, const char *name, const char *buf,
                  size_t size, lam_read_info *info);
int lam__read_ply(lam_ctx *ctx, lam_mesh **out, const char *name, const char *buf,
                  size_t size, lam_read_info *info);
int lam__read_stl(lam_ctx *ctx, lam_mesh **out, const char *name, const char *buf,
                  size_t size, lam_read_info *info);

/* Writers emit m (already validated) to fp; the caller handles atomicity
 * and checks the stream for errors. They return LAM_OK or LAM_ENOMEM. */
int lam__write_off(lam_ctx *ctx, const lam_mesh *m, FILE *fp);
int lam__write_obj(lam_ctx *ctx, const lam_mesh *m, FILE *fp);
int lam__write_ply(lam_ctx *ctx, const lam_mesh *m, FILE *fp);
int lam__write_stl(lam_ctx *ctx, const lam_mesh *m, FILE *fp);

/* ---- shared reader helpers -------------------------------------------- */

/* Triangles being collected: F holds 3*n int32, room for cap triangles.
 * poly: (first triangle, corners) of each polygon the reader fanned, for
 * lam__mesh_wrap to triangulate properly where the fan folds. */
typedef struct lam__tris {
  int32_t *F;
  size_t n, cap;
  int64_t *poly;
  size_t npoly, polycap;
} lam__tris;

/* Records that triangles [first, first + k - 2) are the fan of a polygon of
 * k > 3 corners (LAM_OK or LAM_ENOMEM). */
int lam__tris_poly(lam_ctx *ctx, lam__tris *t, size_t first, int64_t k);
/* Frees what a reader collected (for its error paths). */
void lam__tris_free(lam__tris *t);

/* Makes room for `more` triangles beyond n (amortized doubling). Returns
 * LAM_OK or LAM_ENOMEM / LAM_ECOUNT (beyond INT32_MAX triangles, message
 * names the file). */
int lam__tris_grow(lam_ctx *ctx, lam__tris *t, size_t more, const char *name);

static inline void lam__tris_put(lam__tris *t, int32_t a, int32_t b, int32_t c) {
  int32_t *f = t->F + 3 * t->n++;
  f[0] = a;
  f[1] = b;
  f[2] = c;
}

/* Wraps V (#nv by 3) and the collected triangles into *out, taking
 * ownership of both arrays (freed on error too). Checks the counts:
 * LAM_EEMPTY without faces, LAM_ECOUNT beyond INT32_MAX. Polygons whose
 * fan folds are counted in info->polygons_folded. */
int lam__mesh_wrap(lam_ctx *ctx, lam_mesh **out, const char *name, double *V, int64_t nv,
                   lam__tris *t, lam_read_info *info);

/* Header counts whose smallest possible encoding needs more than twice the
 * bytes that follow, plus 1 MiB, are absurd: LAM_ECOUNT before anything is
 * allocated. Below that a short file is taken for a cut one (a download
 * or a disk-full write that stopped), and the parser reports
 * LAM_ETRUNCATED where its data stops; what is allocated then stays within
 * a small multiple of the file size. Arguments saturate (lam__sat_*). */
static inline int lam__counts_absurd(uint64_t need_min, uint64_t avail) {
  return need_min / 2 > avail + (UINT64_C(1) << 19);
}
static inline uint64_t lam__sat_mul(uint64_t a, uint64_t b) {
  return a && b > UINT64_MAX / a ? UINT64_MAX : a * b;
}
static inline uint64_t lam__sat_add(uint64_t a, uint64_t b) {
  return a + b < a ? UINT64_MAX : a + b;
}

/* The text body shared by OFF and OBJ: one line "VTAG x y z" per vertex
 * (round-trip precision), then one line "FTAG i j k" per face with indices
 * offset by base (0 for OFF, 1 for OBJ). */
void lam__write_text_body(FILE *fp, const lam_mesh *m, const char *vtag, char ftag, int base);

#endif
