/* kfix.h — helpers shared by the kernel tests: geometry output buffers,
 * vertex->triangle incidence, deterministic random fields, and the
 * CL-versus-C comparison of the geometry kernel. */
#ifndef LAM_TEST_KFIX_H
#define LAM_TEST_KFIX_H

#include "fixtures.h"
#include "kernels/kernels.h"

/* Geometry outputs for nf triangles, NaN-filled so unwritten entries show. */
typedef struct kf_geom {
  int32_t nf;
  lam__geom_out o;
} kf_geom;

kf_geom *kf_geom_new(int32_t nf);
void kf_geom_free(kf_geom *g);

/* One context per device for the whole test program (each OpenCL context
 * builds the program once: ~50 ms warm); freed by kf_ctx_teardown, which is
 * a cmocka group teardown. */
lam_ctx *kf_ctx(lam_device dev);
int kf_ctx_teardown(void **state);

/* Runs the geometry kernel on kf_ctx(dev); fails the test on an error. */
kf_geom *kf_geometry(lam_device dev, const lam_mesh *m, double eps, double cot_max);
#define KF_EPS 1e-8
#define KF_COT_MAX 57.289961630759425 /* cot(1 deg) */

/* vt_off (#V+1) and vt (3*#F entries 3f+c, increasing in f per vertex), as
 * lam_topology defines them; caller frees both. */
void kf_incidence(const lam_mesh *m, int32_t **vt_off, int32_t **vt);

/* Deterministic uniform numbers in [-1, 1). */
double kf_rand(uint64_t *state);
double *kf_rand_array(size_t n, uint64_t seed);

/* A copy of m moved by (dx, dy, dz). */
lam_mesh *kf_translated(const lam_mesh *m, double dx, double dy, double dz);

/* Largest fx_maxrel over the seven geometry outputs, flags compared exactly
 * (a flag mismatch counts as 1). */
double kf_geom_maxrel(const kf_geom *a, const kf_geom *b);

/* max over rows of |sum of the three 3-vectors of a #F by 9 array| /
 * max(1, scale of the rows). */
double kf_rowsum_rel(const double *M9, int32_t nf);

/* The agreement test meshes: 0 sphere (level 3), 1 bumpy grid, 2 slivers,
 * 3 bumpy sphere far from the origin (offset ~1e6), 4 two tetrahedra,
 * 5 open cone, 6 CGAL fandisk, 7 CGAL bunny00. NULL (skip) only for a
 * missing CGAL mesh with LAMINA_SKIP_CGAL=1. *name names the case. */
#define KF_NMESHES 8
lam_mesh *kf_mesh(int which, const char **name);
/* The offset of mesh 3 from the bumpy sphere it is made from. */
#define KF_FAR_X 1.0e6
#define KF_FAR_Y (-2.0e6)
#define KF_FAR_Z 3.0e6

#endif
