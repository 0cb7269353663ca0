/* fixtures.h — shared test fixtures: contexts, canonical small meshes, real
 * meshes from CGAL's data set, temporary folders, array comparisons.
 * Include after <setjmp.h>/<cmocka.h> prerequisites (this header does it). */
#ifndef LAM_FIXTURES_H
#define LAM_FIXTURES_H

#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "engine/lamina.h"

/* A context on the given device; fails the test if it cannot be made. */
lam_ctx *fx_ctx(lam_device dev);

/* Canonical small meshes (caller frees with lam_mesh_free):
 * one_ring: a hexagonal fan of 6 triangles around vertex 0 (open disc);
 * cone: the one-ring with the centre lifted (open cone);
 * nm_vertex: two triangle fans (bow-tie) sharing only vertex 0;
 * nm_edge: three triangles on one edge;
 * two_comp: two disjoint tetrahedra;
 * slivers: a strip where vertex 4 sits 1e-9 off edge 1-7's line, making
 *          faces 0 and 3 flat (below the 1e-8 threshold), plus face 7 with a
 *          repeated index: 3 degenerate faces {0, 3, 7}. */
lam_mesh *fx_one_ring(void);
lam_mesh *fx_cone(void);
lam_mesh *fx_nm_vertex(void);
lam_mesh *fx_nm_edge(void);
lam_mesh *fx_two_comp(void);
lam_mesh *fx_slivers(void);
lam_mesh *fx_from_arrays(int32_t nv, const double *V, int32_t nf, const int32_t *F);

/* A context on the device held in a cmocka prestate (a lam_device*), with
 * the OpenCL device opened when it is LAM_DEVICE_CL; fails the test if it
 * cannot be. Caller frees. */
lam_ctx *fx_ctx_state(void **state);
/* lam_domain_new that fails the test on an error (warnings pass). */
lam_domain *fx_domain(lam_ctx *ctx, const lam_mesh *m, const lam_domain_opts *o);
/* Deterministic uniform numbers in [-1, 1). */
double fx_urand(unsigned *seed);
/* Y (#V by 3): a smooth field of the positions that is not the mesh itself. */
void fx_smooth_field(const lam_mesh *m, double *Y);
/* A flat 9x9 grid whose row 4 is shifted by half a cell and pushed to 1e-4
 * below row 5: its vertices sit almost on the midpoints of row 5's edges,
 * giving needles (angles near 180 degrees) and caps (angles near 0). */
lam_mesh *fx_needle_grid(lam_ctx *ctx);

/* A mesh of CGAL's data set by file name ("fandisk.off"). Fails the test when
 * the data set is missing (setup.sh installs it), unless LAMINA_SKIP_CGAL=1,
 * where it returns NULL and the caller skips. */
lam_mesh *fx_cgal(const char *name);
/* Full path of a CGAL mesh (static buffer). */
const char *fx_cgal_path(const char *name);
/* Full path of a file under tests/data (static buffer). */
const char *fx_data_path(const char *name);

/* A fresh empty folder under $TMPDIR (or /tmp); path is static per call
 * slot (up to 8 live). fx_rmdir removes it and its files. */
const char *fx_tmpdir(void);
void fx_rmdir(const char *dir);
/* Number of entries in a folder (to assert "nothing was written"). */
int fx_dir_count(const char *dir);

/* max_i |a_i - b_i| / max(1, max_i |b_i|) (relative to the scale of b). */
double fx_maxrel(const double *a, const double *b, size_t n);
/* max_i |a_i - b_i| */
double fx_maxabs(const double *a, const double *b, size_t n);

#endif
