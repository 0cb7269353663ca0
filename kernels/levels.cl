/*
 * levels.cl — per-triangle kernels of detail levels (DESIGN.md §3-5):
 * encode, polar decomposition, weight/invert/mask, composition, deforming
 * factors. What each computes: kernels/levels.h. C twins: kernels/
 * ref_levels.c, whose operation order every kernel follows (no contraction,
 * see common.cl), so CL and C agree to rounding.
 *
 * Defines expected: none (common.cl comes first; these kernels use none of
 * its helpers, so its changes cannot shift their rounding).
 *
 * Vectorization (measured with POCL_VECTORIZER_REMARKS on PoCL 3.1 / LLVM
 * 15). PoCL optimizes the single work-item function, SLP vectorizer
 * included, before it builds and vectorizes the loop over work-items; on
 * kernels this size SLP always finds 2-wide pairs, and the work-item loop
 * then stays scalar ("instruction return type cannot be vectorized").
 * Hence each work-item runs an explicit loop over LAM_LV_CHUNK consecutive
 * triangles, which LLVM's loop vectorizer (run before SLP) turns into 8-wide
 * AVX-512 code across triangles, two vectors interleaved (LAM_LV_LANES);
 * global size = ceil(n / CHUNK). For that the loop body is plain scalars
 * and structs of scalars, fixed-count loops are unrolled, branches are
 * ternary selects (the has_ flags are the same for every triangle), no
 * store is conditional (one keeps the vectorizer out: deform has a kernel
 * per output set instead of want_ flags), and atan2/sin/cos are polynomial
 * (PoCL's are calls the vectorizer cannot widen), the same as the twins'.
 * The loop reads and writes the #F by k arrays through private rows
 * (lam_lv_chunk_in/out below), not directly: directly they become gathers
 * and scatters, which cost weight*C half its time (measured 68 -> 33 ns
 * per triangle) and polar+weight a third.
 * compose and mask_mul keep their loop over a run-time number of levels
 * innermost and stay scalar, one work-item per triangle (bound by memory
 * traffic; vectorized, their #F by 9 loads become interleave shuffles that
 * cost more than the products).
 */
#pragma OPENCL EXTENSION cl_khr_fp64 : enable

/* must equal LAM_LV_SWEEPS, LAM_LV_NEAR3_GAP, LAM_LV_FLIPS, LAM_LV_CHUNK and
 * the LAM_LV_* flags of kernels/levels.h */
#define LAM_LV_NSWEEPS 5
#define LAM_LV_NNEAR3 1e-2
#define LAM_LV_FLIPS(det) (!((det) >= -1e-13))
#define LAM_LV_NCHUNK 16
/* 8-wide vectors (AVX-512 lanes), LAM_LV_NSUB per chunk */
#define LAM_LV_NSUB 2
/* every helper inlined: one call left in a kernel keeps it scalar ("call
 * instruction cannot be vectorized"), and LLVM's inliner gives up on the
 * fused polar+weight kernel without this */
#define LAM_LV_FN static inline __attribute__((always_inline))
#define LAM_LV_DEGENERATE 1u
#define LAM_LV_FLIPPED 2u
#define LAM_LV_NEAR3 4u
#define LAM_LV_REDO 8u
#define LAM_LV_COLLAPSED 16u

typedef struct lam_lv_v3 {
  double x, y, z;
} lam_lv_v3;

/* 3x3 matrix, row-major fields mRC */
typedef struct lam_lv_m3 {
  double m00, m01, m02, m10, m11, m12, m20, m21, m22;
} lam_lv_m3;

typedef struct lam_lv_q {
  double w, x, y, z;
} lam_lv_q;

