/*
 * lamina.h — the public contract of the lamina engine.
 *
 * lamina turns triangle meshes into multi-level detail stacks (DESIGN.md) and
 * rebuilds them with a cotangent Poisson solve. This header is the whole API:
 * every declaration states what it computes, the shape of every array, who
 * frees what and which status codes it returns.
 *
 * Conventions
 *  - Every fallible call returns an int status: LAM_OK (0), a negative error
 *    code, or a positive warning. The message of the last error is kept in the
 *    context (lam_errmsg) and names the input at fault.
 *  - Arrays are flat and row-major: V is #V by 3 doubles (x,y,z per vertex),
 *    F is #F by 3 int32 vertex indices, per-triangle 3x3 matrices are #F by 9
 *    (row-major, M[3*r+c]).
 *  - Objects returned through `**out` belong to the caller and have a
 *    NULL-safe lam_<x>_free. Getters lend: the pointer lives as long as its
 *    owner.
 *  - The context is not thread-safe; use one per thread / batch worker.
 *    Objects are not either, composes included (a stack keeps its factor and
 *    each level's polar decomposition): one thread at a time per object.
 */
#ifndef LAMINA_H
#define LAMINA_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define LAM_VERSION_MAJOR 0
#define LAM_VERSION_MINOR 1
#define LAM_VERSION_PATCH 0

/* ------------------------------------------------------------------------ */
/* Status codes                                                              */
/* ------------------------------------------------------------------------ */

enum lam_status {
  LAM_OK = 0,
  /* errors in the caller's request or the environment */
  LAM_ENOMEM = -1,      /* out of memory (or a size that would overflow) */
  LAM_EINVAL = -2,      /* invalid argument or option value */
  LAM_EIO = -3,         /* a file cannot be opened, read, written or renamed */
  LAM_EUNSUPPORTED = -4,/* unknown file extension / format variant */
  /* errors in input data (files, meshes): each class has its own code */
  LAM_EFORMAT = -10,    /* syntax error: bad token, bad header */
  LAM_ETRUNCATED = -11, /* file ends before the data its header announces */
  LAM_ECOUNT = -12,     /* header counts disagree with the data or are absurd */
  LAM_EINDEX = -13,     /* an index out of range: a face's vertex, a region's id */
  LAM_ENONFINITE = -14, /* NaN or Inf coordinate */
  LAM_EEMPTY = -15,     /* no faces (or no vertices) */
  LAM_ENONMANIFOLD = -16,/* the operation needs a 2-manifold and the mesh is not */
  LAM_EMISMATCH = -17,  /* two meshes that must share connectivity do not */
  /* errors of the numerical / compute backends */
  LAM_ESOLVER = -20,    /* CHOLMOD failed (not positive definite, ...) */
  LAM_ECL = -21,        /* OpenCL failure (no device, build error, launch) */
  LAM_EINTERNAL = -22,  /* a bug: an invariant of lamina itself was violated */
  /* warnings (the result is usable; the message says what to know) */
  LAM_WDEGENERATE = 1   /* degenerate triangles were dropped or clamped */
};

/* A static English name for a status code ("LAM_EINDEX: face index out of
 * range"). Never NULL. */
const char *lam_strerror(int status);

/* ------------------------------------------------------------------------ */
/* Context                                                                   */
/* ------------------------------------------------------------------------ */

typedef struct lam_ctx lam_ctx;

typedef enum lam_device {
  LAM_DEVICE_CL = 0,    /* per-triangle work in OpenCL kernels (default) */
  LAM_DEVICE_C = 1      /* the plain-C reference path (OpenMP) */
} lam_device;

typedef struct lam_ctx_opts {
  lam_device device;    /* default LAM_DEVICE_CL */
  int threads;          /* threads for OpenMP, CHOLMOD/BLAS and PoCL; 0 = the
                           CPUs this process may use (affinity mask,
                           OMP_NUM_THREADS, SLURM_CPUS_PER_TASK: the smallest) */
  const char *cl_device;/* OpenCL device selector: "P:D" indices or a
                           case-insensitive substring of "platform device";
                           NULL = env LAMINA_CL_DEVICE, else the PoCL CPU
                           device, else the first CPU device */
  int verbose;          /* 1: backend notes (device chosen, build times) on
                           stderr */
  int blas_release;     /* 1: stop OpenBLAS's threads after each
                           multi-threaded CHOLMOD call: idle, they spin about
                           0.1 s on the cores the kernels and the solve that
                           follow need (OPENBLAS_THREAD_TIMEOUT would shorten
                           that, but only when set before the process
                           starts). Only for a process in which no other
                           thread calls the BLAS meanwhile (the CLI and the
                           job workers set it). */
} lam_ctx_opts;

/* Fills *opts with the defaults. */
void lam_ctx_opts_default(lam_ctx_opts *opts);

/* Creates a context. opts may be NULL (defaults). The OpenCL device is opened
 * lazily, at the first kernel launch. Returns LAM_OK, LAM_ENOMEM, LAM_EINVAL. */
int lam_ctx_new(lam_ctx **out, const lam_ctx_opts *opts);
void lam_ctx_free(lam_ctx *ctx);

/* The last error: message (one line, names the input at fault; "" if none),
 * code, and the backend's own code (cl_int, CHOLMOD status, errno; 0 if
 * none). */
const char *lam_errmsg(const lam_ctx *ctx);
int lam_errcode(const lam_ctx *ctx);
int lam_errbackend(const lam_ctx *ctx);
void lam_errclear(lam_ctx *ctx);
/* Records an error of a layer built on the engine (the CLI, job steps) in
 * ctx, as the engine records its own; returns code. */
