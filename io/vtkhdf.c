/*
 * vtkhdf.c — a surface as a VTKHDF 1.0 UnstructuredGrid file, which ParaView
 * opens directly (io/FORMAT.md says why 1.0 UnstructuredGrid and not the 2.0
 * PolyData layout).
 *
 * /VTKHDF (attributes Version = [1, 0], Type = "UnstructuredGrid") holds one
 * partition: NumberOfPoints, NumberOfCells, NumberOfConnectivityIds (1 value
 * each), Points (#V x 3 float64), Connectivity (3 #F int64), Offsets
 * (#F + 1 int64), Types (#F uint8, VTK_TRIANGLE = 5). VTK reads the counts,
 * Connectivity and Offsets as vtkIdType, so they are 64-bit. Datasets are
 * contiguous and unfiltered: the file is an export for viewers, read once,
 * and the oldest object format keeps it readable by any HDF5 ParaView
 * bundles. Written atomically like every lamina output.
 */
#include "io/atomic.h"
#include "io/h5_priv.h"

#include <stdio.h>

#define LAM__VTK_TRIANGLE 5

static int vfail(lam_ctx *ctx, const char *path, const char *obj) {
  lam__h5err e;
  lam__h5_lasterr(&e);
  return LAM_ERROR(ctx, LAM_EIO, "%s: cannot write %s: %s", path, obj, e.msg);
}

static int vdset(lam_ctx *ctx, const char *path, hid_t g, const char *name, hid_t ftype,
                 hid_t mtype, int rank, const hsize_t *dims, const void *data) {
  int st = LAM_OK;
  hid_t sp = H5Screate_simple(rank, dims, NULL), d = -1;
  if (sp < 0 || (d = H5Dcreate2(g, name, ftype, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT)) < 0 ||
      (dims[0] > 0 && H5Dwrite(d, mtype, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0)) {
    char obj[96];
    snprintf(obj, sizeof obj, "/VTKHDF/%s", name);
    st = vfail(ctx, path, obj);
  }
  if (d >= 0) H5Dclose(d);
  if (sp >= 0) H5Sclose(sp);
  return st;
}

int lam_vtkhdf_write(lam_ctx *ctx, const lam_mesh *m, const char *path) {
  size_t plen = strlen(path);
  if (plen < 4 || strcmp(path + plen - 4, ".hdf") != 0)
    return LAM_ERROR(ctx, LAM_EUNSUPPORTED,
                     "%s: a VTKHDF file must be named *.hdf: ParaView 5.11 chooses its VTKHDF "
                     "reader by that extension only",
                     path);
  for (size_t i = 0; i < 3 * (size_t)m->nf; i++)
    if (m->F[i] < 0 || m->F[i] >= m->nv)
      return LAM_ERROR(ctx, LAM_EINDEX, "%s: face %zu uses vertex %d of %d", path, i / 3,
                       m->F[i], m->nv);
  int st = LAM_OK;
  size_t nf = (size_t)m->nf;
  int64_t *conn = lam__alloc(ctx, 3 * nf, sizeof *conn, "VTKHDF connectivity");
  int64_t *offs = conn ? lam__alloc(ctx, nf + 1, sizeof *offs, "VTKHDF offsets") : NULL;
  uint8_t *types = offs ? lam__alloc(ctx, nf, 1, "VTKHDF cell types") : NULL;
  lam__h5quiet q;
  lam__h5_quiet(&q);
  lam__atomic a;
  memset(&a, 0, sizeof a);
  hid_t fapl = -1, file = -1, g = -1;
  if (!types) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (size_t i = 0; i < 3 * nf; i++) conn[i] = m->F[i];
  for (size_t f = 0; f <= nf; f++) offs[f] = 3 * (int64_t)f;
  memset(types, LAM__VTK_TRIANGLE, nf);
  if ((st = lam__atomic_open(ctx, &a, path, 0))) goto cleanup;
  int32_t version[2] = {1, 0};
  if ((fapl = lam__h5_fapl(0)) < 0 ||
      (file = H5Fcreate(a.tmp, H5F_ACC_TRUNC, H5P_DEFAULT, fapl)) < 0 ||
      (g = H5Gcreate2(file, "VTKHDF", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT)) < 0 ||
      lam__h5_attr_vec(g, "Version", H5T_STD_I32LE, H5T_NATIVE_INT32, 2, version) < 0 ||
      lam__h5_attr_str(g, "Type", "UnstructuredGrid") < 0 ||
      lam__h5_attr_str(file, "creator", "lamina") < 0) {
    st = vfail(ctx, path, "/VTKHDF");
    goto cleanup;
  }
  int64_t np = m->nv, nc = m->nf, nid = 3 * (int64_t)m->nf;
  hsize_t one[1] = {1}, dv[2] = {(hsize_t)m->nv, 3}, dc[1] = {3 * nf}, doff[1] = {nf + 1},
          dt[1] = {nf};
  LAM_TRY(st = vdset(ctx, path, g, "NumberOfPoints", H5T_STD_I64LE, H5T_NATIVE_INT64, 1, one, &np));
  LAM_TRY(st = vdset(ctx, path, g, "NumberOfCells", H5T_STD_I64LE, H5T_NATIVE_INT64, 1, one, &nc));
  LAM_TRY(st = vdset(ctx, path, g, "NumberOfConnectivityIds", H5T_STD_I64LE, H5T_NATIVE_INT64, 1,
                     one, &nid));
  LAM_TRY(st = vdset(ctx, path, g, "Points", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 2, dv, m->V));
  LAM_TRY(st = vdset(ctx, path, g, "Connectivity", H5T_STD_I64LE, H5T_NATIVE_INT64, 1, dc, conn));
  LAM_TRY(st = vdset(ctx, path, g, "Offsets", H5T_STD_I64LE, H5T_NATIVE_INT64, 1, doff, offs));
  LAM_TRY(st = vdset(ctx, path, g, "Types", H5T_STD_U8LE, H5T_NATIVE_UINT8, 1, dt, types));
  herr_t rc = H5Gclose(g);
  g = -1;
  if (rc < 0 || H5Fclose(file) < 0) {
    file = -1;
    st = vfail(ctx, path, "the file (closing)");
    goto cleanup;
  }
  file = -1;
  st = lam__atomic_commit(ctx, &a);
cleanup:
  if (g >= 0) H5Gclose(g);
  if (file >= 0) H5Fclose(file);
  if (fapl >= 0) H5Pclose(fapl);
  if (st < 0) lam__atomic_abort(&a);
  lam__h5_loud(&q);
  free(conn);
  free(offs);
  free(types);
  return st;
}
