/*
 * common.cl — prologue of the lamina OpenCL program (embedded first, before
 * every other .cl file of kernels/): double precision, no contraction, and
 * the vec3 / 3x3 helpers the kernel files share.
 *
 * Defines expected: none.
 *
 * Vectors are a struct of three doubles, not double3: PoCL vectorizes a
 * kernel across work-items (one SIMD lane per triangle) with LLVM's loop
 * vectorizer over its work-item loop, which refuses vector-typed
 * instructions; the struct is split into scalars once the helpers inline.
 * Measured with PoCL 3.1 (POCL_VECTORIZER_REMARKS=1): its first -O pass runs
 * the SLP vectorizer on the single work-item, which pairs adjacent stores of
 * a 3-vector into <2 x double> and so still blocks the work-item loop
 * ("instruction return type cannot be vectorized"). Forcing it through
 * (store offsets it cannot prove adjacent) gave gathers / scatters 7x slower
 * on these #F-by-9 layouts, so the kernels here run scalar, work-item after
 * work-item: they are memory-bound and match their C twins (bench/kernels).
 *
 * Agreement with the C twins (kernels/ref_*.c) is to rounding, not just to
 * 1e-12: the twins are ISO C compiled without contraction, so a*b+c must not
 * become an fma here either, and the helpers below evaluate in the same order
 * as the twins' sub3/dot3/cross3 (left to right). Avoid the builtins dot(),
 * cross(), length(): they are free to fuse and to rescale.
 *
 * 3x3 matrices are row-major, 9 doubles, as in lamina.h (M[3*r+c]).
 */
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
/* The sources are one program: this holds for every file after this one. */
#pragma OPENCL FP_CONTRACT OFF

typedef struct lam_v3 {
  double x, y, z;
} lam_v3;

static inline lam_v3 lam_v3_make(double x, double y, double z) {
  lam_v3 r = {x, y, z};
  return r;
}

/* Element i of an array of 3-vectors (a #V by 3 array: vertex i). */
static inline lam_v3 lam_v3_load(__global const double *p, size_t i) {
  return lam_v3_make(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
}

static inline void lam_v3_store(lam_v3 a, __global double *p, size_t i) {
  p[3 * i] = a.x;
  p[3 * i + 1] = a.y;
  p[3 * i + 2] = a.z;
}

static inline lam_v3 lam_v3_add(lam_v3 a, lam_v3 b) {
  return lam_v3_make(a.x + b.x, a.y + b.y, a.z + b.z);
}

static inline lam_v3 lam_v3_sub(lam_v3 a, lam_v3 b) {
  return lam_v3_make(a.x - b.x, a.y - b.y, a.z - b.z);
}

static inline lam_v3 lam_v3_scale(lam_v3 a, double s) {
  return lam_v3_make(a.x * s, a.y * s, a.z * s);
}

/* a.b = a0 b0 + a1 b1 + a2 b2, in that order */
static inline double lam_v3_dot(lam_v3 a, lam_v3 b) {
  return a.x * b.x + a.y * b.y + a.z * b.z;
}

static inline lam_v3 lam_v3_cross(lam_v3 a, lam_v3 b) {
  return lam_v3_make(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}

/* c ? a : b per component (a select, not a branch) */
static inline lam_v3 lam_v3_pick(int c, lam_v3 a, lam_v3 b) {
  return lam_v3_make(c ? a.x : b.x, c ? a.y : b.y, c ? a.z : b.z);
}

typedef struct lam_m3 {
  lam_v3 r0, r1, r2; /* rows */
} lam_m3;

/* Matrix t of a #F by 9 array, and its row r. */
static inline lam_m3 lam_m3_load(__global const double *M, size_t t) {
  lam_m3 m = {lam_v3_load(M, 3 * t), lam_v3_load(M, 3 * t + 1), lam_v3_load(M, 3 * t + 2)};
  return m;
}

static inline lam_v3 lam_m3_row(__global const double *M, size_t t, size_t r) {
  return lam_v3_load(M, 3 * t + r);
}

static inline void lam_m3_store(lam_m3 m, __global double *M, size_t t) {
  lam_v3_store(m.r0, M, 3 * t);
  lam_v3_store(m.r1, M, 3 * t + 1);
  lam_v3_store(m.r2, M, 3 * t + 2);
}

static inline lam_m3 lam_m3_identity(void) {
  lam_m3 m = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  return m;
}

/* A x: (A x)_r = A[r][0] x0 + A[r][1] x1 + A[r][2] x2 */
static inline lam_v3 lam_m3_mulv(lam_m3 a, lam_v3 x) {
  return lam_v3_make(lam_v3_dot(a.r0, x), lam_v3_dot(a.r1, x), lam_v3_dot(a.r2, x));
}

/* A B: (A B)[r][c] = A[r][0] B[0][c] + A[r][1] B[1][c] + A[r][2] B[2][c] */
static inline lam_v3 lam__m3_rowmul(lam_v3 ar, lam_m3 b) {
  return lam_v3_make(ar.x * b.r0.x + ar.y * b.r1.x + ar.z * b.r2.x,
                     ar.x * b.r0.y + ar.y * b.r1.y + ar.z * b.r2.y,
                     ar.x * b.r0.z + ar.y * b.r1.z + ar.z * b.r2.z);
}

static inline lam_m3 lam_m3_mul(lam_m3 a, lam_m3 b) {
  lam_m3 m = {lam__m3_rowmul(a.r0, b), lam__m3_rowmul(a.r1, b), lam__m3_rowmul(a.r2, b)};
  return m;
}

static inline lam_m3 lam_m3_transpose(lam_m3 a) {
  lam_m3 m = {{a.r0.x, a.r1.x, a.r2.x}, {a.r0.y, a.r1.y, a.r2.y}, {a.r0.z, a.r1.z, a.r2.z}};
  return m;
}

/* det A = r0 . (r1 x r2) */
static inline double lam_m3_det(lam_m3 a) {
  return lam_v3_dot(a.r0, lam_v3_cross(a.r1, a.r2));
}