int lam_ctx_seterror(lam_ctx *ctx, int code, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

lam_device lam_ctx_device(const lam_ctx *ctx);
int lam_ctx_threads(const lam_ctx *ctx);

/* Opens the OpenCL device now (otherwise done at the first launch) and
 * builds the kernel program. *build_ms (nullable) receives the build time.
 * Returns LAM_OK or LAM_ECL with a message listing the platforms found. */
int lam_ctx_cl_init(lam_ctx *ctx, double *build_ms);
/* Human-readable name of the OpenCL device in use ("" before init). */
const char *lam_ctx_cl_device_name(const lam_ctx *ctx);

/* ------------------------------------------------------------------------ */
/* Meshes                                                                    */
/* ------------------------------------------------------------------------ */

typedef struct lam_mesh {
  int32_t nv;           /* #V */
  int32_t nf;           /* #F */
  double *V;            /* #V by 3 */
  int32_t *F;           /* #F by 3, 0-based, counter-clockwise = outward */
} lam_mesh;

/* Allocates a mesh with room for nv vertices and nf faces (contents
 * undefined). Returns LAM_OK, LAM_ENOMEM, LAM_EINVAL (negative counts). */
int lam_mesh_new(lam_ctx *ctx, lam_mesh **out, int32_t nv, int32_t nf);
int lam_mesh_copy(lam_ctx *ctx, lam_mesh **out, const lam_mesh *m);
void lam_mesh_free(lam_mesh *m);

/* Axis-aligned bounding box (lo[3], hi[3]) and its diagonal length. */
double lam_mesh_bbox(const lam_mesh *m, double lo[3], double hi[3]);
/* Mean length over all face edges (each interior edge counted twice). */
double lam_mesh_mean_edge(const lam_mesh *m);

/* Generated meshes (for tests, benchmarks and the embedded demo).
 * sphere: icosahedron subdivided `level` times, radius r (20*4^level faces).
 * torus: R major, r minor radius, nu x nv quads split into triangles.
 * grid: n x n vertices on [0,1]^2 in the z=0 plane, open (a disc), with
 *       height z = amp * sum of Gaussian bumps (amp 0 = flat).
 * bumpy sphere: sphere with radius modulated by 1 + amp*bumps(direction). */
int lam_mesh_sphere(lam_ctx *ctx, lam_mesh **out, int level, double r);
int lam_mesh_torus(lam_ctx *ctx, lam_mesh **out, int nu, int nv, double R, double r);
int lam_mesh_grid(lam_ctx *ctx, lam_mesh **out, int n, double amp);
int lam_mesh_bumpy_sphere(lam_ctx *ctx, lam_mesh **out, int level, double amp);
/* One 1-to-4 midpoint subdivision (shared edge midpoints): 4x the faces. */
int lam_mesh_subdivide(lam_ctx *ctx, lam_mesh **out, const lam_mesh *m);
/* Disjoint union of two meshes (b's indices shifted by a->nv). */
int lam_mesh_concat(lam_ctx *ctx, lam_mesh **out, const lam_mesh *a, const lam_mesh *b);

/* ------------------------------------------------------------------------ */
/* Mesh files (io/)                                                          */
/* ------------------------------------------------------------------------ */

typedef enum lam_mesh_format {
  LAM_FMT_AUTO = 0,     /* from the extension: .off .obj .ply .stl */
  LAM_FMT_OFF, LAM_FMT_OBJ, LAM_FMT_PLY, LAM_FMT_STL
} lam_mesh_format;

typedef struct lam_read_info {
  lam_mesh_format format;
  int binary;           /* 1 for binary PLY/STL */
  int64_t polygons;     /* faces with more than 3 corners (triangulated: their fan,
                           or ear clipping where the fan would fold) */
  int64_t triangles_added;/* triangles those polygons became beyond one each */
  int64_t polygons_folded;/* of them, concave ones left as their fan, which folds
                           (not simple in their plane, or past the reader's
                           work budget for ear clipping) */
  int64_t stl_welded;   /* STL: corner vertices merged into shared vertices */
  size_t bytes;         /* file size */
} lam_read_info;

/* Reads a mesh. Validates everything before returning: a malformed file is
 * an error whose message names the file and the line (text) or element
 * (binary): LAM_EIO, LAM_EUNSUPPORTED, LAM_EFORMAT, LAM_ETRUNCATED,
 * LAM_ECOUNT, LAM_EINDEX, LAM_ENONFINITE, LAM_EEMPTY. Counts announced by a
 * header are checked against the file size before allocating. info may be
 * NULL. STL vertices are welded by exact position. */
int lam_mesh_read(lam_ctx *ctx, lam_mesh **out, const char *path,
                  lam_mesh_format fmt, lam_read_info *info);

/* Writes a mesh (PLY is written binary little-endian, OFF/OBJ as text with
 * round-trip precision, STL binary). Atomic: a temporary file in the same
 * folder is written, fsynced and renamed over path, so a failure leaves no
 * partial output. The mesh is checked first: LAM_EINDEX (face index out of
 * range), LAM_ENONFINITE (no reader would take the file back), LAM_EINVAL.
 * A mesh with no faces is written but reads back as LAM_EEMPTY.
 * Returns LAM_OK, LAM_EIO, LAM_EUNSUPPORTED or the above. */
int lam_mesh_write(lam_ctx *ctx, const lam_mesh *m, const char *path,
                   lam_mesh_format fmt);

/* ------------------------------------------------------------------------ */
/* Topology and mesh checks (engine/topology.c)                              */
/* ------------------------------------------------------------------------ */

#define LAM_CHECK_FIRST 5  /* how many locations a check keeps per class */

typedef struct lam_topology {
  int32_t nv, nf;
  int32_t ne;           /* #E unique undirected edges */
  int32_t *E;           /* #E by 2, E[2e] < E[2e+1], sorted */
  int32_t *edge_faces;  /* #E: faces using edge e (1 boundary, 2 interior,
                           >2 non-manifold) */
  int32_t *FE;          /* #F by 3: edge of corner c = edge opposite...
                           FE[3f+c] is the edge (F[3f+c], F[3f+(c+1)%3]) */
  int32_t *vt_off;      /* #V+1: CSR offsets of vertex->triangle incidence */
  int32_t *vt;          /* vt_off[#V] entries: 3*f + c, the corner c of face f
                           at this vertex, increasing in f */
  int32_t ncomp;        /* connected components (through shared vertices of
                           the faces considered) */
  int32_t *comp;        /* #V: component id in [0,ncomp), -1 for vertices on
                           no considered face */
} lam_topology;

/* Builds edges, incidence and components. keep (nullable, #F bytes): only
 * faces with keep[f] != 0 are considered (components after dropping
 * degenerate faces). Works on any triangle set (non-manifold included).
 * Returns LAM_OK, LAM_ENOMEM, LAM_EINDEX. */
int lam_topology_new(lam_ctx *ctx, lam_topology **out, const lam_mesh *m,
                     const uint8_t *keep);
void lam_topology_free(lam_topology *t);

/* Boundary loops: loop_off has nloops+1 offsets into loop_v (vertex ids in
 * boundary order, consistent with face orientation). Needs a manifold:
 * returns LAM_ENONMANIFOLD (message with counts and first locations) if an
 * edge has >2 faces or a boundary vertex is on more than one loop pass.
 * *loop_off and *loop_v are the caller's (free()). */
int lam_topology_boundary_loops(lam_ctx *ctx, const lam_topology *t,
                                const lam_mesh *m, int32_t *nloops,
                                int32_t **loop_off, int32_t **loop_v);

typedef struct lam_mesh_report {
  int32_t nv, nf, ne;
  int32_t components;
  int32_t boundary_edges;
  int32_t boundary_loops;     /* -1 when not computable (non-manifold) */
  int64_t euler;              /* V - E + F (over non-isolated vertices) */
  int32_t genus;              /* per (2 - chi - loops)/2 summed; -1 if the
                                 mesh is not a manifold */
  int32_t nonmanifold_edges;  /* edges with more than two faces */
  int32_t nonmanifold_vertices; /* vertices whose faces form >1 fan */
  int32_t degenerate_faces;   /* 2A <= 1e-8 * longest_edge^2 (or repeated
                                 index) */
  int32_t duplicate_faces;    /* same vertex set as an earlier face */
  int32_t isolated_vertices;  /* on no face */
  int32_t inconsistent_edges; /* manifold edges used twice in one direction */
  int32_t first_nm_edge[LAM_CHECK_FIRST][2];  /* vertex pairs */
  int32_t first_nm_vertex[LAM_CHECK_FIRST];
  int32_t first_degenerate[LAM_CHECK_FIRST];  /* face ids */
  int32_t first_duplicate[LAM_CHECK_FIRST];
  double bbox_lo[3], bbox_hi[3], bbox_diag;
  double mean_edge;
} lam_mesh_report;

/* Fills a report of everything worth knowing about a mesh. Never fails on
 * dirty meshes (that is what it reports); returns LAM_OK or LAM_ENOMEM. */
int lam_mesh_check(lam_ctx *ctx, const lam_mesh *m, lam_mesh_report *rep);
/* Prints a report as aligned "key: value" lines. */
void lam_mesh_report_print(const lam_mesh_report *rep, void *FILE_stream);

/* ------------------------------------------------------------------------ */
/* Domain: per-triangle operators and cotan stiffness (engine/domain.c)      */
/* ------------------------------------------------------------------------ */

typedef struct lam_domain lam_domain;

typedef struct lam_domain_opts {
  double degenerate_eps; /* drop T when 2A <= eps * longest_edge^2; 1e-8 */
  double cot_max;        /* C: a triangle with any |cot| > C gets its three
                            cotangents clamped to [0, C]; default cot(1 deg) */
} lam_domain_opts;

void lam_domain_opts_default(lam_domain_opts *opts);

typedef struct lam_domain_info {
  int32_t nv, nf;
  int32_t dropped;      /* zero-area triangles removed from L, J and W */
  int32_t clamped;      /* triangles whose cotangents were clamped */
  int32_t components;   /* after dropping */
  int32_t unreferenced; /* vertices on no kept triangle (pinned) */
  int32_t npins;        /* default pins (see lam_domain_pins) */
  int32_t islands;      /* components too small for double precision,
                           pinned whole (DESIGN §2) */
  int64_t nnz_L;        /* stored entries of L (upper triangle) */
  double bbox_diag;
  double geometry_ms;   /* per-triangle geometry (kernel or C twin) */
  double assemble_ms;   /* topology + compressed-column assembly of L */
} lam_domain_info;

/* Builds the domain of mesh m (copied; m may be freed afterwards): areas,
 * unit normals, hat gradients, orthonormal frames, element matrices,
 * vertex->triangle incidence, components and default pins. Per-triangle
 * work runs on the context's device. opts may be NULL. Returns LAM_OK, or
 * LAM_WDEGENERATE (usable; counts in lam_domain_get_info) or an error:
 * LAM_EEMPTY (no kept triangle), LAM_EINDEX, LAM_ENONFINITE (also for a
 * coordinate past 1e50 or a mesh under 1e-50 across: areas squared would
 * leave the double range), LAM_ENOMEM, LAM_ECL. */
int lam_domain_new(lam_ctx *ctx, lam_domain **out, const lam_mesh *m,
                   const lam_domain_opts *opts);
void lam_domain_free(lam_domain *d);

void lam_domain_get_info(const lam_domain *d, lam_domain_info *info);
const lam_mesh *lam_domain_mesh(const lam_domain *d);
const lam_topology *lam_domain_topology(const lam_domain *d);
/* Per-triangle arrays (lent). Dropped triangles have area 0, zero gradients,
 * zero normal and identity frame. */
const double *lam_domain_areas(const lam_domain *d);     /* #F */
const double *lam_domain_normals(const lam_domain *d);   /* #F by 3 */
const double *lam_domain_gradients(const lam_domain *d); /* #F by 9: rows are
                                        grad(phi_i), grad(phi_j), grad(phi_k) */
const double *lam_domain_frames(const lam_domain *d);    /* #F by 9: Q =
                                        [t, n x t, n] as columns, row-major */
const uint8_t *lam_domain_kept(const lam_domain *d);     /* #F: 1 kept */
/* Default gauge: one pin per component after dropping (its lowest vertex
 * index) plus every vertex on no kept triangle, sorted increasing. */
const int32_t *lam_domain_pins(const lam_domain *d, int32_t *npins);

/* Jacobian of a vertex field: J_T(Y) = sum_v (y_v - y_v0) grad(phi_v)^T.
 * Y is #V by 3, J is #F by 9 (zero on dropped triangles). */
int lam_domain_jacobian(lam_ctx *ctx, const lam_domain *d, const double *Y,
                        double *J);
/* Divergence of a per-triangle matrix field, from the same element matrices
 * as L: b_v = sum_{T at v} W_T g_{T,v}. W is #F by 9, b is #V by 3. A gather
 * over the incidence list: deterministic. */
int lam_domain_divergence(lam_ctx *ctx, const lam_domain *d, const double *W,
                          double *b);

/* ------------------------------------------------------------------------ */
/* Poisson solver (engine/solver.c, CHOLMOD)                                 */
/* ------------------------------------------------------------------------ */

typedef struct lam_solver lam_solver;

typedef enum lam_factor_kind {
  LAM_FACTOR_AUTO = 0,  /* by size, see engine/solver.c and bench/solver */
  LAM_FACTOR_SIMPLICIAL,
  LAM_FACTOR_SUPERNODAL
} lam_factor_kind;

typedef enum lam_ordering {
  LAM_ORDER_AUTO = 0,
  LAM_ORDER_AMD,
  LAM_ORDER_METIS,
  LAM_ORDER_NESDIS
} lam_ordering;

typedef struct lam_solver_opts {
  lam_factor_kind kind;
  lam_ordering ordering;
  int reuse;            /* hint: the analysis will serve several meshes of
                           this connectivity (favours a costlier ordering) */
} lam_solver_opts;

void lam_solver_opts_default(lam_solver_opts *opts);

typedef struct lam_solver_stats {
  lam_factor_kind kind;       /* the kind actually used */
  lam_ordering ordering;      /* the ordering actually used */
  int64_t n_free;             /* unknowns per column */
  int64_t nnz_A;              /* entries of L_ff (upper triangle) */
  double nnz_factor;          /* entries of the Cholesky factor */
  double flops;               /* factorization flop count (CHOLMOD's) */
  double assemble_ms, analyze_ms, factor_ms, solve_ms; /* last of each */
  int solve_threads;          /* threads of the last back-substitution (0: it was
                                 cholmod_l_solve's) */
} lam_solver_stats;

/* Analyzes and factorizes L_ff of domain d with the given pins (#pins
 * sorted increasing unique vertex ids; NULL = the domain's default pins).
 * The solver refers to d, which must outlive it. opts may be NULL.
 * Returns LAM_OK, LAM_EINVAL (bad pins), LAM_ESOLVER (CHOLMOD status text in
 * the message; not positive definite included), LAM_ENOMEM. */
int lam_solver_new(lam_ctx *ctx, lam_solver **out, const lam_domain *d,
                   const int32_t *pins, int32_t npins,
                   const lam_solver_opts *opts);
void lam_solver_free(lam_solver *s);

/* Numeric refactorization for another domain d2 of identical connectivity
 * and the same pins (symbolic analysis reused). The solver then refers to
 * d2. Returns LAM_OK, LAM_EMISMATCH, LAM_ESOLVER. */
int lam_solver_refactor(lam_ctx *ctx, lam_solver *s, const lam_domain *d2);

/* Solves L_ff X_f = b_f - L_fc X_c for the three columns in one call.
 * b is #V by 3 (a divergence), pin_pos is #pins by 3 (positions of the
 * pins, in pin order), X is #V by 3 output (pins copied from pin_pos).
 * *residual (nullable) = ||L_ff X_f - rhs||_F / ||rhs||_F.
 * Returns LAM_OK, LAM_ESOLVER, LAM_ENOMEM. */
int lam_solver_solve(lam_ctx *ctx, lam_solver *s, const double *b,
                     const double *pin_pos, double *X, double *residual);

/* The back-substitution lam_solver_solve uses. AUTO: lamina's own forward /
 * backward substitution over CHOLMOD's factor, the three columns interleaved
 * so each factor entry is read once (engine/backsolve.c), with
 * cholmod_l_solve for any factor form it does not handle; CHOLMOD: always
 * cholmod_l_solve (for comparisons). Both give the same solution to rounding.
 * Kept across refactorizations. Returns LAM_OK, or LAM_EINVAL for an unknown
 * value (the setting is then unchanged). */
typedef enum lam_backsolve {
  LAM_BACKSOLVE_AUTO = 0,
  LAM_BACKSOLVE_CHOLMOD
} lam_backsolve;
int lam_solver_set_backsolve(lam_solver *s, lam_backsolve which);

const int32_t *lam_solver_pins(const lam_solver *s, int32_t *npins);
/* The reduced stiffness L_ff that was factorized, lent, in compressed-column
 * form, upper triangle (row <= col): *n columns, Ap[*n+1], Ai/Ax[Ap[*n]].
 * free_to_vertex (nullable) receives the #free map to vertex ids. For
 * exporting the system or comparing solvers. */
void lam_solver_matrix(const lam_solver *s, int64_t *n, const int64_t **Ap,
                       const int64_t **Ai, const double **Ax,
                       const int32_t **free_to_vertex);
void lam_solver_get_stats(const lam_solver *s, lam_solver_stats *st);

/* Like lam_solver_new, for the screened system A = diag(mass) + t L (implicit
 * smoothing, DESIGN §6): mass is #V (lumped, > 0 on kept vertices), t > 0.
 * Pins are fixed vertices; pins = NULL / npins = 0 means none (the mass
 * makes every component definite), unlike lam_solver_new.
 * lam_solver_solve then solves A_ff X_f = b_f - A_fc X_c. */
int lam_solver_new_screened(lam_ctx *ctx, lam_solver **out, const lam_domain *d,
                            const double *mass, double t, const int32_t *pins,
                            int32_t npins, const lam_solver_opts *opts);

/* Rebuilds positions from a target gradient field: X = P(W) with the
 * solver's pins at pin_pos (NULL: their positions in the solver's domain).
 * W is #F by 9, X is #V by 3. */
int lam_poisson(lam_ctx *ctx, lam_solver *s, const double *W,
                const double *pin_pos, double *X, double *residual);

/* ------------------------------------------------------------------------ */
/* Regions (engine/region.c)                                                 */
/* ------------------------------------------------------------------------ */

typedef enum lam_region_kind {
  LAM_REGION_ALL = 0,   /* every triangle */
  LAM_REGION_SPHERE,    /* triangles whose centroid is within radius of center */
  LAM_REGION_BOX,       /* centroid in [lo, hi] */
  LAM_REGION_FACES,     /* the listed triangle ids */
  LAM_REGION_VERTICES,  /* triangles with all three corners listed */
  LAM_REGION_GEODESIC   /* triangles whose centroid is within radius of vertex
                           seed, distances by Dijkstra over the edge lengths
                           (an upper bound of the geodesic distance: at most
                           ~8% longer on a regular grid) */
} lam_region_kind;

typedef struct lam_region {
  lam_region_kind kind;
  double center[3], radius;    /* SPHERE */
  double lo[3], hi[3];         /* BOX */
  const int32_t *ids;          /* FACES / VERTICES (lent) */
  int32_t nids;
  const char *ids_source;      /* where the ids came from (a file name), named
                                  in messages; nullable */
  double falloff;              /* width of a smooth band outside the region
                                  (distance, mesh units; 0 = hard edge) */
  int32_t seed;                /* GEODESIC: the seed vertex (radius above) */
} lam_region;

/* Per-triangle weights of a region on the domain's base: 1 inside, 0
 * outside, smoothstep over the falloff band (geodesic-free: distance of the
 * centroid to the region, Euclidean for SPHERE/BOX, through the mesh's
 * vertex graph for FACES/VERTICES/GEODESIC). w is #F. LAM_OK, LAM_EINDEX
 * (an id out of range: ids come from files), LAM_EINVAL (seed out of range,
 * negative radius, lo > hi). */
int lam_region_weights(lam_ctx *ctx, const lam_domain *d, const lam_region *r,
                       double *w);

/* Reads a list of non-negative integer ids (whitespace/newline separated,
 * '#' comments) from a text file. *ids is the caller's (free()). Errors name
 * the file and line: LAM_EIO, LAM_EFORMAT, LAM_EEMPTY. */
int lam_idlist_read(lam_ctx *ctx, const char *path, int32_t **ids, int32_t *n);

/* ------------------------------------------------------------------------ */
/* Detail levels and stacks (engine/stack.c, DESIGN.md §3-5)                 */
/* ------------------------------------------------------------------------ */

typedef struct lam_stack lam_stack;

typedef enum lam_deform_mode {
  LAM_DEFORM_AREA = 0,  /* heights scaled by sqrt(area ratio) (default) */
  LAM_DEFORM_NONE,      /* heights not rescaled */
  LAM_DEFORM_LINEAR     /* normal row stretched like the tangent plane */
} lam_deform_mode;

typedef struct lam_level_info {
  const char *name;     /* lent */
  double weight;        /* scalar influence weight a */
  int has_weights;      /* a per-triangle weight array a_T: the level's weight
                           at T is weight * a_T */
  int inverted;
  int enabled;          /* 0: skipped by compose */
  int has_mask;         /* a per-triangle visibility mask (else all 1) */
  int has_rank;         /* a per-triangle logical order / omission */
  int sparse;           /* storage: only triangles whose K differs from I */
  int64_t stored;       /* triangles stored (#F when dense) */
  size_t bytes;         /* memory of the level's arrays */
} lam_level_info;

/* A stack on a base mesh (copied): its domain, default pins, no levels.
 * dopts may be NULL. Returns as lam_domain_new. */
int lam_stack_new(lam_ctx *ctx, lam_stack **out, const lam_mesh *base,
                  const lam_domain_opts *dopts);
void lam_stack_free(lam_stack *s);

int lam_stack_nlevels(const lam_stack *s);
const lam_domain *lam_stack_domain(const lam_stack *s);
/* LAM_OK or LAM_EINVAL (j out of range). */
int lam_stack_level_info(const lam_stack *s, int j, lam_level_info *info);

/* Inserts an identity level at position j (0 = first after the base,
 * nlevels = append). It is stored sparse with no triangle. name NULL:
 * "identity"; names have at most 127 bytes (else LAM_EINVAL). */
int lam_stack_insert_identity(lam_ctx *ctx, lam_stack *s, int j, const char *name);
/* Inserts at position j the level mapping surface A to surface B (both
 * #V by 3, the base's connectivity), expressed in the base's frames
 * (K = Q0^T E_B E_A^-1 Q0) with pin offsets recorded per DESIGN §3.
 * Triangles degenerate in A get K = I (counted in the message,
 * LAM_WDEGENERATE); one degenerate only in B (a detail that collapses it)
 * is encoded exactly: its K is singular, with A's normal in place of B's. */
int lam_stack_insert_encoded(lam_ctx *ctx, lam_stack *s, int j, const char *name,
                             const double *A, const double *B);
int lam_stack_remove(lam_ctx *ctx, lam_stack *s, int j);
/* New order of the levels: perm[k] = old index of the level that goes to k. */
int lam_stack_reorder(lam_ctx *ctx, lam_stack *s, const int *perm);
/* Replaces levels j and j+1 by one level whose transform is their sequential
 * composition with every attribute baked in (weight, inversion, mask, rank;
 * a disabled level is baked as the identity, as compose treats it); the
 * result has weight 1, no mask, not inverted, enabled, and pin offsets
 * sum_i sign_i a_i delta_i d_i at each pin's reference triangle. With ranks,
 * the result's rank on a triangle is the smaller key of the two (exact
 * unless another level's key falls between them there). Sparse if both
 * were. */
int lam_stack_collapse(lam_ctx *ctx, lam_stack *s, int j);
/* Inserts at position `at` (0..nlevels, counted before the insertion) a copy
 * of level j restricted to a region: weight array = the region's weights (1
 * inside, 0 outside, falloff band), scalar weight 1; inversion, mask, rank,
 * enabled flag and pin offsets are the source's. Stored sparse: only the
 * triangles of non-zero weight (the composition is that of a full copy). */
int lam_stack_extract(lam_ctx *ctx, lam_stack *s, int j, const lam_region *r,
                      int at, const char *name);

/* Influence weights (scalar and per triangle) lie in [-LAM_WEIGHT_MAX,
 * LAM_WEIGHT_MAX]: K^a grows like the stretch to the power a, and beyond
 * that range doubles overflow on any real detail. */
#define LAM_WEIGHT_MAX 100.0

/* Attributes of level j. weights / mask / rank arrays are #F (copied; NULL
 * clears). With a per-triangle weight array w, the level's weight at T is
 * a * w[T] (a the scalar weight, 1 unless set). rank: per-triangle logical order key (levels applied in
 * increasing rank; negative = omitted on that triangle). */
int lam_stack_set_weight(lam_ctx *ctx, lam_stack *s, int j, double a);
int lam_stack_set_weights(lam_ctx *ctx, lam_stack *s, int j, const double *w);
int lam_stack_set_inverted(lam_ctx *ctx, lam_stack *s, int j, int on);
int lam_stack_set_enabled(lam_ctx *ctx, lam_stack *s, int j, int on);
int lam_stack_set_mask(lam_ctx *ctx, lam_stack *s, int j, const uint8_t *mask);
int lam_stack_set_rank(lam_ctx *ctx, lam_stack *s, int j, const int32_t *rank);
int lam_stack_set_name(lam_ctx *ctx, lam_stack *s, int j, const char *name);
/* Storage of level j: sparse keeps only triangles with max|K - I| > tol;
 * composing gives identical results either way for tol = 0 (to rounding);
 * tol > 0 also drops transforms within tol of I (lossy, bounded by tol).
 * tol must be finite and >= 0 (LAM_EINVAL). */
int lam_stack_set_sparse(lam_ctx *ctx, lam_stack *s, int j, int sparse, double tol);

typedef struct lam_compose_opts {
  const uint8_t *use;   /* #levels flags: exactly the levels that take part,
                           enabled or not (NULL: every enabled level) */
  const double *base;   /* deformed base P' (#V by 3, the base's
                           connectivity); NULL = the stack's own base */
  lam_deform_mode deform;
  const lam_solver_opts *solver; /* for the factor made at the first compose
                           (NULL: defaults, with reuse on: it serves every
                           later compose) */
} lam_compose_opts;

typedef struct lam_compose_stats {
  /* compose_ms: the levels' product (a weighted last level is weighted
   * inside deform and counts there, but for its first rebuild); deform_ms: the field with its
   * divergence terms; divergence_ms: their sum per vertex */
  double compose_ms, deform_ms, divergence_ms, solve_ms, factor_ms;
  double residual;
  int32_t flipped;      /* triangles with det K < 0 (beyond rounding: a collapsed one
                           is not) met in polar decompositions */
} lam_compose_stats;

/* Rebuilds the surface of the selected levels on the (possibly deformed)
 * base: compose -> deform -> divergence -> one 3-column solve with the
 * factor the stack holds (made at the first call). X is #V by 3. opts and
 * stats may be NULL. A weighted level keeps its polar decomposition (q, S,
 * 104 bytes per triangle) for later composes until its transforms change;
 * the last level of a rebuild keeps it from its second weighted rebuild on
 * (the first weights it straight from its transforms, faster; a stack
 * rebuilt once never needs the cache). */
int lam_stack_compose(lam_ctx *ctx, lam_stack *s, const lam_compose_opts *opts,
                      double *X, lam_compose_stats *stats);

/* Unsupervised global decomposition by implicit curvature flow
 * (M + tL) X' = M X, t = t_rel * (mean edge length of the component)^2,
 * `passes` times: base = the last smoothed surface, one level per pass
 * (DESIGN §6 numbering). Boundary vertices stay fixed. */
int lam_decompose_implicit(lam_ctx *ctx, lam_stack **out, const lam_mesh *m,
                           int passes, double t_rel);
/* Base-first decomposition: a stack on `base` with one level base -> detail
 * (same connectivity, else LAM_EMISMATCH). */
int lam_encode_base_first(lam_ctx *ctx, lam_stack **out, const lam_mesh *base,
                          const lam_mesh *detail);

/* ------------------------------------------------------------------------ */
/* Stack files (io/stack_h5.c, layout in io/FORMAT.md)                       */
/* ------------------------------------------------------------------------ */

typedef struct lam_stack_write_opts {
  int f32;              /* store K and weights as float32 (error stated in
                           io/FORMAT.md); default 0 = float64 */
  int deflate;          /* 0-9, default 4 */
} lam_stack_write_opts;

/* Writes a stack atomically (temp file in the same folder, fsync, rename):
 * a failure or a kill leaves any previous file intact. opts may be NULL.
 * LAM_OK, LAM_EIO, LAM_EINVAL (deflate outside 0-9, a value too large for
 * float32), LAM_ENOMEM. */
int lam_stack_write(lam_ctx *ctx, const lam_stack *s, const char *path,
                    const lam_stack_write_opts *opts);
/* Reads and validates a stack file (version, shapes, ranges, checksums):
 * LAM_EIO, LAM_EFORMAT (foreign or corrupt file, message says what),
 * LAM_EUNSUPPORTED (newer version), LAM_ENOMEM; LAM_WDEGENERATE passed on
 * from rebuilding the domain (as lam_stack_new). */
int lam_stack_read(lam_ctx *ctx, lam_stack **out, const char *path);
/* The level count and base face count of a stack file, from its header
 * alone (the datasets are not read, hence not verified): what a job plans
 * with. Errors as lam_stack_read's for a foreign or damaged header. */
int lam_stack_peek(lam_ctx *ctx, const char *path, int32_t *nlevels, int64_t *nfaces);
/* 1 when s was read from a file that stores K or weights as float32 (an
 * edit writing it back should keep that unless asked otherwise). */
int lam_stack_read_f32(const lam_stack *s);
/* Writes a surface (#V by 3 positions on the stack's connectivity) as a
 * ParaView-readable VTKHDF file (io/FORMAT.md says which layout and why);
 * the path must end in .hdf (what ParaView 5.11 accepts). LAM_OK, LAM_EIO,
 * LAM_EUNSUPPORTED, LAM_EINDEX, LAM_ENOMEM. */
int lam_vtkhdf_write(lam_ctx *ctx, const lam_mesh *m, const char *path);
/* For programs: HDF5 skips its own clean-up at process exit. After a
 * corrupt file (or a write that failed on a full disk) HDF5 1.10 keeps
 * metadata-cache entries it cannot evict, and that clean-up then prints
 * "infinite loop closing library" or crashes; lamina closes every HDF5
 * object it opens before it returns, so nothing is lost. Call before any
 * other lamina call (the CLI does, first thing). */
void lam_h5_skip_exit_cleanup(void);
/* For a program's SIGINT/SIGTERM handler (async-signal-safe): removes the
 * temporary files of the atomic writes in flight; their targets stay as
 * they were. */
void lam_atomic_remove_temps(void);

/* ------------------------------------------------------------------------ */
/* Smoothers and decomposition recipes (engine/smooth.c, DESIGN.md §6)       */
/* ------------------------------------------------------------------------ */

/* Every smoother maps positions X (#V by 3, the mesh's connectivity) to
 * smoothed positions. Length scales (t, sigma) are in units of the mean edge
 * length of each connected component on the current surface. A region
 * limits the work: only vertices whose every triangle is inside the region
 * (centroid test on the mesh given, falloff ignored) and that are not on the
 * mesh boundary move; the region's boundary is fixed, or smoothed along its
 * curve when bdy = 1. Without a region the mesh boundary plays that part. */
typedef enum lam_smoother {
  LAM_SMOOTH_IMPLICIT = 0,  /* backward-Euler curvature flow (M + tL) X' = M X,
                               lumped barycentric mass (Desbrun et al. 1999) */
  LAM_SMOOTH_POISSON,       /* two-step (Yu et al. 2004): face normals filtered
                               by a Gaussian of radius sigma (optionally
                               bilateral in normal space, sigma_n), each
                               triangle's gradient rotated onto its filtered
                               normal by the minimal rotation, positions
                               rebuilt with the Poisson operator of the
                               current surface */
  LAM_SMOOTH_TAUBIN,        /* lambda|mu umbrella steps (Taubin 1995), no
                               shrinkage */
  LAM_SMOOTH_BILATERAL,     /* feature-preserving: face normals filtered
                               bilaterally (spatial sigma, normal-space
                               sigma_n), then 10 vertex updates per
                               iteration fitting each vertex to its
                               triangles' filtered planes (Zheng et al.
                               2011, Sun et al. 2007); for CAD parts */
  LAM_SMOOTH_MEMBRANE,      /* harmonic surface L X = 0, fixed vertices as
                               boundary values (one solve) */
  LAM_SMOOTH_THINPLATE      /* bi-Laplacian L M^-1 L X = 0 (M: mixed Voronoi
                               mass; reproduces quadratics), fixed vertices
                               and the first ring inside the mesh boundary
                               as boundary values (one solve) */
} lam_smoother;

/* Largest smoothing time step t and sigma (mean-edge units) accepted:
 * beyond, the implicit system is numerically singular. Smallest: below, a
 * step moves the surface by less than rounding (and sigma's spatial hash
 * would need more cells than fit). */
#define LAM_SMOOTH_T_MAX 1e4
#define LAM_SMOOTH_T_MIN 1e-9

typedef struct lam_smooth_opts {
  lam_smoother kind;
  int iterations;       /* passes (implicit 1, poisson 1, taubin 10,
                           bilateral 3; membrane / thinplate: 1 only) */
  double t;             /* implicit: time step, mean-edge^2 units (1.0) */
  double sigma;         /* poisson, bilateral: spatial sigma of the normal
                           filter, mean-edge units (1.0; the paper's Table 1
                           uses 1, 3, 6); the support is 2 sigma */
  double sigma_n;       /* poisson, bilateral: normal-space sigma, |n_S -
                           n_T| units (poisson 0 = off, a plain Gaussian;
                           bilateral 0.35) */
  double lambda, mu;    /* taubin: 0.5 and -0.51 (mu < -lambda < 0; pass band
                           k < 1/lambda + 1/mu = 0.04: a sphere grows by
                           less than 0.1% in radius over 10 steps) */
  int bdy;              /* 0: boundary vertices fixed (default); 1: smoothed
                           along the boundary curve (1D lambda|mu steps
                           0.5|-0.51 per iteration; vertices where curves
                           meet stay fixed) */
  const lam_region *region; /* NULL = the whole mesh (lent) */
} lam_smooth_opts;

/* Fills *o with the defaults of smoother `kind`. */
void lam_smooth_opts_default(lam_smooth_opts *o, lam_smoother kind);
/* Static name of a smoother ("poisson"); "?" when unknown. */
const char *lam_smoother_name(lam_smoother kind);

/* Smooths m's positions into Y (#V by 3; may be m->V). moved (nullable, #V
 * bytes) receives 1 for the vertices the smoother may move. Membrane and
 * thinplate refuse (LAM_EINVAL) a connected component without a fixed
 * vertex (a closed mesh without region): its harmonic surface would
 * collapse to a point. Returns LAM_OK, LAM_WDEGENERATE (triangles dropped
 * on an intermediate surface), LAM_EINVAL, LAM_ESOLVER, LAM_ENOMEM,
 * LAM_ECL, or the domain's errors. */
int lam_smooth(lam_ctx *ctx, const lam_mesh *m, const lam_smooth_opts *o, double *Y,
               uint8_t *moved);

/* One step of a decomposition: a smoother, or (base != NULL) a given
 * compatible mesh taken as the next surface (base-first decomposition as a
 * step). */
typedef struct lam_decompose_step {
  lam_smooth_opts smooth; /* ignored for a base step */
  const lam_mesh *base;   /* lent; same connectivity as the input
                             (else LAM_EMISMATCH) */
  const char *name;       /* level name (NULL: "<smoother> <step>") */
} lam_decompose_step;

/* Decomposition by a list of steps (DESIGN §6): Y0 = m, Yp = step_p(Y(p-1)),
 * base S_0 = Yk, level i maps Y(k-i) -> Y(k-i-1) (level 0 comes from the
 * last step, level k-1 from the first). Regions are evaluated on the input
 * m. The level of a region step carries per-triangle weights: the region's
 * (1 inside, 0 outside, smooth over its falloff band), and 1 on every
 * triangle a moved vertex touches, so a full composition still gives back
 * the input exactly; such a level is stored sparse. Returns as lam_smooth
 * and lam_stack_new; LAM_EINVAL for nsteps outside [1, 64] or a region
 * step with no vertex that can move (a region off the mesh);
 * LAM_EMISMATCH / LAM_ENONFINITE for a base step's mesh. */
int lam_decompose(lam_ctx *ctx, lam_stack **out, const lam_mesh *m,
                  const lam_decompose_step *steps, int nsteps);

/* ------------------------------------------------------------------------ */
/* Deforming the base (engine/deform.c, DESIGN.md §5)                        */
/* ------------------------------------------------------------------------ */

/* Global warps along an axis, for batch experiments (positions in place of
 * a handle set-up). The axis runs through the bounding-box centre of X;
 * t in [0,1] is the position along it between the box's two ends. */
typedef enum lam_warp_kind {
  LAM_WARP_TAPER = 0,   /* scale across the axis from a0 (t=0) to a1 (t=1) */
  LAM_WARP_TWIST,       /* rotate about the axis from a0 to a1 radians */
  LAM_WARP_BEND         /* bend the axis into a circular arc of total angle
                           a0 radians, towards axis (axis+1)%3 */
} lam_warp_kind;
/* Details (engine/deform.c): the axis keeps the box centre fixed. Taper
 * scales the offsets from the axis by a0 + (a1-a0) t, the axis coordinate
 * unchanged. Twist rotates right-handed about the axis by a0 + (a1-a0) t.
 * Bend is exact-arc: the axis segment through the centre becomes an arc of
 * radius R = L/a0 (L the box's extent along the axis) tangent to the axis at
 * the centre, with its length L kept; a point at height h towards the bend
 * lands on the circle of radius R - h (cross-sections stay planar and
 * normal to the arc); a1 is ignored; a0 = 0 is the identity. */

typedef struct lam_warp {
  lam_warp_kind kind;
  int axis;             /* 0 x, 1 y, 2 z */
  double a0, a1;
} lam_warp;

/* Y = warp(X), both #V by 3 (may alias). LAM_EINVAL for a bad warp (kind,
 * axis, non-finite a0/a1) or when X has no extent along the axis. */
int lam_warp_apply(lam_ctx *ctx, const lam_warp *w, int32_t nv, const double *X, double *Y);
/* Y = A X + b for A = M[0..2,0..2], b = M[0..2,3] (3x4 row-major); X and Y
 * (#V by 3) may alias. */
void lam_affine_apply(const double M[12], int32_t nv, const double *X, double *Y);

typedef enum lam_handle_method {
  LAM_HANDLE_HARMONIC = 0,  /* L d = 0 on the free vertices */
  LAM_HANDLE_BIHARMONIC     /* L M^-1 L d = 0 (thin plate) */
} lam_handle_method;

/* Handle-based deformation of a mesh: handle vertices move by an affine map,
 * fixed vertices stay, the rest follows by a harmonic or bi-harmonic
 * displacement field. The factorization is made once per set-up and serves
 * every transform applied to it. */
typedef struct lam_handle_deformer lam_handle_deformer;

/* handle and fixed are #V flags (disjoint; at least one handle vertex;
 * fixed may be NULL = none). The mesh is copied (m may be freed
 * afterwards). The unknowns are displacements d = X - P of the free
 * vertices: A_ff d_f = -A_fc d_c with A = L (harmonic) or A = L M^-1 L
 * (bi-harmonic, M the lumped mass: the standard constrained form, the
 * mesh boundary left free with natural conditions, no extra ring fixed).
 * Vertices of a connected component holding no handle or fixed vertex, and
 * vertices on no kept triangle, are held where they are (counted in
 * lam_handle_deformer_info.held) so every system is well posed. The domain
 * (degenerate triangles dropped, as lam_domain_new) and the factorization
 * are made here. Returns LAM_OK, LAM_WDEGENERATE (usable), LAM_EINVAL
 * (empty handle, overlapping sets, unknown method), LAM_ESOLVER (CHOLMOD
 * failure, not positive definite included), LAM_ENOMEM, or lam_domain_new's
 * errors on the mesh. */
int lam_handle_deformer_new(lam_ctx *ctx, lam_handle_deformer **out, const lam_mesh *m,
                            const uint8_t *handle, const uint8_t *fixed,
                            lam_handle_method method);
/* The same on a domain the caller already has (for example the one its
 * regions were selected on): no second domain is built. d is only read. */
int lam_handle_deformer_new_on(lam_ctx *ctx, lam_handle_deformer **out, const lam_domain *d,
                               const uint8_t *handle, const uint8_t *fixed,
                               lam_handle_method method);
void lam_handle_deformer_free(lam_handle_deformer *h);
/* X (#V by 3): the deformed positions for handle transform M (3x4, as
 * lam_affine_apply): handle vertices are exactly M applied to their rest
 * positions, fixed and held vertices exactly at rest, the free ones a
 * 3-column back-substitution (checked by its residual). LAM_OK, LAM_EINVAL
 * (non-finite M), LAM_ESOLVER (residual rejected), LAM_ENOMEM. */
int lam_handle_deformer_apply(lam_ctx *ctx, lam_handle_deformer *h, const double M[12],
                              double *X);

typedef struct lam_handle_deformer_info {
  lam_handle_method method;
  int32_t handle, fixed;  /* vertices flagged */
  int32_t held;           /* free vertices held at rest (see _new) */
  int64_t n_free;         /* unknowns per column */
  int64_t nnz_A;          /* entries of A_ff factorized (upper triangle) */
  double factor_ms;       /* _new: domain, assembly, analysis, factorization */
  double solve_ms;        /* the last _apply */
  double residual;        /* the last _apply: ||A_ff d_f - rhs|| / ||rhs|| */
} lam_handle_deformer_info;

void lam_handle_deformer_get_info(const lam_handle_deformer *h, lam_handle_deformer_info *info);

/* ------------------------------------------------------------------------ */
/* Displacement baseline and quality metrics (engine/baseline.c,            */
/* engine/metrics.c, DESIGN.md §8)                                           */
/* ------------------------------------------------------------------------ */

/* Displacement baseline (DESIGN §8): the standard multiresolution encoding
 * the paper compares against. Each detail vertex is stored as its offset
 * from the base vertex in the base's local VERTEX frame F_v = [t1, t2, n]:
 *   n  = area-weighted vertex normal (sum of the incident triangles' cross
 *        products, normalized),
 *   t1 = the projection onto the plane of n of the edge from v to its
 *        reference neighbour u(v), normalized; u(v) is chosen once, at
 *        encoding, as the far end of the first incident edge (corners in
 *        increasing face order, edge to the next corner, then the previous)
 *        whose projection keeps at least 1e-3 of its length, and the same
 *        u(v) serves every apply (so frames follow the deformation
 *        continuously),
 *   t2 = n x t1.
 * Full: c_v = F_v^T (detail_v - base_v); apply: x_v = p'_v + F'_v c_v with
 * F' recomputed on the deformed base P'. Normal-only: the scalar height
 * h_v = n . (detail_v - base_v); apply: x_v = p'_v + h_v n'_v.
 * A vertex whose frame cannot be built (on no triangle of nonzero area, or
 * every incident edge parallel to n) uses the world axes as its frame on
 * that surface (not rigid-motion equivariant there); such vertices are
 * counted. Per-vertex work: plain C with OpenMP (no kernel). */
typedef enum lam_disp_kind {
  LAM_DISP_FULL = 0,    /* 3 coordinates per vertex in the vertex frame */
  LAM_DISP_NORMAL       /* one height per vertex along the vertex normal */
} lam_disp_kind;

typedef struct lam_displacement lam_displacement;

/* Encodes detail (#V by 3, the connectivity of base) over base (copied:
 * connectivity and reference neighbours; both may be freed afterwards).
 * *nfallback (nullable) receives the count of vertices whose base frame
 * fell back to the world axes. Returns LAM_OK, LAM_EINVAL (bad kind, NULL),
 * LAM_EEMPTY, LAM_EINDEX, LAM_ENONFINITE (base or detail), LAM_ENOMEM. */
int lam_displacement_encode(lam_ctx *ctx, lam_displacement **out, const lam_mesh *base,
                            const double *detail, lam_disp_kind kind,
                            int32_t *nfallback);
void lam_displacement_free(lam_displacement *d);

/* X (#V by 3) = the displacements re-applied on the deformed base P' (#V by
 * 3, the encoded connectivity; P' = the encoded base gives back the detail
 * to rounding for LAM_DISP_FULL). X may alias P. *nfallback (nullable):
 * vertices whose frame on P' fell back to the world axes. Returns LAM_OK,
 * LAM_EINVAL, LAM_ENONFINITE. */
int lam_displacement_apply(lam_ctx *ctx, const lam_displacement *d, const double *P,
                           double *X, int32_t *nfallback);

/* Lent views: #V, the kind, and the coefficients (#V by 3 frame
 * coordinates (t1, t2, n) for FULL; #V heights for NORMAL). */
int32_t lam_displacement_nv(const lam_displacement *d);
lam_disp_kind lam_displacement_kind(const lam_displacement *d);
const double *lam_displacement_coeffs(const lam_displacement *d);

/* Vertex frames of a surface as the baseline builds them at encoding: V #V
 * by 3 on the faces F (#F by 3); frames #V by 9 row-major with columns t1,
 * t2, n. *nfallback (nullable): world-axes frames. LAM_OK, LAM_EINDEX,
 * LAM_ENOMEM. */
int lam_vertex_frames(lam_ctx *ctx, int32_t nv, const double *V, int32_t nf,
                      const int32_t *F, double *frames, int32_t *nfallback);

/* Quality metrics (engine/metrics.c). Each compares surfaces of one
 * connectivity; `sel` arrays are optional #V (vertex) or #F (triangle) flags,
 * NULL = everything. */

/* (1) Detail preservation: vertex-wise distances |x_v - y_v| between a
 * result X and a reference Y (e.g. the detailed surface moved by the known
 * similarity of a handle), over the selected vertices, divided by the
 * bounding-box diagonal of the whole of Y.
 *   rms, max:          as they are;
 *   rms_rigid, max_rigid: after the best rigid motion of the selected part
 *                      of X onto Y (least squares, Horn's quaternion method)
 *                      -- separates a drift of the region as a whole (a
 *                      gauge effect of the Poisson solve) from detail loss. */
typedef struct lam_metric_dist {
  int32_t n;            /* vertices measured */
  double rms, max;
  double rms_rigid, max_rigid;
} lam_metric_dist;

/* X, Y #V by 3. LAM_OK, LAM_EINVAL (nothing selected), LAM_ENONFINITE. */
int lam_metric_distance(lam_ctx *ctx, int32_t nv, const double *X, const double *Y,
                        const uint8_t *vsel, lam_metric_dist *out);

/* (2) Distortion of the detail relative to the base: per triangle
 *   r_T = |J_T(X) - W_T|_F / |W_T|_F,
 * J_T the Jacobian on domain d (the undeformed base), W the target field of
 * the detail on the (deformed) base. Over kept triangles with W_T != 0 (and
 * selected): the mean weighted by the base areas A_T, and the max. r (#F,
 * nullable) receives r_T (0 elsewhere). */
typedef struct lam_metric_fit {
  int32_t n;            /* triangles measured */
  double mean, max;
} lam_metric_fit;

int lam_metric_fit_residual(lam_ctx *ctx, const lam_domain *d, const double *W,
                            const double *X, const uint8_t *fsel, lam_metric_fit *out,
                            double *r);

/* The target field of the whole detail on a deformed base (DESIGN §3, §5):
 * K = Q0^T E_detail E_base^-1 Q0 per triangle (encoded on the domain's
 * frames; a triangle degenerate in the base gets K = I, one collapsed only
 * in the detail keeps its edges, lam_stack_insert_encoded), then W as §5 builds
 * it from the deformed base P' (#V by 3; NULL = the undeformed base) in
 * deform mode `mode`. It equals the field lam_stack_compose solves for when
 * every level of a decomposition of `detail` takes part with weight 1 and
 * no mask (the product of the levels' K telescopes), so
 * lam_metric_fit_residual(W, X) is the Poisson fit residual of that
 * rebuild, and measures any other result X (a displacement baseline)
 * against the same field. W #F by 9. *ndegenerate (nullable): triangles
 * given K = I. LAM_OK, LAM_EINVAL, LAM_ENONFINITE, LAM_ENOMEM,
 * LAM_ECL. */
int lam_detail_field(lam_ctx *ctx, const lam_domain *d, const double *detail,
                     const double *P, lam_deform_mode mode, double *W,
                     int32_t *ndegenerate);

/* (3) Normal deviation: the angle in degrees between the unit normals of
 * triangle T in X and in Y (#V by 3, faces F #F by 3), over selected
 * triangles of nonzero area in both: mean weighted by Y's areas, and max.
 * LAM_OK, LAM_EINVAL, LAM_EINDEX. */
typedef struct lam_metric_normals {
  int32_t n;            /* triangles measured */
  double mean_deg, max_deg;
} lam_metric_normals;

int lam_metric_normal_deviation(lam_ctx *ctx, int32_t nv, const double *X, const double *Y,
                                int32_t nf, const int32_t *F, const uint8_t *fsel,
                                lam_metric_normals *out);

/* (4) Locally inverted triangles: count of T with n_X(T) . n_B(T) < 0 (the
 * result X against the base B it was rebuilt on, both #V by 3 on F);
 * triangles of zero area in either are not counted. flip (#F, nullable)
 * receives 1 for counted triangles. Returns the count, or LAM_EINDEX. */
int32_t lam_metric_inverted(lam_ctx *ctx, int32_t nv, const double *X, const double *B,
                            int32_t nf, const int32_t *F, uint8_t *flip);

/* (5) Self-intersections: the number of unordered pairs of triangles of X
 * (#V by 3 on F) that intersect and share no vertex index (pairs sharing a
 * vertex or an edge are skipped whatever their overlap: fold-overs across a
 * shared edge show in (4)). Triangles are closed sets: touching counts.
 * Triangles with a repeated index are skipped. The test is Moller's (1997)
 * interval overlap with 2D edge/containment tests for coplanar pairs, after
 * an exact bounding-box rejection; signed distances below 1e-12 of the
 * pair's scale count as zero. Candidate pairs come from a median-split AABB
 * tree over the triangles traversed against itself, its top levels split
 * over the context's threads (the count does not depend on them): typically
 * O(n log n + k) (bench_compare prints the growth).
 * lam_metric_self_intersections_brute tests all n(n-1)/2 pairs with the
 * same predicate (for tests: the counts must agree). Returns the count
 * (>= 0) or LAM_ENOMEM / LAM_EINDEX / LAM_ENONFINITE. Zero-area
 * triangles (|cross| <= 1e-12 longest_edge^2) intersect nothing. */
int64_t lam_metric_self_intersections(lam_ctx *ctx, int32_t nv, const double *X, int32_t nf,
                                      const int32_t *F);
int64_t lam_metric_self_intersections_brute(lam_ctx *ctx, int32_t nv, const double *X,
                                            int32_t nf, const int32_t *F);
/* The predicate itself: nonzero when the closed triangles (a0,a1,a2) and
 * (b0,b1,b2) intersect. */
int lam_tri_tri_intersect(const double a0[3], const double a1[3], const double a2[3],
                          const double b0[3], const double b1[3], const double b2[3]);

/* ------------------------------------------------------------------------ */
/* Re-targeting onto compatible targets (engine/retarget.c, DESIGN.md §7)    */
/* ------------------------------------------------------------------------ */

typedef enum lam_retarget_domain {
  LAM_RETARGET_SOURCE = 0, /* solve on the source base: one factor for all targets */
  LAM_RETARGET_TARGET      /* solve on each target's own domain (paper Eq. 12),
                              all targets sharing one symbolic analysis */
} lam_retarget_domain;

typedef struct lam_retarget_opts {
  lam_retarget_domain domain;     /* default LAM_RETARGET_SOURCE */
  const lam_solver_opts *solver;  /* NULL: defaults with reuse on (copied by
                                     lam_retarget_new; domain `source`: used
                                     only if the stack has no factor yet) */
} lam_retarget_opts;

void lam_retarget_opts_default(lam_retarget_opts *o);

/* Re-targeting of a source stack's levels onto compatible targets (same
 * connectivity as the stack's base; the target is treated as a deformation
 * of it, DESIGN §7). The stack is lent: it must outlive r, and attribute
 * changes made on it between solves (weights, masks, inversion, enabled)
 * take effect at the next solve. */
typedef struct lam_retarget lam_retarget;

/* opts may be NULL (defaults). No work is done until the first target;
 * r holds #F by 9 doubles of composite transforms between solves.
 * LAM_OK, LAM_EINVAL (NULL stack, unknown domain), LAM_ENOMEM. */
int lam_retarget_new(lam_ctx *ctx, lam_retarget **out, lam_stack *src,
                     const lam_retarget_opts *opts);
void lam_retarget_free(lam_retarget *r);

/* Sets the current target base Y (#V by 3 on the stack's connectivity;
 * copied). Domain `target`: numeric factorization on Y's own domain (the
 * symbolic analysis made for the first target is reused; a target that drops
 * other triangles than the previous one, or needs other pins, gets a fresh
 * one, counted in lam_retarget_stats). Its pins are the stack's pins at their
 * DESIGN §3 positions plus, where the target's dropped triangles split a
 * component or leave a vertex on no triangle, the target's own default pins
 * at their target positions. Domain `source`: no factorization. On an error
 * r holds no target until the next successful call. LAM_EMISMATCH /
 * LAM_ENONFINITE (message names the vertex) / LAM_ESOLVER / LAM_EINVAL (NULL
 * arguments) / LAM_ENOMEM, or LAM_WDEGENERATE (domain `target`: the target's
 * domain dropped or clamped triangles; usable). */
int lam_retarget_set_target(lam_ctx *ctx, lam_retarget *r, const double *Y);

/* Rebuilds the detailed surface on the current target: compose (opts->use,
 * opts->deform; opts->base is ignored: the target is the base; opts->solver
 * is ignored: the factor follows r's options) -> deforming factors ->
 * divergence -> one 3-column solve with the factor held. Every variant of
 * one target (weights, masks, inversions, level choice) is a solve only.
 * X is #V by 3. Domain `source` gives exactly lam_stack_compose with the
 * target as deformed base (factor_ms: the stack's factor when this call made
 * it); domain `target` adds the W J+ pull-back to deform_ms and has
 * factor_ms 0 (set_target factorizes: lam_retarget_stats). The composite
 * transforms are kept between calls (see lam_retarget_stats.composes):
 * compose_ms is 0 when they were reused. LAM_EINVAL (no target, NULL X, bad
 * opts), LAM_ESOLVER, LAM_ENOMEM, LAM_ECL. */
int lam_retarget_solve(lam_ctx *ctx, lam_retarget *r, const lam_compose_opts *opts,
                       double *X, lam_compose_stats *stats);

/* lam_retarget_set_target for a target mesh: its connectivity is checked
 * against the stack's base first (same #V, #F and face array, else
 * LAM_EMISMATCH naming the first differing count or face). */
int lam_retarget_set_target_mesh(lam_ctx *ctx, lam_retarget *r, const lam_mesh *target);

/* Counters and timings of a re-targeting object (cumulative since
 * lam_retarget_new unless marked "last"). */
typedef struct lam_retarget_stats {
  int64_t targets;        /* successful set_target calls */
  int64_t solves;         /* successful solves */
  int64_t analyses;       /* symbolic analyses made for it: domain `target`:
                             1 for the first target, +1 for each target whose
                             dropped triangles or extra pins differ from the
                             previous one's (pattern changed); domain
                             `source`: 1 if the stack's factor was made by one
                             of its solves, else 0 */
  int64_t factorizations; /* numeric factorizations (analyses included) */
  int64_t composes;       /* composite transforms computed: they do not
                             depend on the target and are kept until the
                             stack changes or another set of levels takes
                             part (so N targets with the same levels cost
                             one compose) */
  int32_t extra_pins;     /* last target (domain `target`): pins added where
                             the target's dropped triangles split a
                             component or leave a vertex on no triangle */
  int32_t dropped;        /* last target (domain `target`): triangles dropped
                             as degenerate on the target's domain */
  double domain_ms;       /* last target: the target's domain (geometry
                             kernel, assembly of its L); 0 for `source` */
  double factor_ms;       /* last target: analysis (if made) + factorization */
  double pullback_ms;     /* last solve: the W J+ kernel (domain `target`) */
} lam_retarget_stats;

void lam_retarget_get_stats(const lam_retarget *r, lam_retarget_stats *st);

#ifdef __cplusplus
}
#endif
#endif /* LAMINA_H */
