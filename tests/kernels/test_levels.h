/* test_levels.h — helpers shared by the level-kernel tests
 * (test_levels_*.c): random numbers, small matrices written independently of
 * the kernels, contexts per device, and domain arrays of generated meshes. */
#ifndef LAM_TEST_LEVELS_H
#define LAM_TEST_LEVELS_H

#include "fixtures.h"
#include "kernels/kernels.h"
#include "kernels/levels.h"

#include <math.h>

#define TL_PI 3.14159265358979323846

/* deterministic generator (splitmix64) */
typedef struct tl_rng { uint64_t s; } tl_rng;
double tl_urand(tl_rng *r);   /* [0, 1) */
double tl_nrand(tl_rng *r);   /* standard normal */
void tl_unit3(tl_rng *r, double u[3]);

/* R = rotation by theta about unit axis u; q its quaternion (nullable) */
void tl_axis_angle(double R[9], double q[4], const double u[3], double theta);
/* uniformly random rotation and its quaternion (w >= 0; nullable) */
void tl_rand_rot(tl_rng *r, double R[9], double q[4]);
/* K = U diag(s) V^T with random rotations U, V */
void tl_svd_mat(tl_rng *r, double K[9], double s0, double s1, double s2);

void tl_mul(double C[9], const double A[9], const double B[9]);   /* A B */
void tl_mul_tn(double C[9], const double A[9], const double B[9]); /* A^T B */
void tl_mul_nt(double C[9], const double A[9], const double B[9]); /* A B^T */
void tl_matvec(double y[3], const double A[9], const double x[3]);
void tl_matvec_t(double y[3], const double A[9], const double x[3]); /* A^T x */
double tl_det(const double A[9]);
double tl_maxabs9(const double A[9]);
double tl_diff9(const double A[9], const double B[9]); /* max |A - B| */
void tl_ident(double A[9]);
void tl_quat_rot(double R[9], const double q[4]);     /* unit q -> R */
int tl_finite(const double *a, size_t n);

/* Context on a device; for LAM_DEVICE_CL the device is opened now, and the
 * test fails when it cannot be (LAMINA_SKIP_CL=1: returns NULL, skip). */
lam_ctx *tl_ctx(lam_device dev);

/* Domain arrays of a mesh from the geometry kernel's C twin (the reference
 * the level kernels are specified against). */
typedef struct tl_geom {
  int32_t nf;
  double *area, *normal, *grad, *frame, *cot, *g;
  double *tg, *gt; /* lam__deform_tgrad of grad and of g */
  uint8_t *flags;
} tl_geom;
void tl_geom_make(tl_geom *g, const lam_mesh *m);
void tl_geom_free(tl_geom *g);

/* The three groups, run by test_levels_main.c in one process (one PoCL
 * cache: the kernels compile once, ~10 s cold, instead of per executable).
 * Each returns its number of failed tests. */
int tl_group_polar(void);
int tl_group_ops(void);
int tl_group_agree(void);

#endif
