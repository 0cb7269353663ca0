/*
 * atomic.h — atomic file replacement, library-internal (mesh writers, the
 * HDF5 stack writer).
 *
 * The data goes to a temporary file in the target's folder (same file
 * system, so rename is atomic), which is flushed, fsynced and renamed over
 * the target; then the folder is fsynced so the rename itself survives a
 * crash. On any failure the temporary file is unlinked: readers see either
 * the previous file or the complete new one, never a partial write.
 * A target that is a symbolic link to a file is written through (that file
 * is replaced, the link kept); a replaced file keeps its permission bits.
 * A file with several hard links is replaced under this name only (the
 * other names keep the previous content), as with any atomic replacement.
 *
 *   lam__atomic a;
 *   if ((st = lam__atomic_open(ctx, &a, path, 1))) return st;
 *   fwrite(..., a.fp);                   // or: H5Fcreate(a.tmp, ...) with stdio 0
 *   st = lam__atomic_commit(ctx, &a);    // or lam__atomic_abort(&a) on error
 */
#ifndef LAM_IO_ATOMIC_H
#define LAM_IO_ATOMIC_H

#include "engine/internal.h"

#include <stdio.h>

/* Longest output file name: the temporary name beside it adds 25 bytes
 * (".NAME.tmp-PID-XXXXXXXX") within the usual 255-byte name limit. */
#define LAM__ATOMIC_NAME_MAX (255 - 25)

typedef struct lam__atomic {
  char *path;  /* the target */
  char *tmp;   /* the temporary file, in the target's folder */
  FILE *fp;    /* open for writing when opened with stdio = 1, else NULL */
} lam__atomic;

/* Creates the temporary file (mode 0666 less the umask, like fopen). With
 * stdio = 1 it is opened as a->fp with a large buffer; with stdio = 0 it is
 * created empty and closed, for libraries that open files by name (HDF5).
 * Returns LAM_OK, LAM_EIO (the message names the folder and strerror),
 * LAM_ENOMEM. On error nothing is left behind and *a needs no abort. */
int lam__atomic_open(lam_ctx *ctx, lam__atomic *a, const char *path, int stdio);

/* Flushes and fsyncs the temporary file (reopening it by name when stdio
 * was 0, after the library closed it), renames it over the target and
 * fsyncs the folder. Returns LAM_OK or LAM_EIO (then the temporary file is
 * removed and the target untouched). *a is released either way. */
int lam__atomic_commit(lam_ctx *ctx, lam__atomic *a);

/* Closes and removes the temporary file; the target is untouched. Safe on a
 * zeroed or already released *a. */
void lam__atomic_abort(lam__atomic *a);

/* Deferred commits, for a batch runner that overlaps making outputs durable
 * with its next computation. While batch b is set on ctx
 * (lam__atomic_defer), lam__atomic_commit flushes and closes the temporary
 * file but neither syncs nor renames it: it queues it in b, and the target
 * stays untouched. lam__atomic_batch_commit then syncs every queued file,
 * renames them in order and syncs their folders (once for consecutive
 * files in one folder, as a task's outputs are); it uses no
 * ctx, so another thread may run it while ctx writes the next batch.
 * lam__atomic_batch_free removes the temporary files not committed. */
typedef struct lam__atomic_batch lam__atomic_batch;
lam__atomic_batch *lam__atomic_batch_new(void); /* NULL when out of memory */
void lam__atomic_defer(lam_ctx *ctx, lam__atomic_batch *b); /* NULL: commit at once */
/* Returns 0, or -1 with "PATH: what failed: why" in err (the files renamed
 * before the failure stay renamed). */
int lam__atomic_batch_commit(lam__atomic_batch *b, char *err, size_t errlen);
void lam__atomic_batch_free(lam__atomic_batch *b);

/* The writer's pid when name (a file name, no folder) is one of the
 * temporary files lam__atomic_open makes (.NAME.tmp-PID-XXXXXXXX), else 0:
 * what a runner may sweep once that process is gone. */
long lam__atomic_temp_pid(const char *name);

#endif