LAM_LV_FN lam_lv_v3 lam_lv_v3_load(__global const double *restrict p, size_t i) {
  lam_lv_v3 r = {p[3 * i], p[3 * i + 1], p[3 * i + 2]};
  return r;
}
LAM_LV_FN lam_lv_v3 lam_lv_sub(lam_lv_v3 a, lam_lv_v3 b) {
  lam_lv_v3 r = {a.x - b.x, a.y - b.y, a.z - b.z};
  return r;
}
LAM_LV_FN double lam_lv_dot(lam_lv_v3 a, lam_lv_v3 b) {
  return a.x * b.x + a.y * b.y + a.z * b.z;
}
LAM_LV_FN lam_lv_v3 lam_lv_cross(lam_lv_v3 a, lam_lv_v3 b) {
  lam_lv_v3 r = {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
  return r;
}
LAM_LV_FN lam_lv_m3 lam_lv_m3_load(__global const double *restrict p, size_t i) {
  size_t o = 9 * i;
  lam_lv_m3 m = {p[o],     p[o + 1], p[o + 2], p[o + 3], p[o + 4],
                 p[o + 5], p[o + 6], p[o + 7], p[o + 8]};
  return m;
}
LAM_LV_FN void lam_lv_m3_store(lam_lv_m3 m, __global double *restrict p, size_t i) {
  size_t o = 9 * i;
  p[o] = m.m00;
  p[o + 1] = m.m01;
  p[o + 2] = m.m02;
  p[o + 3] = m.m10;
  p[o + 4] = m.m11;
  p[o + 5] = m.m12;
  p[o + 6] = m.m20;
  p[o + 7] = m.m21;
  p[o + 8] = m.m22;
}
LAM_LV_FN lam_lv_m3 lam_lv_m3_ident(void) {
  lam_lv_m3 m = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  return m;
}
/* c ? a : b entrywise */
LAM_LV_FN lam_lv_m3 lam_lv_m3_pick(int c, lam_lv_m3 a, lam_lv_m3 b) {
  lam_lv_m3 m = {c ? a.m00 : b.m00, c ? a.m01 : b.m01, c ? a.m02 : b.m02,
                 c ? a.m10 : b.m10, c ? a.m11 : b.m11, c ? a.m12 : b.m12,
                 c ? a.m20 : b.m20, c ? a.m21 : b.m21, c ? a.m22 : b.m22};
  return m;
}
/* (A B)[r][c] = A[r][0] B[0][c] + A[r][1] B[1][c] + A[r][2] B[2][c] */
#define LAM_LV_AB(A, B, r, c) (A.m##r##0 * B.m0##c + A.m##r##1 * B.m1##c + A.m##r##2 * B.m2##c)
/* (A^T B)[r][c] = A[0][r] B[0][c] + A[1][r] B[1][c] + A[2][r] B[2][c] */
#define LAM_LV_AtB(A, B, r, c) (A.m0##r * B.m0##c + A.m1##r * B.m1##c + A.m2##r * B.m2##c)
LAM_LV_FN lam_lv_m3 lam_lv_m3_mul(lam_lv_m3 A, lam_lv_m3 B) {
  lam_lv_m3 m = {LAM_LV_AB(A, B, 0, 0), LAM_LV_AB(A, B, 0, 1), LAM_LV_AB(A, B, 0, 2),
                 LAM_LV_AB(A, B, 1, 0), LAM_LV_AB(A, B, 1, 1), LAM_LV_AB(A, B, 1, 2),
                 LAM_LV_AB(A, B, 2, 0), LAM_LV_AB(A, B, 2, 1), LAM_LV_AB(A, B, 2, 2)};
  return m;
}
LAM_LV_FN lam_lv_m3 lam_lv_m3_multn(lam_lv_m3 A, lam_lv_m3 B) {
  lam_lv_m3 m = {LAM_LV_AtB(A, B, 0, 0), LAM_LV_AtB(A, B, 0, 1), LAM_LV_AtB(A, B, 0, 2),
                 LAM_LV_AtB(A, B, 1, 0), LAM_LV_AtB(A, B, 1, 1), LAM_LV_AtB(A, B, 1, 2),
                 LAM_LV_AtB(A, B, 2, 0), LAM_LV_AtB(A, B, 2, 1), LAM_LV_AtB(A, B, 2, 2)};
  return m;
}
LAM_LV_FN lam_lv_m3 lam_lv_quat_to_rot(lam_lv_q q) {
  double w = q.w, x = q.x, y = q.y, z = q.z;
  lam_lv_m3 R = {1 - 2 * (y * y + z * z), 2 * (x * y - w * z),     2 * (x * z + w * y),
                 2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                 2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
  return R;
}

/* ---- a work-item's chunk through private memory ------------------------
 * The chunk loop would read a #F by k array as p[k i + e]: for k > 1 the
 * loop vectorizer makes that a gather (a scatter for stores), which on
 * these machines costs more than the arithmetic of weight*C. So a chunk's
 * rows go through a private array T[e * CHUNK + j] (entry e of the chunk's
 * triangle j), which the loop reads with unit stride: each 8 triangles of
 * a full chunk of a #F by 9 array are 9 contiguous vector loads and a
 * shuffle network (triangle j's entries 0..7 sit in rows j and j+1 of the
 * 72 doubles, an 8x8 transpose follows, entry 8 is lane j of row j+1), and
 * the reverse for stores; other widths and the last, partial chunk are
 * copied entry by entry (the partial chunk padded with zeros, its extra lanes computed and
 * dropped). The loads of a chunk come in one burst before its arithmetic,
 * so each full #F by 9 load also prefetches the chunk LAM_LV_PREFETCH
 * work-items ahead (the work-items of a group run in order): deform 46 ->
 * 40 ns per triangle on 82 k triangles (measured with chunks of 8, 32
 * triangles ahead; 16 the same, 64 and 128 worse). */
#define LAM_LV_SHUF __builtin_shufflevector
#ifndef LAM_LV_PREFETCH
#define LAM_LV_PREFETCH 2
#endif
/* an entry-by-entry copy: kept scalar (vectorized, it becomes scatters into
 * the private rows) */
#define LAM_LV_SCALAR _Pragma("clang loop vectorize(disable)")
/* entry e of the chunk's triangle j in its private rows */
#define LAM_LV_R(e, j) ((e) * LAM_LV_NCHUNK + (j))
LAM_LV_FN void lam_lv_transpose8(double8 *v) {
  double8 t0 = LAM_LV_SHUF(v[0], v[1], 0, 8, 2, 10, 4, 12, 6, 14);
  double8 t1 = LAM_LV_SHUF(v[0], v[1], 1, 9, 3, 11, 5, 13, 7, 15);
  double8 t2 = LAM_LV_SHUF(v[2], v[3], 0, 8, 2, 10, 4, 12, 6, 14);
  double8 t3 = LAM_LV_SHUF(v[2], v[3], 1, 9, 3, 11, 5, 13, 7, 15);
  double8 t4 = LAM_LV_SHUF(v[4], v[5], 0, 8, 2, 10, 4, 12, 6, 14);
  double8 t5 = LAM_LV_SHUF(v[4], v[5], 1, 9, 3, 11, 5, 13, 7, 15);
  double8 t6 = LAM_LV_SHUF(v[6], v[7], 0, 8, 2, 10, 4, 12, 6, 14);
  double8 t7 = LAM_LV_SHUF(v[6], v[7], 1, 9, 3, 11, 5, 13, 7, 15);
  double8 s0 = LAM_LV_SHUF(t0, t2, 0, 1, 8, 9, 4, 5, 12, 13);
  double8 s2 = LAM_LV_SHUF(t0, t2, 2, 3, 10, 11, 6, 7, 14, 15);
  double8 s1 = LAM_LV_SHUF(t1, t3, 0, 1, 8, 9, 4, 5, 12, 13);
  double8 s3 = LAM_LV_SHUF(t1, t3, 2, 3, 10, 11, 6, 7, 14, 15);
  double8 s4 = LAM_LV_SHUF(t4, t6, 0, 1, 8, 9, 4, 5, 12, 13);
  double8 s6 = LAM_LV_SHUF(t4, t6, 2, 3, 10, 11, 6, 7, 14, 15);
  double8 s5 = LAM_LV_SHUF(t5, t7, 0, 1, 8, 9, 4, 5, 12, 13);
  double8 s7 = LAM_LV_SHUF(t5, t7, 2, 3, 10, 11, 6, 7, 14, 15);
  v[0] = LAM_LV_SHUF(s0, s4, 0, 1, 2, 3, 8, 9, 10, 11);
  v[4] = LAM_LV_SHUF(s0, s4, 4, 5, 6, 7, 12, 13, 14, 15);
  v[1] = LAM_LV_SHUF(s1, s5, 0, 1, 2, 3, 8, 9, 10, 11);
  v[5] = LAM_LV_SHUF(s1, s5, 4, 5, 6, 7, 12, 13, 14, 15);
  v[2] = LAM_LV_SHUF(s2, s6, 0, 1, 2, 3, 8, 9, 10, 11);
  v[6] = LAM_LV_SHUF(s2, s6, 4, 5, 6, 7, 12, 13, 14, 15);
  v[3] = LAM_LV_SHUF(s3, s7, 0, 1, 2, 3, 8, 9, 10, 11);
  v[7] = LAM_LV_SHUF(s3, s7, 4, 5, 6, 7, 12, 13, 14, 15);
}

/* the shuffle network of one full sub-chunk of 8 triangles of a #F by 9
 * array at b: T[e * CHUNK + j] = b[9 j + e], j < 8 */
LAM_LV_FN void lam_lv_sub9_in(__global const double *restrict b, double *T) {
  double8 u[9], v[8];
  _Pragma("unroll") for (int r = 0; r < 9; r++) u[r] = vload8(r, b);
  v[0] = u[0];
  v[1] = LAM_LV_SHUF(u[1], u[2], 1, 2, 3, 4, 5, 6, 7, 8);
  v[2] = LAM_LV_SHUF(u[2], u[3], 2, 3, 4, 5, 6, 7, 8, 9);
  v[3] = LAM_LV_SHUF(u[3], u[4], 3, 4, 5, 6, 7, 8, 9, 10);
  v[4] = LAM_LV_SHUF(u[4], u[5], 4, 5, 6, 7, 8, 9, 10, 11);
  v[5] = LAM_LV_SHUF(u[5], u[6], 5, 6, 7, 8, 9, 10, 11, 12);
  v[6] = LAM_LV_SHUF(u[6], u[7], 6, 7, 8, 9, 10, 11, 12, 13);
  v[7] = LAM_LV_SHUF(u[7], u[8], 7, 8, 9, 10, 11, 12, 13, 14);
  lam_lv_transpose8(v);
  _Pragma("unroll") for (int e = 0; e < 8; e++) vstore8(v[e], 0, T + e * LAM_LV_NCHUNK);
  /* entry 8 of triangle j: lane j of u[j + 1] */
  double8 c = u[1];
  c = LAM_LV_SHUF(c, u[2], 0, 9, 2, 3, 4, 5, 6, 7);
  c = LAM_LV_SHUF(c, u[3], 0, 1, 10, 3, 4, 5, 6, 7);
  c = LAM_LV_SHUF(c, u[4], 0, 1, 2, 11, 4, 5, 6, 7);
  c = LAM_LV_SHUF(c, u[5], 0, 1, 2, 3, 12, 5, 6, 7);
  c = LAM_LV_SHUF(c, u[6], 0, 1, 2, 3, 4, 13, 6, 7);
  c = LAM_LV_SHUF(c, u[7], 0, 1, 2, 3, 4, 5, 14, 7);
  c = LAM_LV_SHUF(c, u[8], 0, 1, 2, 3, 4, 5, 6, 15);
  vstore8(c, 0, T + 8 * LAM_LV_NCHUNK);
}

/* the reverse: b[9 j + e] = T[e * CHUNK + j], j < 8. nt (b 64-byte
 * aligned): streaming stores, which skip reading the lines they fill; for
 * outputs far larger than the caches (LAM_LV_NT_MIN), which the next kernel
 * reads from memory anyway: deform's corner terms (1.3 M triangles, 1
 * thread: deform (B) 25.8 -> 24.5 ns; no gain for polar+weight's H, a
 * loss for encode). */
#define LAM_LV_NT_MIN (1 << 20) /* triangles: 72 MB of 9-wide rows */
#define LAM_LV_ST8(x, i)                                                 \
  do {                                                                   \
    if (nt)                                                              \
      __builtin_nontemporal_store((x), (__global double8 *)b + (i));     \
    else                                                                 \
      vstore8((x), (i), b);                                              \
  } while (0)
LAM_LV_FN void lam_lv_sub9_out(const double *T, __global double *restrict b, int nt) {
  double8 v[8];
  for (int e = 0; e < 8; e++) v[e] = vload8(0, T + e * LAM_LV_NCHUNK);
  double8 c = vload8(0, T + 8 * LAM_LV_NCHUNK);
  lam_lv_transpose8(v); /* v[j]: entries 0..7 of triangle j */
  /* row r of the 72 doubles: the tail of triangle r-1 (entry 8 from c)
   * and the head of triangle r */
  LAM_LV_ST8(v[0], 0);
  LAM_LV_ST8(LAM_LV_SHUF(LAM_LV_SHUF(v[0], v[1], 8, 8, 9, 10, 11, 12, 13, 14), c,
                      8, 1, 2, 3, 4, 5, 6, 7), 1);
  LAM_LV_ST8(LAM_LV_SHUF(LAM_LV_SHUF(v[1], v[2], 7, 9, 8, 9, 10, 11, 12, 13), c,
                      0, 9, 2, 3, 4, 5, 6, 7), 2);
  LAM_LV_ST8(LAM_LV_SHUF(LAM_LV_SHUF(v[2], v[3], 6, 7, 9, 8, 9, 10, 11, 12), c,
                      0, 1, 10, 3, 4, 5, 6, 7), 3);
  LAM_LV_ST8(LAM_LV_SHUF(LAM_LV_SHUF(v[3], v[4], 5, 6, 7, 9, 8, 9, 10, 11), c,
                      0, 1, 2, 11, 4, 5, 6, 7), 4);
  LAM_LV_ST8(LAM_LV_SHUF(LAM_LV_SHUF(v[4], v[5], 4, 5, 6, 7, 9, 8, 9, 10), c,
                      0, 1, 2, 3, 12, 5, 6, 7), 5);
  LAM_LV_ST8(LAM_LV_SHUF(LAM_LV_SHUF(v[5], v[6], 3, 4, 5, 6, 7, 9, 8, 9), c,
                      0, 1, 2, 3, 4, 13, 6, 7), 6);
  LAM_LV_ST8(LAM_LV_SHUF(LAM_LV_SHUF(v[6], v[7], 2, 3, 4, 5, 6, 7, 9, 8), c,
                      0, 1, 2, 3, 4, 5, 14, 7), 7);
  LAM_LV_ST8(LAM_LV_SHUF(LAM_LV_SHUF(v[7], v[7], 1, 2, 3, 4, 5, 6, 7, 0), c,
                      0, 1, 2, 3, 4, 5, 6, 15), 8);
}

/* T[e * CHUNK + j] = p[k (lo + j) + e] for the chunk at lo, k entries per
 * triangle (k = 9: the shuffle network per sub-chunk of 8 on a full chunk;
 * for k = 3 and 4 one measured no faster than the entry-by-entry copy) */
LAM_LV_FN void lam_lv_chunk_in(__global const double *restrict p, int k, size_t lo, size_t n,
                               double *T) {
  /* k cache lines per 8 triangles */
  for (int r = 0; r < k * LAM_LV_NSUB; r++)
    __builtin_prefetch(p + (size_t)k * (lo + LAM_LV_NCHUNK * LAM_LV_PREFETCH) + 8 * r);
  if (k == 9 && lo + LAM_LV_NCHUNK <= n) {
    _Pragma("unroll") for (int c = 0; c < LAM_LV_NSUB; c++)
      lam_lv_sub9_in(p + 9 * (lo + 8 * c), T + 8 * c);
    return;
  }
  if (lo + LAM_LV_NCHUNK <= n) { /* full: no bounds to check */
    __global const double *b = p + (size_t)k * lo;
    _Pragma("unroll") for (int j = 0; j < LAM_LV_NCHUNK; j++)
      _Pragma("unroll") for (int e = 0; e < k; e++) T[LAM_LV_R(e, j)] = b[k * j + e];
    return;
  }
  LAM_LV_SCALAR for (int j = 0; j < LAM_LV_NCHUNK; j++)
    for (int e = 0; e < k; e++)
      T[LAM_LV_R(e, j)] = lo + j < n ? p[(size_t)k * (lo + j) + e] : 0.0;
}

/* p[k (lo + j) + e] = T[e * CHUNK + j] for the chunk's triangles below n */
LAM_LV_FN void lam_lv_chunk_out(const double *T, int k, size_t lo, size_t n,
                                __global double *restrict p) {
  if (k == 9 && lo + LAM_LV_NCHUNK <= n) {
    _Pragma("unroll") for (int c = 0; c < LAM_LV_NSUB; c++)
      lam_lv_sub9_out(T + 8 * c, p + 9 * (lo + 8 * c), 0);
    return;
  }
  if (lo + LAM_LV_NCHUNK <= n) {
    __global double *b = p + (size_t)k * lo;
    _Pragma("unroll") for (int j = 0; j < LAM_LV_NCHUNK; j++)
      _Pragma("unroll") for (int e = 0; e < k; e++) b[k * j + e] = T[LAM_LV_R(e, j)];
    return;
  }
  LAM_LV_SCALAR for (int j = 0; j < LAM_LV_NCHUNK; j++)
    if (lo + j < n)
      for (int e = 0; e < k; e++) p[(size_t)k * (lo + j) + e] = T[LAM_LV_R(e, j)];
}

/* 9-wide rows streamed out (lam_lv_sub9_out's nt) when the output is large
 * and aligned; chunks keep its 64-byte alignment (9 x 8 x 16 bytes) */
LAM_LV_FN void lam_lv_chunk_out9_stream(const double *T, size_t lo, size_t n,
                                        __global double *restrict p) {
  if (n >= LAM_LV_NT_MIN && ((size_t)p & 63) == 0 && lo + LAM_LV_NCHUNK <= n) {
    _Pragma("unroll") for (int c = 0; c < LAM_LV_NSUB; c++)
      lam_lv_sub9_out(T + 8 * c, p + 9 * (lo + 8 * c), 1);
    return;
  }
  lam_lv_chunk_out(T, 9, lo, n, p);
}

/* T[e * CHUNK + j] = p[k (lo + j) + e] for an int array (F: vertex numbers;
 * the padding 0 is a vertex of every mesh) */
LAM_LV_FN void lam_lv_chunk_in_int(__global const int *restrict p, int k, size_t lo, size_t n,
                                   int *T) {
  for (int r = 0; r < k * LAM_LV_NSUB; r += 2)
    __builtin_prefetch(p + (size_t)k * (lo + LAM_LV_NCHUNK * LAM_LV_PREFETCH) + 8 * r);
  if (lo + LAM_LV_NCHUNK <= n) {
    __global const int *b = p + (size_t)k * lo;
    _Pragma("unroll") for (int j = 0; j < LAM_LV_NCHUNK; j++)
      _Pragma("unroll") for (int e = 0; e < k; e++) T[LAM_LV_R(e, j)] = b[k * j + e];
    return;
  }
  LAM_LV_SCALAR for (int j = 0; j < LAM_LV_NCHUNK; j++)
    for (int e = 0; e < k; e++)
      T[LAM_LV_R(e, j)] = lo + j < n ? p[(size_t)k * (lo + j) + e] : 0;
}
/* per-triangle weight and mask of the chunk: a_t or the scalar a, mask
 * (nonzero = 1) or all 1 (the absent arrays are one-element dummies) */
LAM_LV_FN void lam_lv_chunk_weights(double a, __global const double *restrict a_t, int has_at,
                                    __global const uchar *restrict mask, int has_mask,
                                    size_t lo, size_t n, double *Ta, int *Tm) {
  size_t last = lo + LAM_LV_NCHUNK <= n ? LAM_LV_NCHUNK - 1 : n - 1 - lo;
  _Pragma("unroll") for (int j = 0; j < LAM_LV_NCHUNK; j++) {
    size_t i = lo + min((size_t)j, last);
    Ta[j] = has_at ? a_t[has_at ? i : 0] : a;
    Tm[j] = has_mask ? mask[has_mask ? i : 0] != 0 : 1;
  }
}
LAM_LV_FN void lam_lv_chunk_flags(const uchar *T, size_t lo, size_t n,
                                  __global uchar *restrict flags) {
  if (lo + LAM_LV_NCHUNK <= n) {
    _Pragma("unroll") for (int j = 0; j < LAM_LV_NCHUNK; j++) flags[lo + j] = T[j];
    return;
  }
  for (int j = 0; j < LAM_LV_NCHUNK; j++)
    if (lo + j < n) flags[lo + j] = T[j];
}

/* the chunk's rows of T as a 3x3 / quaternion (j: the loop's lane) */
LAM_LV_FN lam_lv_m3 lam_lv_m3_get(const double *T, int j) {
  lam_lv_m3 m = {T[LAM_LV_R(0, j)], T[LAM_LV_R(1, j)], T[LAM_LV_R(2, j)],
                 T[LAM_LV_R(3, j)], T[LAM_LV_R(4, j)], T[LAM_LV_R(5, j)],
                 T[LAM_LV_R(6, j)], T[LAM_LV_R(7, j)], T[LAM_LV_R(8, j)]};
  return m;
}
LAM_LV_FN void lam_lv_m3_put(lam_lv_m3 m, double *T, int j) {
  T[LAM_LV_R(0, j)] = m.m00;
  T[LAM_LV_R(1, j)] = m.m01;
  T[LAM_LV_R(2, j)] = m.m02;
  T[LAM_LV_R(3, j)] = m.m10;
  T[LAM_LV_R(4, j)] = m.m11;
  T[LAM_LV_R(5, j)] = m.m12;
  T[LAM_LV_R(6, j)] = m.m20;
  T[LAM_LV_R(7, j)] = m.m21;
  T[LAM_LV_R(8, j)] = m.m22;
}
LAM_LV_FN lam_lv_q lam_lv_q_get(const double *T, int j) {
  lam_lv_q q = {T[LAM_LV_R(0, j)], T[LAM_LV_R(1, j)], T[LAM_LV_R(2, j)], T[LAM_LV_R(3, j)]};
  return q;
}
LAM_LV_FN void lam_lv_q_put(lam_lv_q q, double *T, int j) {
  T[LAM_LV_R(0, j)] = q.w;
  T[LAM_LV_R(1, j)] = q.x;
  T[LAM_LV_R(2, j)] = q.y;
  T[LAM_LV_R(3, j)] = q.z;
}
LAM_LV_FN lam_lv_v3 lam_lv_v3_get(const double *T, int j) {
  lam_lv_v3 v = {T[LAM_LV_R(0, j)], T[LAM_LV_R(1, j)], T[LAM_LV_R(2, j)]};
  return v;
}
/* this work-item's chunk: triangles [lo, min(lo + CHUNK, n)) */
#define LAM_LV_CHUNK_START(lo, n)                     \
  size_t lo = get_global_id(0) * LAM_LV_NCHUNK;       \
  if (lo >= (size_t)(n)) return; /* rounded-up launch */
/* the chunk loop over private rows: j = 0..CHUNK-1, two 8-wide vectors
 * (AVX-512 lanes) interleaved. The polar and the weighting are chains of
 * dependent sqrt/div and polynomials: one vector of 8 triangles per
 * work-item left the core waiting on them, two independent ones in the
 * same instruction stream hide that (measured on 82 k triangles, one
 * thread: polar 42 -> 32 ns per triangle, weight 18.6 -> 12.5; four: no
 * better than two). LLVM would pick 4-wide ymm: 1.5-1.8x slower. */
#define LAM_LV_LANES(j) \
  _Pragma("clang loop vectorize_width(8) interleave_count(2)") \
  for (int j = 0; j < LAM_LV_NCHUNK; j++)

/* ---- polynomial atan2 / sincos (the twins' atan2p / sincos_p) ------------ */

#define LAM_LV_AT0 3.33333333333329318027e-01
#define LAM_LV_AT1 -1.99999999998764832476e-01
#define LAM_LV_AT2 1.42857142725034663711e-01
#define LAM_LV_AT3 -1.11111104054623557880e-01
#define LAM_LV_AT4 9.09088713343650656196e-02
#define LAM_LV_AT5 -7.69187620504482999495e-02
#define LAM_LV_AT6 6.66107313738753120669e-02
#define LAM_LV_AT7 -5.83357013379057348645e-02
#define LAM_LV_AT8 4.97687799461593236017e-02
#define LAM_LV_AT9 -3.65315727442169155270e-02
#define LAM_LV_AT10 1.62858201153657823623e-02
#define LAM_LV_PIO4_HI 7.85398163397448278999e-01
#define LAM_LV_PIO4_LO 3.06161699786838301793e-17
#define LAM_LV_PIO2_HI 1.57079632679489655800e+00
#define LAM_LV_PIO2_LO 6.12323399573676603587e-17
#define LAM_LV_PI_HI 3.14159265358979311600e+00
#define LAM_LV_PI_LO 1.22464679914735320717e-16
#define LAM_LV_S1 -1.66666666666666324348e-01
#define LAM_LV_S2 8.33333333332248946124e-03
#define LAM_LV_S3 -1.98412698298579493134e-04
#define LAM_LV_S4 2.75573137070700676789e-06
#define LAM_LV_S5 -2.50507602534068634195e-08
#define LAM_LV_S6 1.58969099521155010221e-10
#define LAM_LV_C1 4.16666666666666019037e-02
#define LAM_LV_C2 -1.38888888888741095749e-03
#define LAM_LV_C3 2.48015872894767294178e-05
#define LAM_LV_C4 -2.75573143513906633035e-07
#define LAM_LV_C5 2.08757232129817482790e-09
#define LAM_LV_C6 -1.13596475577881948265e-11
#define LAM_LV_2OPI 6.36619772367581382433e-01
#define LAM_LV_PIO2_1 1.57079632673412561417e+00
#define LAM_LV_PIO2_1T 6.07710050650619224932e-11

/* atan2(y, x) for y >= 0, in [0, pi] */
LAM_LV_FN double lam_lv_atan2p(double y, double x) {
  double ax = fabs(x), mx = fmax(y, ax), mn = fmin(y, ax);
  double r = mx > 0 ? mn / mx : 0.0;
  int big = r > 0.41421356237309503;
  double u = big ? (r - 1) / (r + 1) : r;
  double z = u * u, w = z * z;
  double s1 = z * (LAM_LV_AT0 +
                   w * (LAM_LV_AT2 + w * (LAM_LV_AT4 + w * (LAM_LV_AT6 + w * (LAM_LV_AT8 + w * LAM_LV_AT10)))));
  double s2 = w * (LAM_LV_AT1 + w * (LAM_LV_AT3 + w * (LAM_LV_AT5 + w * (LAM_LV_AT7 + w * LAM_LV_AT9))));
  double at = u - u * (s1 + s2);
  at = big ? LAM_LV_PIO4_HI + (LAM_LV_PIO4_LO + at) : at;
  at = y > ax ? LAM_LV_PIO2_HI + (LAM_LV_PIO2_LO - at) : at;
  return x < 0 ? LAM_LV_PI_HI + (LAM_LV_PI_LO - at) : at;
}

typedef struct lam_lv_sc {
  double s, c;
} lam_lv_sc;

/* (sin x, cos x) */
LAM_LV_FN lam_lv_sc lam_lv_sincos(double x) {
  x = fmin(fmax(x, -1e8), 1e8);
  double fn = rint(x * LAM_LV_2OPI);
  double r = (x - fn * LAM_LV_PIO2_1) - fn * LAM_LV_PIO2_1T;
  long q = (long)fn & 3;
  double z = r * r;
  double sn = r + r * z * (LAM_LV_S1 + z * (LAM_LV_S2 + z * (LAM_LV_S3 + z * (LAM_LV_S4 + z * (LAM_LV_S5 + z * LAM_LV_S6)))));
  double cs = 1 - (0.5 * z - z * z * (LAM_LV_C1 + z * (LAM_LV_C2 + z * (LAM_LV_C3 + z * (LAM_LV_C4 + z * (LAM_LV_C5 + z * LAM_LV_C6))))));
  double s0 = (q & 1) ? cs : sn, c0 = (q & 1) ? sn : cs;
  lam_lv_sc sc = {(q & 2) ? -s0 : s0, ((q + 1) & 2) ? -c0 : c0};
  return sc;
}

/* ---- encode: K = Q0^T E_B E_A^-1 Q0 -------------------------------------- */

#define LAM_LV_HE(r, c) (eb1.r * (r1.c * iA) + eb2.r * (r2.c * iA) + nB.r * nA.c)

__kernel void lam_lv_encode(__global const double *restrict A, __global const double *restrict B,
                            __global const int *restrict F, __global const double *restrict Q0,
                            const double eps, __global double *restrict K,
                            __global uchar *restrict flags, const int n) {
  LAM_LV_CHUNK_START(lo, n);
  int TF[3 * LAM_LV_NCHUNK];
  double TQ[9 * LAM_LV_NCHUNK], TK[9 * LAM_LV_NCHUNK];
  uchar Tf[LAM_LV_NCHUNK];
  lam_lv_chunk_in_int(F, 3, lo, n, TF);
  lam_lv_chunk_in(Q0, 9, lo, n, TQ);
  LAM_LV_LANES(j) {
    size_t t0 = (size_t)TF[LAM_LV_R(0, j)], t1 = (size_t)TF[LAM_LV_R(1, j)],
           t2 = (size_t)TF[LAM_LV_R(2, j)];
    lam_lv_v3 a0 = lam_lv_v3_load(A, t0), a1 = lam_lv_v3_load(A, t1), a2 = lam_lv_v3_load(A, t2);
    lam_lv_v3 b0 = lam_lv_v3_load(B, t0), b1 = lam_lv_v3_load(B, t1), b2 = lam_lv_v3_load(B, t2);
    lam_lv_v3 ea1 = lam_lv_sub(a1, a0), ea2 = lam_lv_sub(a2, a0), ea3 = lam_lv_sub(a2, a1);
    lam_lv_v3 eb1 = lam_lv_sub(b1, b0), eb2 = lam_lv_sub(b2, b0), eb3 = lam_lv_sub(b2, b1);
    lam_lv_v3 NA = lam_lv_cross(ea1, ea2), NB = lam_lv_cross(eb1, eb2);
    double tA = sqrt(lam_lv_dot(NA, NA)), tB = sqrt(lam_lv_dot(NB, NB));
    double lA = fmax(lam_lv_dot(ea1, ea1), fmax(lam_lv_dot(ea2, ea2), lam_lv_dot(ea3, ea3)));
    double lB = fmax(lam_lv_dot(eb1, eb1), fmax(lam_lv_dot(eb2, eb2), lam_lv_dot(eb3, eb3)));
    /* B collapsed (finite): its edges with A's normal, as in the C twin */
    int okB = tB > eps * lB;
    int ok = (tA > eps * lA) & (okB | (tB + lB < INFINITY));
    double iA = ok ? 1.0 / tA : 0.0, iB = okB ? 1.0 / tB : 0.0;
    lam_lv_v3 nA = {NA.x * iA, NA.y * iA, NA.z * iA};
    lam_lv_v3 nB = {okB ? NB.x * iB : nA.x, okB ? NB.y * iB : nA.y, okB ? NB.z * iB : nA.z};
    lam_lv_v3 r1 = lam_lv_cross(ea2, nA), r2 = lam_lv_cross(nA, ea1);
    lam_lv_m3 H = {LAM_LV_HE(x, x), LAM_LV_HE(x, y), LAM_LV_HE(x, z),
                   LAM_LV_HE(y, x), LAM_LV_HE(y, y), LAM_LV_HE(y, z),
                   LAM_LV_HE(z, x), LAM_LV_HE(z, y), LAM_LV_HE(z, z)};
    lam_lv_m3 Q = lam_lv_m3_get(TQ, j);
    lam_lv_m3 Kt = lam_lv_m3_mul(lam_lv_m3_multn(Q, H), Q);
    lam_lv_m3_put(lam_lv_m3_pick(ok, Kt, lam_lv_m3_ident()), TK, j);
    Tf[j] = (uchar)(ok ? (okB ? 0u : LAM_LV_COLLAPSED) : LAM_LV_DEGENERATE);
  }
  lam_lv_chunk_out(TK, 9, lo, n, K);
  lam_lv_chunk_flags(Tf, lo, n, flags);
}

/* ---- polar: Horn's 4x4 matrix, closed form (Jacobi sweeps as fallback) --- */

/* symmetric 4x4 in full storage (kept symmetric, as the twin's array) */
typedef struct lam_lv_s4 {
  double a00, a01, a02, a03, a10, a11, a12, a13, a20, a21, a22, a23, a30, a31, a32, a33;
} lam_lv_s4;
typedef struct lam_lv_v4x4 {
  double v00, v01, v02, v03, v10, v11, v12, v13, v20, v21, v22, v23, v30, v31, v32, v33;
} lam_lv_v4x4;

/* entries (k, p), (k, q) of A for k outside {p, q} */
#define LAM_LV_JOFF(A, p, q, k, c, s)                        \
  {                                                          \
    double akp = A.a##k##p, akq = A.a##k##q;                 \
    double np = c * akp - s * akq, nq = s * akp + c * akq;   \
    A.a##k##p = np;                                          \
    A.a##p##k = np;                                          \
    A.a##k##q = nq;                                          \
    A.a##q##k = nq;                                          \
  }
#define LAM_LV_JV(V, p, q, k, c, s)                          \
  {                                                          \
    double vkp = V.v##k##p, vkq = V.v##k##q;                 \
    V.v##k##p = c * vkp - s * vkq;                           \
    V.v##k##q = s * vkp + c * vkq;                           \
  }
/* one rotation in the (p, q) plane, k1 < k2 the other two indices */
#define LAM_LV_JROT(A, V, p, q, k1, k2)                                  \
  {                                                                      \
    double apq = A.a##p##q;                                              \
    double d = A.a##q##q - A.a##p##p;                                    \
    double o = 2 * apq;                                                  \
    double den = fabs(d) + sqrt(d * d + o * o);                          \
    double t = copysign(1.0, d) * o / fmax(den, DBL_MIN);                \
    double c = 1 / sqrt(1 + t * t);                                      \
    double s = t * c;                                                    \
    LAM_LV_JOFF(A, p, q, k1, c, s)                                       \
    LAM_LV_JOFF(A, p, q, k2, c, s)                                       \
    A.a##p##p -= t * apq;                                                \
    A.a##q##q += t * apq;                                                \
    A.a##p##q = 0;                                                       \
    A.a##q##p = 0;                                                       \
    LAM_LV_JV(V, p, q, 0, c, s)                                          \
    LAM_LV_JV(V, p, q, 1, c, s)                                          \
    LAM_LV_JV(V, p, q, 2, c, s)                                          \
    LAM_LV_JV(V, p, q, 3, c, s)                                          \
  }

LAM_LV_FN lam_lv_s4 lam_lv_horn(lam_lv_m3 k) {
  lam_lv_s4 A;
  A.a00 = k.m00 + k.m11 + k.m22;
  A.a11 = k.m00 - k.m11 - k.m22;
  A.a22 = k.m11 - k.m00 - k.m22;
  A.a33 = k.m22 - k.m00 - k.m11;
  A.a01 = A.a10 = k.m21 - k.m12;
  A.a02 = A.a20 = k.m02 - k.m20;
  A.a03 = A.a30 = k.m10 - k.m01;
  A.a12 = A.a21 = k.m01 + k.m10;
  A.a13 = A.a31 = k.m02 + k.m20;
  A.a23 = A.a32 = k.m12 + k.m21;
  return A;
}

LAM_LV_FN lam_lv_q lam_lv_quat_mul(lam_lv_q a, lam_lv_q b) {
  lam_lv_q r = {a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
                a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
                a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
                a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w};
  return r;
}

/* K / max |K_ij|: no overflow in Horn's N, same R */
LAM_LV_FN lam_lv_m3 lam_lv_m3_scaled(lam_lv_m3 K) {
  double m = 0;
  m = fmax(m, fabs(K.m00));
  m = fmax(m, fabs(K.m01));
  m = fmax(m, fabs(K.m02));
  m = fmax(m, fabs(K.m10));
  m = fmax(m, fabs(K.m11));
  m = fmax(m, fabs(K.m12));
  m = fmax(m, fabs(K.m20));
  m = fmax(m, fabs(K.m21));
  m = fmax(m, fabs(K.m22));
  double sc = m > 1e-300 ? 1.0 / m : 1.0;
  lam_lv_m3 k = {K.m00 * sc, K.m01 * sc, K.m02 * sc, K.m10 * sc, K.m11 * sc,
                 K.m12 * sc, K.m20 * sc, K.m21 * sc, K.m22 * sc};
  return k;
}

/* q = p / d with the polar's sign (w > 0, else the first nonzero of x, y, z
 * positive; + 0.0 turns -0 into +0), S = sym(R^T K) */
LAM_LV_FN lam_lv_q lam_lv_polar_finish(lam_lv_q p, double d, lam_lv_m3 K, lam_lv_m3 *S) {
  double key = p.w != 0 ? p.w : (p.x != 0 ? p.x : (p.y != 0 ? p.y : p.z));
  double g = copysign(1.0, key) / d;
  lam_lv_q q = {p.w * g + 0.0, p.x * g, p.y * g, p.z * g};
  lam_lv_m3 T = lam_lv_m3_multn(lam_lv_quat_to_rot(q), K);
  lam_lv_m3 Sy = {0.5 * (T.m00 + T.m00), 0.5 * (T.m01 + T.m10), 0.5 * (T.m02 + T.m20),
                  0.5 * (T.m10 + T.m01), 0.5 * (T.m11 + T.m11), 0.5 * (T.m12 + T.m21),
                  0.5 * (T.m20 + T.m02), 0.5 * (T.m21 + T.m12), 0.5 * (T.m22 + T.m22)};
  *S = Sy;
  return q;
}

/* Jacobi polar of K: q (w >= 0, tie-break at w == 0), S = sym(R^T K);
 * *flip = LAM_LV_FLIPS(det k). The twin's polar_jacobi, step by step (the fallback
 * of the closed form below for a near-triple top eigenvalue). */
LAM_LV_FN lam_lv_q lam_lv_polar_jacobi_one(lam_lv_m3 K, lam_lv_m3 *S, int *flip) {
  lam_lv_m3 k = lam_lv_m3_scaled(K);
  double fro = k.m00 * k.m00 + k.m01 * k.m01 + k.m02 * k.m02 + k.m10 * k.m10 + k.m11 * k.m11 +
               k.m12 * k.m12 + k.m20 * k.m20 + k.m21 * k.m21 + k.m22 * k.m22;
  lam_lv_s4 A = lam_lv_horn(k);
  double cs = sqrt(fro * (1.0 / 3.0));
  /* warm start: column of N + cs I at N's largest diagonal entry */
  lam_lv_q v0 = {A.a00 + cs, A.a10, A.a20, A.a30};
  double best = A.a00;
  int take = A.a11 > best;
  best = take ? A.a11 : best;
  v0.w = take ? A.a01 + 0.0 : v0.w;
  v0.x = take ? A.a11 + cs : v0.x;
  v0.y = take ? A.a21 + 0.0 : v0.y;
  v0.z = take ? A.a31 + 0.0 : v0.z;
  take = A.a22 > best;
  best = take ? A.a22 : best;
  v0.w = take ? A.a02 + 0.0 : v0.w;
  v0.x = take ? A.a12 + 0.0 : v0.x;
  v0.y = take ? A.a22 + cs : v0.y;
  v0.z = take ? A.a32 + 0.0 : v0.z;
  take = A.a33 > best;
  v0.w = take ? A.a03 + 0.0 : v0.w;
  v0.x = take ? A.a13 + 0.0 : v0.x;
  v0.y = take ? A.a23 + 0.0 : v0.y;
  v0.z = take ? A.a33 + cs : v0.z;
  double n0 = sqrt(v0.w * v0.w + v0.x * v0.x + v0.y * v0.y + v0.z * v0.z);
  int z0 = !(n0 > 1e-150);
  double i0 = z0 ? 0.0 : 1.0 / n0;
  v0.w = z0 ? 1.0 : v0.w * i0;
  v0.x = z0 ? 0.0 : v0.x * i0;
  v0.y = z0 ? 0.0 : v0.y * i0;
  v0.z = z0 ? 0.0 : v0.z * i0;
  A = lam_lv_horn(lam_lv_m3_multn(lam_lv_quat_to_rot(v0), k));
  lam_lv_v4x4 V = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
#pragma unroll
  for (int sw = 0; sw < LAM_LV_NSWEEPS; sw++) {
    LAM_LV_JROT(A, V, 0, 1, 2, 3)
    LAM_LV_JROT(A, V, 0, 2, 1, 3)
    LAM_LV_JROT(A, V, 0, 3, 1, 2)
    LAM_LV_JROT(A, V, 1, 2, 0, 3)
    LAM_LV_JROT(A, V, 1, 3, 0, 2)
    LAM_LV_JROT(A, V, 2, 3, 0, 1)
  }
  best = A.a00;
  lam_lv_q v = {V.v00, V.v10, V.v20, V.v30};
  take = A.a11 > best;
  best = take ? A.a11 : best;
  v.w = take ? V.v01 : v.w;
  v.x = take ? V.v11 : v.x;
  v.y = take ? V.v21 : v.y;
  v.z = take ? V.v31 : v.z;
  take = A.a22 > best;
  best = take ? A.a22 : best;
  v.w = take ? V.v02 : v.w;
  v.x = take ? V.v12 : v.x;
  v.y = take ? V.v22 : v.y;
  v.z = take ? V.v32 : v.z;
  take = A.a33 > best;
  v.w = take ? V.v03 : v.w;
  v.x = take ? V.v13 : v.x;
  v.y = take ? V.v23 : v.y;
  v.z = take ? V.v33 : v.z;
  lam_lv_q p = lam_lv_quat_mul(v0, v);
  double nrm = sqrt(p.w * p.w + p.x * p.x + p.y * p.y + p.z * p.z);
  double det = k.m00 * (k.m11 * k.m22 - k.m12 * k.m21) - k.m01 * (k.m10 * k.m22 - k.m12 * k.m20) +
               k.m02 * (k.m10 * k.m21 - k.m11 * k.m20);
  *flip = LAM_LV_FLIPS(det);
  return lam_lv_polar_finish(p, nrm, K, S);
}

/* Spectrum of Horn's N(k) in closed form (the twin's horn_spectrum):
 * eigenvalues s1 +- rt, -s1 +- ru. */
typedef struct lam_lv_spec {
  double s1, rt, ru;
} lam_lv_spec;

LAM_LV_FN lam_lv_spec lam_lv_horn_spectrum(lam_lv_m3 k, lam_lv_m3 cof, double det) {
  double c00 = k.m00 * k.m00 + k.m10 * k.m10 + k.m20 * k.m20;
  double c11 = k.m01 * k.m01 + k.m11 * k.m11 + k.m21 * k.m21;
  double c22 = k.m02 * k.m02 + k.m12 * k.m12 + k.m22 * k.m22;
  double c01 = k.m00 * k.m01 + k.m10 * k.m11 + k.m20 * k.m21;
  double c02 = k.m00 * k.m02 + k.m10 * k.m12 + k.m20 * k.m22;
  double c12 = k.m01 * k.m02 + k.m11 * k.m12 + k.m21 * k.m22;
  double m = (c00 + c11 + c22) * (1.0 / 3.0);
  double b00 = c00 - m, b11 = c11 - m, b22 = c22 - m;
  double p2 = (b00 * b00 + b11 * b11 + b22 * b22 + 2 * (c01 * c01 + c02 * c02 + c12 * c12)) *
              (1.0 / 6.0);
  double p = sqrt(p2);
  double db = b00 * (b11 * b22 - c12 * c12) - c01 * (c01 * b22 - c12 * c02) +
              c02 * (c01 * c12 - b11 * c02);
  double ip = p > 1e-30 ? 1.0 / p : 0.0;
  double r = fmin(fmax(0.5 * db * (ip * ip * ip), -1.0), 1.0);
  double ph = lam_lv_atan2p(sqrt((1 - r) * (1 + r)), r) * (1.0 / 3.0);
  lam_lv_sc sc = lam_lv_sincos(ph);
  double e1 = m + 2 * p * sc.c;
  double f2 = cof.m00 * cof.m00 + cof.m01 * cof.m01 + cof.m02 * cof.m02 + cof.m10 * cof.m10 +
              cof.m11 * cof.m11 + cof.m12 * cof.m12 + cof.m20 * cof.m20 + cof.m21 * cof.m21 +
              cof.m22 * cof.m22;
  int z = !(e1 > 1e-300);
  double ie1 = z ? 0.0 : 1.0 / e1;
  lam_lv_spec o;
  o.s1 = sqrt(e1);
  double is1 = z ? 0.0 : 1.0 / o.s1;
  double sq = (f2 - det * det * ie1) * ie1, pr = 2 * det * is1;
  o.rt = sqrt(fmax(sq + pr, 0.0));
  o.ru = sqrt(fmax(sq - pr, 0.0));
  return o;
}

/* adj(B) of a symmetric 4x4 (the twin's adj4; row-major) */
LAM_LV_FN lam_lv_s4 lam_lv_adj4(lam_lv_s4 a) {
  double s0 = a.a00 * a.a11 - a.a10 * a.a01, s1 = a.a00 * a.a12 - a.a10 * a.a02;
  double s2 = a.a00 * a.a13 - a.a10 * a.a03, s3 = a.a01 * a.a12 - a.a11 * a.a02;
  double s4 = a.a01 * a.a13 - a.a11 * a.a03, s5 = a.a02 * a.a13 - a.a12 * a.a03;
  double c5 = a.a22 * a.a33 - a.a32 * a.a23, c4 = a.a21 * a.a33 - a.a31 * a.a23;
  double c3 = a.a21 * a.a32 - a.a31 * a.a22, c2 = a.a20 * a.a33 - a.a30 * a.a23;
  double c1 = a.a20 * a.a32 - a.a30 * a.a22, c0 = a.a20 * a.a31 - a.a30 * a.a21;
  lam_lv_s4 J;
  J.a00 = a.a11 * c5 - a.a12 * c4 + a.a13 * c3;
  J.a01 = -a.a01 * c5 + a.a02 * c4 - a.a03 * c3;
  J.a02 = a.a31 * s5 - a.a32 * s4 + a.a33 * s3;
  J.a03 = -a.a21 * s5 + a.a22 * s4 - a.a23 * s3;
  J.a10 = -a.a10 * c5 + a.a12 * c2 - a.a13 * c1;
  J.a11 = a.a00 * c5 - a.a02 * c2 + a.a03 * c1;
  J.a12 = -a.a30 * s5 + a.a32 * s2 - a.a33 * s1;
  J.a13 = a.a20 * s5 - a.a22 * s2 + a.a23 * s1;
  J.a20 = a.a10 * c4 - a.a11 * c2 + a.a13 * c0;
  J.a21 = -a.a00 * c4 + a.a01 * c2 - a.a03 * c0;
  J.a22 = a.a30 * s4 - a.a31 * s2 + a.a33 * s0;
  J.a23 = -a.a20 * s4 + a.a21 * s2 - a.a23 * s0;
  J.a30 = -a.a10 * c3 + a.a11 * c1 - a.a12 * c0;
  J.a31 = a.a00 * c3 - a.a01 * c1 + a.a02 * c0;
  J.a32 = -a.a30 * s3 + a.a31 * s1 - a.a32 * s0;
  J.a33 = a.a20 * s3 - a.a21 * s1 + a.a22 * s0;
  return J;
}

/* (B B)[r][c] minus u on the diagonal */
#define LAM_LV_BB(B, r, c) \
  (B.a##r##0 * B.a0##c + B.a##r##1 * B.a1##c + B.a##r##2 * B.a2##c + B.a##r##3 * B.a3##c)
/* row j of J as a 4-vector */
#define LAM_LV_ROW(J, j) {J.a##j##0, J.a##j##1, J.a##j##2, J.a##j##3}
#define LAM_LV_Q4DOT(a, b) (a.w * b.w + a.x * b.x + a.y * b.y + a.z * b.z)
/* row r of N times v */
#define LAM_LV_NROW(N, r, v) (N.a##r##0 * v.w + N.a##r##1 * v.x + N.a##r##2 * v.y + N.a##r##3 * v.z)

/* e <- row j when its squared norm beats *best (the twin's selection) */
LAM_LV_FN lam_lv_q lam_lv_take_row(lam_lv_q e, lam_lv_q c, double *best) {
  double n = c.w * c.w + c.x * c.x + c.y * c.y + c.z * c.z;
  int take = n > *best;
  *best = take ? n : *best;
  lam_lv_q r = {take ? c.w : e.w, take ? c.x : e.x, take ? c.y : e.y, take ? c.z : e.z};
  return r;
}
/* f <- c minus its e component, when that is longer than *bf */
LAM_LV_FN lam_lv_q lam_lv_take_orth(lam_lv_q f, lam_lv_q c, lam_lv_q e, double *bf) {
  double pe = c.w * e.w + c.x * e.x + c.y * e.y + c.z * e.z;
  lam_lv_q o = {c.w - pe * e.w, c.x - pe * e.x, c.y - pe * e.y, c.z - pe * e.z};
  double n = o.w * o.w + o.x * o.x + o.y * o.y + o.z * o.z;
  int take = n > *bf;
  *bf = take ? n : *bf;
  lam_lv_q r = {take ? o.w : f.w, take ? o.x : f.x, take ? o.y : f.y, take ? o.z : f.z};
  return r;
}

/* The closed form's start (the twin's polar_scale and horn_spectrum): det
 * and spectrum of K scaled, Horn's N; pair: the top eigenvalue is not
 * simple enough for adj(N - l1 I); near3: it is near triple (the Jacobi
 * redo) */
typedef struct lam_lv_pstart {
  double det;
  lam_lv_spec sp;
  lam_lv_s4 N;
  int pair, near3;
} lam_lv_pstart;
LAM_LV_FN lam_lv_pstart lam_lv_polar_start(lam_lv_m3 K) {
  lam_lv_pstart o;
  lam_lv_m3 k = lam_lv_m3_scaled(K);
  lam_lv_m3 cof = {k.m11 * k.m22 - k.m12 * k.m21, k.m12 * k.m20 - k.m10 * k.m22,
                   k.m10 * k.m21 - k.m11 * k.m20, k.m02 * k.m21 - k.m01 * k.m22,
                   k.m00 * k.m22 - k.m02 * k.m20, k.m01 * k.m20 - k.m00 * k.m21,
                   k.m01 * k.m12 - k.m02 * k.m11, k.m02 * k.m10 - k.m00 * k.m12,
                   k.m00 * k.m11 - k.m01 * k.m10};
  o.det = k.m00 * cof.m00 + k.m01 * cof.m01 + k.m02 * cof.m02;
  o.sp = lam_lv_horn_spectrum(k, cof, o.det);
  double gp = o.sp.s1 - 0.5 * (o.sp.rt + o.sp.ru);
  o.pair = gp > o.sp.rt;
  o.near3 = o.sp.rt + gp < LAM_LV_NNEAR3;
  o.N = lam_lv_horn(k);
  return o;
}

/* adj(N - l1 I), l1 = s1 + rt the top eigenvalue */
LAM_LV_FN lam_lv_s4 lam_lv_adj_top(const lam_lv_pstart *ps) {
  lam_lv_s4 B = ps->N;
  double l1 = ps->sp.s1 + ps->sp.rt;
  B.a00 = ps->N.a00 - l1;
  B.a11 = ps->N.a11 - l1;
  B.a22 = ps->N.a22 - l1;
  B.a33 = ps->N.a33 - l1;
  return lam_lv_adj4(B);
}

/* e: J's row of largest norm, unit (1, 0, 0, 0 when J = 0); *best its
 * squared norm */
LAM_LV_FN lam_lv_q lam_lv_strongest(lam_lv_s4 J, double *best) {
  lam_lv_q c0 = LAM_LV_ROW(J, 0), c1 = LAM_LV_ROW(J, 1), c2 = LAM_LV_ROW(J, 2),
           c3 = LAM_LV_ROW(J, 3);
  *best = c0.w * c0.w + c0.x * c0.x + c0.y * c0.y + c0.z * c0.z;
  lam_lv_q e = c0;
  e = lam_lv_take_row(e, c1, best);
  e = lam_lv_take_row(e, c2, best);
  e = lam_lv_take_row(e, c3, best);
  int z0 = !(*best > 1e-300);
  double i0 = z0 ? 0.0 : 1.0 / sqrt(*best);
  e.w = z0 ? 1.0 : e.w * i0;
  e.x = z0 ? 0.0 : e.x * i0;
  e.y = z0 ? 0.0 : e.y * i0;
  e.z = z0 ? 0.0 : e.z * i0;
  return e;
}

/* the twin's last steps: p renormalized, then q and S */
LAM_LV_FN lam_lv_q lam_lv_polar_end(lam_lv_q p, lam_lv_m3 K, lam_lv_m3 *S) {
  double n0 = 1.0 / sqrt(p.w * p.w + p.x * p.x + p.y * p.y + p.z * p.z);
  p.w *= n0;
  p.x *= n0;
  p.y *= n0;
  p.z *= n0;
  return lam_lv_polar_finish(p, 1.0, K, S);
}

/* closed-form polar of K (the twin's polar_closed); *near3: the caller
 * redoes this triangle by lam_lv_polar_jacobi_one */
LAM_LV_FN lam_lv_q lam_lv_polar_one(lam_lv_m3 K, lam_lv_m3 *S, int *flip, int *near3) {
  lam_lv_pstart ps = lam_lv_polar_start(K);
  lam_lv_spec sp = ps.sp;
  lam_lv_s4 N = ps.N, J = lam_lv_adj_top(&ps), B = N;
  int pair = ps.pair;
  *near3 = ps.near3;
  B.a00 = N.a00 + sp.s1;
  B.a11 = N.a11 + sp.s1;
  B.a22 = N.a22 + sp.s1;
  B.a33 = N.a33 + sp.s1;
  double u = sp.ru * sp.ru;
  lam_lv_s4 P;
  P.a00 = LAM_LV_BB(B, 0, 0) - u;
  P.a01 = LAM_LV_BB(B, 0, 1);
  P.a02 = LAM_LV_BB(B, 0, 2);
  P.a03 = LAM_LV_BB(B, 0, 3);
  P.a10 = LAM_LV_BB(B, 1, 0);
  P.a11 = LAM_LV_BB(B, 1, 1) - u;
  P.a12 = LAM_LV_BB(B, 1, 2);
  P.a13 = LAM_LV_BB(B, 1, 3);
  P.a20 = LAM_LV_BB(B, 2, 0);
  P.a21 = LAM_LV_BB(B, 2, 1);
  P.a22 = LAM_LV_BB(B, 2, 2) - u;
  P.a23 = LAM_LV_BB(B, 2, 3);
  P.a30 = LAM_LV_BB(B, 3, 0);
  P.a31 = LAM_LV_BB(B, 3, 1);
  P.a32 = LAM_LV_BB(B, 3, 2);
  P.a33 = LAM_LV_BB(B, 3, 3) - u;
  J.a00 = pair ? P.a00 : J.a00;
  J.a01 = pair ? P.a01 : J.a01;
  J.a02 = pair ? P.a02 : J.a02;
  J.a03 = pair ? P.a03 : J.a03;
  J.a10 = pair ? P.a10 : J.a10;
  J.a11 = pair ? P.a11 : J.a11;
  J.a12 = pair ? P.a12 : J.a12;
  J.a13 = pair ? P.a13 : J.a13;
  J.a20 = pair ? P.a20 : J.a20;
  J.a21 = pair ? P.a21 : J.a21;
  J.a22 = pair ? P.a22 : J.a22;
  J.a23 = pair ? P.a23 : J.a23;
  J.a30 = pair ? P.a30 : J.a30;
  J.a31 = pair ? P.a31 : J.a31;
  J.a32 = pair ? P.a32 : J.a32;
  J.a33 = pair ? P.a33 : J.a33;
  double best;
  lam_lv_q e = lam_lv_strongest(J, &best);
  lam_lv_q c0 = LAM_LV_ROW(J, 0), c1 = LAM_LV_ROW(J, 1), c2 = LAM_LV_ROW(J, 2),
           c3 = LAM_LV_ROW(J, 3);
  lam_lv_q f = {0, 0, 0, 0};
  double bf = 0;
  f = lam_lv_take_orth(f, c0, e, &bf);
  f = lam_lv_take_orth(f, c1, e, &bf);
  f = lam_lv_take_orth(f, c2, e, &bf);
  f = lam_lv_take_orth(f, c3, e, &bf);
  int two = pair & (bf > 1e-24 * best);
  double jf = two ? 1.0 / sqrt(bf) : 0.0;
  f.w *= jf;
  f.x *= jf;
  f.y *= jf;
  f.z *= jf;
  lam_lv_q Ne = {LAM_LV_NROW(N, 0, e), LAM_LV_NROW(N, 1, e), LAM_LV_NROW(N, 2, e),
                 LAM_LV_NROW(N, 3, e)};
  lam_lv_q Nf = {LAM_LV_NROW(N, 0, f), LAM_LV_NROW(N, 1, f), LAM_LV_NROW(N, 2, f),
                 LAM_LV_NROW(N, 3, f)};
  double ra = LAM_LV_Q4DOT(e, Ne), rb = LAM_LV_Q4DOT(f, Ne), rc = LAM_LV_Q4DOT(f, Nf);
  double rd = 0.5 * (ra - rc), rh = sqrt(rd * rd + rb * rb);
  int up = rd >= 0;
  double x = up ? rh + rd : rb, y = up ? rb : rh - rd;
  two &= (x != 0) | (y != 0);
  lam_lv_q p = {two ? x * e.w + y * f.w : e.w, two ? x * e.x + y * f.x : e.x,
                two ? x * e.y + y * f.y : e.y, two ? x * e.z + y * f.z : e.z};
  *flip = LAM_LV_FLIPS(ps.det);
  return lam_lv_polar_end(p, K, S);
}

/* The closed form where the top eigenvalue is simple (*redo = 0): the
 * twin's polar_closed without the pair branch, so equal to it there. The
 * rest (*redo = 1: a close top pair or a near-triple top, rare on real
 * levels: none on the bench's bumpy sphere and on fandisk) goes to the
 * host, which redoes it with lam_lv_polar_one (and then
 * lam_lv_polar_jacobi_one). Half the arithmetic of lam_lv_polar_one and
 * fewer live values: 30 -> 25 ns per triangle (82 k triangles, 1 thread). */
LAM_LV_FN lam_lv_q lam_lv_polar_simple(lam_lv_m3 K, lam_lv_m3 *S, int *flip, int *redo) {
  lam_lv_pstart ps = lam_lv_polar_start(K);
  double best;
  lam_lv_q e = lam_lv_strongest(lam_lv_adj_top(&ps), &best);
  *redo = ps.pair | ps.near3;
  *flip = LAM_LV_FLIPS(ps.det);
  return lam_lv_polar_end(e, K, S);
}

/* polar flags of one triangle: LAM_LV_REDO / LAM_LV_NEAR3 ask the host
 * for a redo by the whole closed form / by Jacobi */
#define LAM_LV_POLAR_FLAGS(fl, redo, mark) (uchar)((fl ? LAM_LV_FLIPPED : 0u) | (redo ? mark : 0u))

/* The polar of the chunk by the closed form's common case (simple, the
 * kernel lam_lv_polar) or by the whole closed form (lam_lv_polar_closed,
 * the host's redo of LAM_LV_REDO ones); simple is a constant once inlined */
LAM_LV_FN void lam_lv_polar_chunk(__global const double *restrict K, __global double *restrict q,
                                  __global double *restrict S, __global uchar *restrict flags,
                                  int n, int simple) {
  LAM_LV_CHUNK_START(lo, n);
  double TK[9 * LAM_LV_NCHUNK], Tq[4 * LAM_LV_NCHUNK], TS[9 * LAM_LV_NCHUNK];
  uchar Tf[LAM_LV_NCHUNK];
  lam_lv_chunk_in(K, 9, lo, n, TK);
  LAM_LV_LANES(j) {
    lam_lv_m3 Sp;
    int fl, redo;
    lam_lv_m3 Kj = lam_lv_m3_get(TK, j);
    lam_lv_q qj = simple ? lam_lv_polar_simple(Kj, &Sp, &fl, &redo)
                         : lam_lv_polar_one(Kj, &Sp, &fl, &redo);
    lam_lv_q_put(qj, Tq, j);
    lam_lv_m3_put(Sp, TS, j);
    Tf[j] = LAM_LV_POLAR_FLAGS(fl, redo, simple ? LAM_LV_REDO : LAM_LV_NEAR3);
  }
  lam_lv_chunk_out(Tq, 4, lo, n, q);
  lam_lv_chunk_out(TS, 9, lo, n, S);
  lam_lv_chunk_flags(Tf, lo, n, flags);
}
__kernel void lam_lv_polar(__global const double *restrict K, __global double *restrict q,
                           __global double *restrict S, __global uchar *restrict flags,
                           const int n) {
  lam_lv_polar_chunk(K, q, S, flags, n, 1);
}
__kernel void lam_lv_polar_closed(__global const double *restrict K, __global double *restrict q,
                                  __global double *restrict S, __global uchar *restrict flags,
                                  const int n) {
  lam_lv_polar_chunk(K, q, S, flags, n, 0);
}

/* the Jacobi polar of every triangle (the host's redo of LAM_LV_NEAR3 ones) */
__kernel void lam_lv_polar_jacobi(__global const double *restrict K, __global double *restrict q,
                                  __global double *restrict S, const int n) {
  LAM_LV_CHUNK_START(lo, n);
  double TK[9 * LAM_LV_NCHUNK], Tq[4 * LAM_LV_NCHUNK], TS[9 * LAM_LV_NCHUNK];
  lam_lv_chunk_in(K, 9, lo, n, TK);
  LAM_LV_LANES(j) {
    lam_lv_m3 Sp;
    int fl;
    lam_lv_q_put(lam_lv_polar_jacobi_one(lam_lv_m3_get(TK, j), &Sp, &fl), Tq, j);
    lam_lv_m3_put(Sp, TS, j);
  }
  lam_lv_chunk_out(Tq, 4, lo, n, q);
  lam_lv_chunk_out(TS, 9, lo, n, S);
}

/* ---- weight: H = delta R^a ((1-a) I + a S) + (1 - delta) I --------------- */

LAM_LV_FN lam_lv_m3 lam_lv_weight_one(lam_lv_q q, lam_lv_m3 S, double a, int invert,
                                          int delta) {
  double sw = q.w < 0 ? -1.0 : 1.0, sg = invert ? -sw : sw;
  double w = q.w * sw, x = q.x * sg, y = q.y * sg, z = q.z * sg;
  double vn = sqrt(x * x + y * y + z * z);
  double phi = lam_lv_atan2p(vn, w);
  double ap = a * phi;
  lam_lv_sc sa = lam_lv_sincos(ap);
  double f = vn > 0 ? sa.s / (vn > 0 ? vn : 1.0) : a; /* sin(a phi) / |v| (the twin's) */
  lam_lv_q qa = {sa.c, f * x, f * y, f * z};
  lam_lv_m3 Ra = lam_lv_quat_to_rot(qa);
  lam_lv_m3 B = {a * S.m00 + (1 - a), a * S.m01 + 0.0,     a * S.m02 + 0.0,
                 a * S.m10 + 0.0,     a * S.m11 + (1 - a), a * S.m12 + 0.0,
                 a * S.m20 + 0.0,     a * S.m21 + 0.0,     a * S.m22 + (1 - a)};
  return lam_lv_m3_pick(delta, lam_lv_m3_mul(Ra, B), lam_lv_m3_ident());
}

__kernel void lam_lv_weight(__global const double *restrict q, __global const double *restrict S,
                            const double a, __global const double *restrict a_t, const int has_at,
                            const int invert, __global const uchar *restrict mask,
                            const int has_mask, __global double *restrict H, const int n) {
  LAM_LV_CHUNK_START(lo, n);
  double Tq[4 * LAM_LV_NCHUNK], TS[9 * LAM_LV_NCHUNK], TH[9 * LAM_LV_NCHUNK], Ta[LAM_LV_NCHUNK];
  int Tm[LAM_LV_NCHUNK];
  lam_lv_chunk_in(q, 4, lo, n, Tq);
  lam_lv_chunk_in(S, 9, lo, n, TS);
  lam_lv_chunk_weights(a, a_t, has_at, mask, has_mask, lo, n, Ta, Tm);
  LAM_LV_LANES(j) {
    lam_lv_m3 H = lam_lv_weight_one(lam_lv_q_get(Tq, j), lam_lv_m3_get(TS, j), Ta[j],
                                    invert != 0, Tm[j]);
    lam_lv_m3_put(H, TH, j);
  }
  lam_lv_chunk_out(TH, 9, lo, n, H);
}

__kernel void lam_lv_polar_weight(__global const double *restrict K, const double a,
                                  __global const double *restrict a_t, const int has_at,
                                  const int invert, __global const uchar *restrict mask,
                                  const int has_mask, __global double *restrict H,
                                  __global uchar *restrict flags, const int n) {
  LAM_LV_CHUNK_START(lo, n);
  double TK[9 * LAM_LV_NCHUNK], TH[9 * LAM_LV_NCHUNK], Ta[LAM_LV_NCHUNK];
  int Tm[LAM_LV_NCHUNK];
  uchar Tf[LAM_LV_NCHUNK];
  lam_lv_chunk_in(K, 9, lo, n, TK);
  lam_lv_chunk_weights(a, a_t, has_at, mask, has_mask, lo, n, Ta, Tm);
  LAM_LV_LANES(j) {
    lam_lv_m3 Sp;
    int fl, redo;
    lam_lv_q qp = lam_lv_polar_simple(lam_lv_m3_get(TK, j), &Sp, &fl, &redo);
    lam_lv_m3_put(lam_lv_weight_one(qp, Sp, Ta[j], invert != 0, Tm[j]), TH, j);
    Tf[j] = LAM_LV_POLAR_FLAGS(fl, redo, LAM_LV_REDO);
  }
  lam_lv_chunk_out(TH, 9, lo, n, H);
  lam_lv_chunk_flags(Tf, lo, n, flags);
}

/* C <- H C in place: the weight kernel fused with one step of compose (the
 * twin's lam__ref_weight_mul) */
__kernel void lam_lv_weight_mul(__global const double *restrict q, __global const double *restrict S,
                                const double a, __global const double *restrict a_t,
                                const int has_at, const int invert,
                                __global const uchar *restrict mask, const int has_mask,
                                __global double *restrict C, const int n) {
  LAM_LV_CHUNK_START(lo, n);
  double Tq[4 * LAM_LV_NCHUNK], TS[9 * LAM_LV_NCHUNK], TC[9 * LAM_LV_NCHUNK], Ta[LAM_LV_NCHUNK];
  int Tm[LAM_LV_NCHUNK];
  lam_lv_chunk_in(q, 4, lo, n, Tq);
  lam_lv_chunk_in(S, 9, lo, n, TS);
  lam_lv_chunk_in(C, 9, lo, n, TC);
  lam_lv_chunk_weights(a, a_t, has_at, mask, has_mask, lo, n, Ta, Tm);
  LAM_LV_LANES(j) {
    lam_lv_m3 H = lam_lv_weight_one(lam_lv_q_get(Tq, j), lam_lv_m3_get(TS, j), Ta[j],
                                    invert != 0, Tm[j]);
    lam_lv_m3_put(lam_lv_m3_mul(H, lam_lv_m3_get(TC, j)), TC, j);
  }
  lam_lv_chunk_out(TC, 9, lo, n, C);
}

/* C <- H_{nk-1} ... H_0 C, H_l = delta_l K_l + (1 - delta_l) I, nk <= 4:
 * weight a = 1, not inverted (the twin's lam__ref_mask_mul); first: C
 * starts as I. One triangle per work-item, scalar like compose, with the
 * loop over the nk levels inside: vectorized across triangles, the #F by 9
 * loads and stores become interleave shuffles, and a fixed 4-level body
 * loads absent levels too (measured 24-28 vs 6 ns per triangle for one
 * level). */
__kernel void lam_lv_mask_mul(__global const double *restrict K0, __global const double *restrict K1,
                              __global const double *restrict K2, __global const double *restrict K3,
                              __global const uchar *restrict m0, __global const uchar *restrict m1,
                              __global const uchar *restrict m2, __global const uchar *restrict m3,
                              const int nk, const int has_mask, const int first,
                              __global double *restrict C, const int n) {
  size_t i = get_global_id(0);
  if (i >= (size_t)n) return; /* the launch is rounded up to whole work-groups */
  lam_lv_m3 Ci = first ? lam_lv_m3_ident() : lam_lv_m3_load(C, i);
  for (int l = 0; l < nk; l++) {
    __global const double *Kl = l == 0 ? K0 : (l == 1 ? K1 : (l == 2 ? K2 : K3));
    __global const uchar *ml = l == 0 ? m0 : (l == 1 ? m1 : (l == 2 ? m2 : m3));
    int delta = ((has_mask >> l) & 1) ? ml[i] != 0 : 1;
    Ci = lam_lv_m3_pick(delta, lam_lv_m3_mul(lam_lv_m3_load(Kl, i), Ci), Ci);
  }
  lam_lv_m3_store(Ci, C, i);
}

/* ---- compose: K = H_l(m-1) ... H_l(0) ------------------------------------- */

__kernel void lam_lv_compose(const int nf, const int nlev, __global const double *restrict H,
                             __global const char *restrict order, const int has_order,
                             __global double *restrict K) {
  size_t i = get_global_id(0);
  if (i >= (size_t)nf) return; /* the launch is rounded up to whole work-groups */
  lam_lv_m3 C = lam_lv_m3_ident();
  for (int k = 0; k < nlev; k++) {
    int l = has_order ? (int)order[has_order ? i * (size_t)nlev + (size_t)k : 0] : k;
    int use = (l >= 0) & (l < nlev);
    int lc = l < 0 ? 0 : (l >= nlev ? nlev - 1 : l);
    lam_lv_m3 P = lam_lv_m3_mul(lam_lv_m3_load(H, (size_t)lc * (size_t)nf + i), C);
    C = lam_lv_m3_pick(use, P, C);
  }
  lam_lv_m3_store(C, K, i);
}

/* ---- deform: W = Q' M Q0^T (DESIGN §5) ------------------------------------ */

typedef struct lam_lv_deform_res {
  lam_lv_m3 W, Q, D;
  lam_lv_v3 M0, M1; /* W = M0 u0^T + M1 u1^T, u_j = Q0[:, j] (0 when dropped) */
  uint flags;
} lam_lv_deform_res;

/* the chunk's inputs of deform, rows in private memory */
typedef struct lam_lv_deform_chunk {
  int F[3 * LAM_LV_NCHUNK], kept[LAM_LV_NCHUNK];
  double Q0[9 * LAM_LV_NCHUNK], tg[4 * LAM_LV_NCHUNK];
} lam_lv_deform_chunk;

LAM_LV_FN void lam_lv_deform_load(__global const int *restrict F,
                                  __global const uchar *restrict kept,
                                  __global const double *restrict Q0g,
                                  __global const double *restrict tg, size_t lo, size_t n,
                                  int with_Q0, lam_lv_deform_chunk *c) {
  lam_lv_chunk_in_int(F, 3, lo, n, c->F);
  size_t last = lo + LAM_LV_NCHUNK <= n ? LAM_LV_NCHUNK - 1 : n - 1 - lo;
  _Pragma("unroll") for (int j = 0; j < LAM_LV_NCHUNK; j++)
    c->kept[j] = kept[lo + min((size_t)j, last)] != 0;
  if (with_Q0) lam_lv_chunk_in(Q0g, 9, lo, n, c->Q0);
  lam_lv_chunk_in(tg, 4, lo, n, c->tg);
}

LAM_LV_FN lam_lv_deform_res lam_lv_deform_one(__global const double *restrict Pp,
                                              const lam_lv_deform_chunk *ch, lam_lv_m3 K,
                                              int mode, int with_Q0, int j) {
  lam_lv_v3 p0 = lam_lv_v3_load(Pp, (size_t)ch->F[j]);
  lam_lv_v3 p1 = lam_lv_v3_load(Pp, (size_t)ch->F[LAM_LV_R(1, j)]);
  lam_lv_v3 p2 = lam_lv_v3_load(Pp, (size_t)ch->F[LAM_LV_R(2, j)]);
  lam_lv_m3 Q0 = with_Q0 ? lam_lv_m3_get(ch->Q0, j) : lam_lv_m3_ident();
  lam_lv_q tg = lam_lv_q_get(ch->tg, j);
  lam_lv_v3 d1 = lam_lv_sub(p1, p0), d2 = lam_lv_sub(p2, p0);
  lam_lv_v3 N = lam_lv_cross(d1, d2);
  double tA = sqrt(lam_lv_dot(N, N));
  int kept = ch->kept[j];
  int degen = !(tA > 0);
  double iA = degen ? 0.0 : 1.0 / tA;
  double il = degen ? 0.0 : 1.0 / sqrt(lam_lv_dot(d1, d1));
  lam_lv_v3 np = {degen ? Q0.m02 : N.x * iA, degen ? Q0.m12 : N.y * iA,
                  degen ? Q0.m22 : N.z * iA};
  lam_lv_v3 tp = {degen ? Q0.m00 : d1.x * il, degen ? Q0.m10 : d1.y * il,
                  degen ? Q0.m20 : d1.z * il};
  lam_lv_v3 bp = lam_lv_cross(np, tp);
  /* J u_j for the domain tangents u_j = Q0[:, j]: J = d1 g1^T + d2 g2^T */
  double g1u0 = tg.w, g2u0 = tg.x, g1u1 = tg.y, g2u1 = tg.z;
  lam_lv_v3 Ju0 = {d1.x * g1u0 + d2.x * g2u0, d1.y * g1u0 + d2.y * g2u0, d1.z * g1u0 + d2.z * g2u0};
  lam_lv_v3 Ju1 = {d1.x * g1u1 + d2.x * g2u1, d1.y * g1u1 + d2.y * g2u1, d1.z * g1u1 + d2.z * g2u1};
  double a00 = lam_lv_dot(tp, Ju0), a01 = lam_lv_dot(tp, Ju1);
  double a10 = lam_lv_dot(bp, Ju0), a11 = lam_lv_dot(bp, Ju1);
  double al = a00 + a11, be = a10 - a01;
  double h = sqrt(al * al + be * be);
  double ih = h > 0 ? 1.0 / h : 0.0;
  double c = h > 0 ? al * ih : 1.0, s = be * ih;
  double u00 = c * a00 + s * a10, u11 = -s * a01 + c * a11;
  double u01 = 0.5 * ((c * a01 + s * a11) + (-s * a00 + c * a10));
  double det = a00 * a11 - a01 * a10;
  double sd = sqrt(fabs(det));
  lam_lv_deform_res o;
  lam_lv_m3 Q = {c * tp.x + s * bp.x, -s * tp.x + c * bp.x, np.x,
                 c * tp.y + s * bp.y, -s * tp.y + c * bp.y, np.y,
                 c * tp.z + s * bp.z, -s * tp.z + c * bp.z, np.z};
  o.Q = Q;
  double m00 = K.m00 * u00 + K.m01 * u01, m01 = K.m00 * u01 + K.m01 * u11;
  double m10 = K.m10 * u00 + K.m11 * u01, m11 = K.m10 * u01 + K.m11 * u11;
  double l0 = K.m20 * u00 + K.m21 * u01, l1 = K.m20 * u01 + K.m21 * u11;
  double sk = mode == 1 ? 1.0 : sd;
  double m20 = mode == 2 ? l0 : sk * K.m20;
  double m21 = mode == 2 ? l1 : sk * K.m21;
  double qa0 = Q.m00 * m00 + Q.m01 * m10 + Q.m02 * m20, qa1 = Q.m00 * m01 + Q.m01 * m11 + Q.m02 * m21;
  double qb0 = Q.m10 * m00 + Q.m11 * m10 + Q.m12 * m20, qb1 = Q.m10 * m01 + Q.m11 * m11 + Q.m12 * m21;
  double qc0 = Q.m20 * m00 + Q.m21 * m10 + Q.m22 * m20, qc1 = Q.m20 * m01 + Q.m21 * m11 + Q.m22 * m21;
  lam_lv_m3 Wt = {qa0 * Q0.m00 + qa1 * Q0.m01, qa0 * Q0.m10 + qa1 * Q0.m11, qa0 * Q0.m20 + qa1 * Q0.m21,
                  qb0 * Q0.m00 + qb1 * Q0.m01, qb0 * Q0.m10 + qb1 * Q0.m11, qb0 * Q0.m20 + qb1 * Q0.m21,
                  qc0 * Q0.m00 + qc1 * Q0.m01, qc0 * Q0.m10 + qc1 * Q0.m11, qc0 * Q0.m20 + qc1 * Q0.m21};
  lam_lv_m3 Z = {0, 0, 0, 0, 0, 0, 0, 0, 0};
  o.W = lam_lv_m3_pick(kept, Wt, Z);
  lam_lv_v3 M0 = {kept ? qa0 : 0.0, kept ? qb0 : 0.0, kept ? qc0 : 0.0};
  lam_lv_v3 M1 = {kept ? qa1 : 0.0, kept ? qb1 : 0.0, kept ? qc1 : 0.0};
  o.M0 = M0;
  o.M1 = M1;
  double dd = mode == 1 ? 1.0 : sd;
  int lin = mode == 2;
  lam_lv_m3 D = {lin ? u00 : dd, lin ? u01 : 0.0, 0.0, lin ? u01 : 0.0, lin ? u11 : dd, 0.0,
                 0.0, 0.0, dd};
  o.D = D;
  uint fl = (det > 0 ? 0u : LAM_LV_FLIPPED) | (degen ? LAM_LV_DEGENERATE : 0u);
  o.flags = kept ? fl : 0u;
  return o;
}

/* W and flags (the rebuild's field) */
__kernel void lam_lv_deform(__global const double *restrict Pp, __global const int *restrict F,
                            __global const uchar *restrict kept,
                            __global const double *restrict Q0g,
                            __global const double *restrict tg, __global const double *restrict Kg,
                            const int mode, __global double *restrict W,
                            __global uchar *restrict flags, const int n) {
  LAM_LV_CHUNK_START(lo, n);
  lam_lv_deform_chunk ch;
  double TK[9 * LAM_LV_NCHUNK], TW[9 * LAM_LV_NCHUNK];
  uchar Tf[LAM_LV_NCHUNK];
  lam_lv_deform_load(F, kept, Q0g, tg, lo, n, 1, &ch);
  lam_lv_chunk_in(Kg, 9, lo, n, TK);
  LAM_LV_LANES(j) {
    lam_lv_deform_res o = lam_lv_deform_one(Pp, &ch, lam_lv_m3_get(TK, j), mode, 1, j);
    lam_lv_m3_put(o.W, TW, j);
    Tf[j] = (uchar)o.flags;
  }
  lam_lv_chunk_out(TW, 9, lo, n, W);
  lam_lv_chunk_flags(Tf, lo, n, flags);
}

/* B[3i+c] = W g_c, the divergence's corner terms of one triangle, from
 * g_c's coordinates on the tangents (gt = g1.u0, g2.u0, g1.u1, g2.u1;
 * g0 = -(g1 + g2)): W g_c = M0 (g_c.u0) + M1 (g_c.u1), without W */
LAM_LV_FN lam_lv_m3 lam_lv_corner_terms(const lam_lv_deform_res *o, lam_lv_q gt) {
  double a1 = gt.w, a2 = gt.x, b1 = gt.y, b2 = gt.z, a0 = -(a1 + a2), b0 = -(b1 + b2);
  lam_lv_v3 m = o->M0, k = o->M1;
  lam_lv_m3 B = {m.x * a0 + k.x * b0, m.y * a0 + k.y * b0, m.z * a0 + k.z * b0,
                 m.x * a1 + k.x * b1, m.y * a1 + k.y * b1, m.z * a1 + k.z * b1,
                 m.x * a2 + k.x * b2, m.y * a2 + k.y * b2, m.z * a2 + k.z * b2};
  return B;
}

/* The B kernels do not read the domain frames Q0 (72 bytes a triangle, a
 * fifth of their traffic): Q0 only stands in for the frame of a zero-area
 * deformed triangle, so such a triangle is marked for the host, which
 * redoes it with the C twin (lam__ref_deform_tri). */
#define LAM_LV_DEGEN_REDO(fl) ((fl) | (((fl) & LAM_LV_DEGENERATE) ? LAM_LV_REDO : 0u))

/* The corner terms and flags: the rebuild's field without W. */
__kernel void lam_lv_deform_div(__global const double *restrict Pp, __global const int *restrict F,
                                __global const uchar *restrict kept,
                                __global const double *restrict tg,
                                __global const double *restrict Kg, const int mode,
                                __global const double *restrict gt, __global double *restrict B,
                                __global uchar *restrict flags, const int n) {
  LAM_LV_CHUNK_START(lo, n);
  lam_lv_deform_chunk ch;
  double TK[9 * LAM_LV_NCHUNK], Tg[4 * LAM_LV_NCHUNK], TB[9 * LAM_LV_NCHUNK];
  uchar Tf[LAM_LV_NCHUNK];
  lam_lv_deform_load(F, kept, 0, tg, lo, n, 0, &ch);
  lam_lv_chunk_in(Kg, 9, lo, n, TK);
  lam_lv_chunk_in(gt, 4, lo, n, Tg);
  LAM_LV_LANES(j) {
    lam_lv_deform_res o = lam_lv_deform_one(Pp, &ch, lam_lv_m3_get(TK, j), mode, 0, j);
    lam_lv_m3_put(lam_lv_corner_terms(&o, lam_lv_q_get(Tg, j)), TB, j);
    Tf[j] = (uchar)LAM_LV_DEGEN_REDO(o.flags);
  }
  lam_lv_chunk_out9_stream(TB, lo, n, B);
  lam_lv_chunk_flags(Tf, lo, n, flags);
}

/* The same with the last level's weighting fused in (the rebuild of a
 * weighted level): K = H C, H = the weighting of (q, S) as lam_lv_weight_mul
 * applies it, C the composite of the other levels (has_C = 0: I), so the
 * composite never goes to memory. Bitwise lam_lv_weight_mul, then
 * lam_lv_deform_div. */
__kernel void lam_lv_deform_div_w(__global const double *restrict Pp, __global const int *restrict F,
                                  __global const uchar *restrict kept,
                                  __global const double *restrict tg,
                                  __global const double *restrict Cg, const int has_C,
                                  __global const double *restrict q,
                                  __global const double *restrict S, const double a,
                                  __global const double *restrict a_t, const int has_at,
                                  const int invert, __global const uchar *restrict mask,
                                  const int has_mask, const int mode,
                                  __global const double *restrict gt, __global double *restrict B,
                                  __global uchar *restrict flags, const int n) {
  LAM_LV_CHUNK_START(lo, n);
  lam_lv_deform_chunk ch;
  double TC[9 * LAM_LV_NCHUNK], Tq[4 * LAM_LV_NCHUNK], TS[9 * LAM_LV_NCHUNK], Ta[LAM_LV_NCHUNK];
  double Tg[4 * LAM_LV_NCHUNK], TB[9 * LAM_LV_NCHUNK];
  int Tm[LAM_LV_NCHUNK];
  uchar Tf[LAM_LV_NCHUNK];
  lam_lv_deform_load(F, kept, 0, tg, lo, n, 0, &ch);
  if (has_C) {
    lam_lv_chunk_in(Cg, 9, lo, n, TC);
  } else {
    for (int j = 0; j < LAM_LV_NCHUNK; j++) lam_lv_m3_put(lam_lv_m3_ident(), TC, j);
  }
  lam_lv_chunk_in(q, 4, lo, n, Tq);
  lam_lv_chunk_in(S, 9, lo, n, TS);
  lam_lv_chunk_weights(a, a_t, has_at, mask, has_mask, lo, n, Ta, Tm);
  lam_lv_chunk_in(gt, 4, lo, n, Tg);
  LAM_LV_LANES(j) {
    lam_lv_m3 H = lam_lv_weight_one(lam_lv_q_get(Tq, j), lam_lv_m3_get(TS, j), Ta[j],
                                    invert != 0, Tm[j]);
    lam_lv_m3 K = lam_lv_m3_mul(H, lam_lv_m3_get(TC, j));
    lam_lv_deform_res o = lam_lv_deform_one(Pp, &ch, K, mode, 0, j);
    lam_lv_m3_put(lam_lv_corner_terms(&o, lam_lv_q_get(Tg, j)), TB, j);
    Tf[j] = (uchar)LAM_LV_DEGEN_REDO(o.flags);
  }
  lam_lv_chunk_out9_stream(TB, lo, n, B);
  lam_lv_chunk_flags(Tf, lo, n, flags);
}

/* W, Q', D and flags (pin offsets too). Two kernels rather than stores
 * under a flag: a conditional store keeps the loop vectorizer out. */
__kernel void lam_lv_deform_pin(__global const double *restrict Pp, __global const int *restrict F,
                                __global const uchar *restrict kept,
                                __global const double *restrict Q0g,
                                __global const double *restrict tg,
                                __global const double *restrict Kg, const int mode,
                                __global double *restrict W, __global double *restrict Qpg,
                                __global double *restrict Dg, __global uchar *restrict flags,
                                const int n) {
  LAM_LV_CHUNK_START(lo, n);
  lam_lv_deform_chunk ch;
  double TK[9 * LAM_LV_NCHUNK], TW[9 * LAM_LV_NCHUNK], TQ[9 * LAM_LV_NCHUNK], TD[9 * LAM_LV_NCHUNK];
  uchar Tf[LAM_LV_NCHUNK];
  lam_lv_deform_load(F, kept, Q0g, tg, lo, n, 1, &ch);
  lam_lv_chunk_in(Kg, 9, lo, n, TK);
  LAM_LV_LANES(j) {
    lam_lv_deform_res o = lam_lv_deform_one(Pp, &ch, lam_lv_m3_get(TK, j), mode, 1, j);
    lam_lv_m3_put(o.W, TW, j);
    lam_lv_m3_put(o.Q, TQ, j);
    lam_lv_m3_put(o.D, TD, j);
    Tf[j] = (uchar)o.flags;
  }
  lam_lv_chunk_out(TW, 9, lo, n, W);
  lam_lv_chunk_out(TQ, 9, lo, n, Qpg);
  lam_lv_chunk_out(TD, 9, lo, n, Dg);
  lam_lv_chunk_flags(Tf, lo, n, flags);
}
