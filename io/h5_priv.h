/*
 * h5_priv.h — small HDF5 helpers shared by io/stack_h5.c (which defines
 * them) and io/vtkhdf.c. Library-internal.
 *
 * HDF5 and threads: Debian's libhdf5 1.10.8 is built thread-safe, i.e. with
 * one global lock: calls from several threads are serialized, never run in
 * parallel, and the error stack and the auto-print setting are per thread.
 * A non-thread-safe build must only be used from one thread at a time per
 * process. Either way: one stack-file I/O at a time per process is what
 * performs; parallelism across files belongs to processes (batch workers).
 */
#ifndef LAM_IO_H5_PRIV_H
#define LAM_IO_H5_PRIV_H

#include "engine/internal.h"

#include <hdf5.h>

/* The innermost message of the calling thread's HDF5 error stack (where the
 * error was detected), and whether any entry reports a checksum failure
 * (Fletcher32 on data, Jenkins lookup3 on metadata). Clears the stack. */
typedef struct lam__h5err {
  char msg[256];
  int checksum;
} lam__h5err;
void lam__h5_lasterr(lam__h5err *e);

/* Saves the automatic error printing of this thread and turns it off (we
 * translate HDF5's errors into ours; HDF5 must print nothing); restores. */
typedef struct lam__h5quiet {
  H5E_auto2_t fn;
  void *data;
} lam__h5quiet;
void lam__h5_quiet(lam__h5quiet *q);
void lam__h5_loud(const lam__h5quiet *q);

/* A file access property list: POSIX I/O, file locking off (we never share
 * a file being written: it is private until renamed, and locking fails on
 * NFS/Lustre); modern = 1 also sets the object format to HDF5 1.10 (every
 * metadata block checksummed). Returns a plist or a negative id. */
hid_t lam__h5_fapl(int modern);

/* Attributes on an object: a fixed-length ASCII string (exact length, null
 * padded, as h5py's numpy.bytes_ writes them), a scalar, a 1-D vector.
 * Return 0 or -1 (HDF5 error stack set). */
int lam__h5_attr_str(hid_t obj, const char *name, const char *value);
int lam__h5_attr_scalar(hid_t obj, const char *name, hid_t ftype, hid_t mtype, const void *v);
int lam__h5_attr_vec(hid_t obj, const char *name, hid_t ftype, hid_t mtype, hsize_t n,
                     const void *v);

/* Test hook: when the environment variable LAMINA_TEST_KILL_WRITE equals
 * `where`, the process kills itself (SIGKILL) at that point of a write, to
 * test that a killed writer leaves the previous file intact; `where:TERM`
 * sends itself SIGTERM instead (the CLI then removes its temporary file). */
void lam__h5_kill_hook(const char *where);

#endif
