/* deformspec.c — a deformation of a base as options describe it (contract
 * in jobs/deformspec.h; the option list is lam_deformspec_help below).
 *
 * Two parts, either or both:
 *  - a handle edit: --handle REGION moved by the handle transform (--scale,
 *    --rotate, --translate applied in that order, X' = T R S X, or one
 *    --matrix), --fixed REGION staying, the rest by engine/deform.c's handle
 *    deformer (--method, default biharmonic: smooth across the handle's
 *    border, where harmonic has a kink);
 *  - global maps (--affine, --taper, --twist, --bend), applied after the
 *    handle edit in the order they were given, each on the current shape
 *    (a warp's axis runs through the current bounding box).
 * Options are parsed and checked when set (syntax, ranges) and together in
 * lam_deformspec_check (combinations); region files are read at apply. */
#include "deformspec.h"

#include "cli.h"
#include "engine/domain_priv.h" /* LAM__COORD_MAX */

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

const char lam_deformspec_help[] =
    "deformation of the base (a handle edit, global maps, or both):\n"
    "  --handle REGION         vertices moved by the handle transform: the corners of\n"
    "                          the region's triangles. REGION: sphere:x,y,z,r |\n"
    "                          box:x0,y0,z0,x1,y1,z1 (by triangle centroid) |\n"
    "                          faces:FILE | vertices:FILE (ids, whitespace-separated)\n"
    "  --fixed REGION          vertices that stay (the handle wins where they overlap);\n"
    "                          default none: then a component holding the handle has no\n"
    "                          other constraint, and components without a handle stay\n"
    "  --translate x,y,z       handle transform: translation\n"
    "  --rotate DEG,ax,ay,az[,cx,cy,cz]\n"
    "                          rotation by DEG degrees about axis (ax,ay,az) through\n"
    "                          (cx,cy,cz) (default: the handle's centroid)\n"
    "  --scale S[,cx,cy,cz]    uniform scale S > 0 about (cx,cy,cz) (default centroid)\n"
    "                          (scale, rotate and translate combine as T R S)\n"
    "  --matrix m00,...,m23    the handle transform as 12 numbers (3x4 row-major) or 16\n"
    "                          (4x4, last row 0,0,0,1); not with the three above\n"
    "  --method harmonic|biharmonic\n"
    "                          the free vertices' displacement: L d = 0 or L M^-1 L d = 0\n"
    "                          (default biharmonic)\n"
    "  --affine m00,...,m23    a global affine map (12 or 16 numbers, as --matrix)\n"
    "  --taper A0,A1[,AXIS]    scale across the axis from A0 to A1 (> 0) along it\n"
    "  --twist DEG0,DEG1[,AXIS]  rotate about the axis from DEG0 to DEG1 degrees\n"
    "  --bend DEG[,AXIS]       bend the axis into an arc of DEG degrees (length kept),\n"
    "                          towards the next axis (x->y, y->z, z->x)\n"
    "  --axis x|y|z            the default axis of --taper/--twist/--bend (default: the\n"
    "                          longest side of the current bounding box)\n"
    "Global maps run after the handle edit, in the order given, each on the current\n"
    "shape (warps about the axis through its bounding-box centre, t = 0..1 from the low\n"
    "to the high end). Matrices must have det > 0 (no reflection or collapse).\n";

#define DS_PI 3.14159265358979323846

enum { OP_AFFINE, OP_TAPER, OP_TWIST, OP_BEND, OP_COUNT };
static const char *const op_names[OP_COUNT] = {"affine", "taper", "twist", "bend"};

struct lam_deformspec {
  /* handle edit */
  char *region[2];          /* handle, fixed: the spec text (copied) */
  int has_translate, has_rotate, has_scale, has_matrix, has_method;
  double translate[3];
  double rotate[7];         /* deg, axis, centre */
  int rotate_centre;
  double scale[4];
  int scale_centre;
  double matrix[12];
  lam_handle_method method;
  /* global maps, in the order given */
  int order[OP_COUNT], nops;
  double affine[12];
  lam_warp warp[OP_COUNT];  /* at OP_TAPER.. */
  int warp_axis[OP_COUNT];  /* -1: the default axis */
  int axis;                 /* --axis, -1: longest side */
};

static int fail(char *err, size_t errlen, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
static int fail(char *err, size_t errlen, const char *fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  if (err && errlen) vsnprintf(err, errlen, fmt, ap);
  va_end(ap);
  return -1;
}

int lam_deformspec_new(lam_deformspec **out) {
  lam_deformspec *d = calloc(1, sizeof *d);
  *out = d;
  if (!d) return LAM_ENOMEM;
  d->method = LAM_HANDLE_BIHARMONIC;
  d->axis = -1;
  return LAM_OK;
}

void lam_deformspec_free(lam_deformspec *d) {
  if (!d) return;
  free(d->region[0]);
  free(d->region[1]);
  free(d);
}

static int parse_axis(const char *s) {
  if (!s[0] || s[1]) return -1;
  return s[0] == 'x' ? 0 : s[0] == 'y' ? 1 : s[0] == 'z' ? 2 : -1;
}

/* n numbers, then an optional trailing axis letter: "a,b[,x]". */
static int parse_numbers_axis(const char *s, double *v, int n, int *axis) {
  char buf[256];
  if (strlen(s) >= sizeof buf) return -1;
  strcpy(buf, s);
  *axis = -1;
  char *c = strrchr(buf, ',');
  if (c && parse_axis(c + 1) >= 0) {
    *axis = parse_axis(c + 1);
    *c = 0;
  }
  return lam_cli_parse_doubles(buf, v, n);
}

/* 12 numbers (3x4) or 16 (4x4 with last row 0 0 0 1) with det > 0. */
/* Angles past this many degrees are a typo, and their radians lose every
 * digit of the fraction of a turn that matters. */
#define DS_MAX_DEG 1e9

static int angle_ok(const char *key, double deg, char *err, size_t errlen) {
  if (fabs(deg) <= DS_MAX_DEG) return 0;
  return fail(err, errlen, "--%s: angle %g degrees is out of range (|angle| <= %g)", key, deg,
              DS_MAX_DEG);
}

/* A translation past the coordinates the engine computes in can only move
 * the surface out of range. */
static int shift_ok(const char *key, const double *t, int n, int stride, char *err,
                    size_t errlen) {
  for (int k = 0; k < n; k++)
    if (!(fabs(t[k * stride]) <= LAM__COORD_MAX))
      return fail(err, errlen, "--%s: translation %g is beyond the coordinates lamina computes "
                  "in (up to %g)", key, t[k * stride], LAM__COORD_MAX);
  return 0;
}

static int parse_matrix(const char *key, const char *s, double M[12], char *err, size_t errlen) {
  double v[16];
  if (lam_cli_parse_doubles(s, v, 16) == 0) {
    if (v[12] != 0 || v[13] != 0 || v[14] != 0 || v[15] != 1)
      return fail(err, errlen, "--%s: the last row of a 4x4 matrix must be 0,0,0,1 (got %g,%g,%g,%g)",
                  key, v[12], v[13], v[14], v[15]);
  } else if (lam_cli_parse_doubles(s, v, 12)) {
    return fail(err, errlen, "--%s needs 12 or 16 comma-separated numbers (row-major), got '%s'",
                key, s);
  }
  double det = v[0] * (v[5] * v[10] - v[6] * v[9]) - v[1] * (v[4] * v[10] - v[6] * v[8]) +
               v[2] * (v[4] * v[9] - v[5] * v[8]);
  if (!(det > 0))
    return fail(err, errlen,
                "--%s: the linear part has determinant %g; it must be > 0 (a reflection or "
                "collapse turns triangles inside out)", key, det);
  if (!isfinite(det))
    return fail(err, errlen, "--%s: the linear part's determinant overflows (%g)", key, det);
  if (shift_ok(key, v + 3, 3, 4, err, errlen)) return -1;
  memcpy(M, v, 12 * sizeof *M);
  return 0;
}

static int add_op(lam_deformspec *d, int op, const char *key, char *err, size_t errlen) {
  for (int k = 0; k < d->nops; k++)
    if (d->order[k] == op) return fail(err, errlen, "--%s given twice", key);
  d->order[d->nops++] = op;
  return 0;
}

int lam_deformspec_set(lam_deformspec *d, const char *key, const char *value, char *err,
                       size_t errlen) {
  static const char *const keys[] = {"handle", "fixed",  "translate", "rotate",
                                      "scale",  "matrix", "method",    "affine",
                                      "taper",  "twist",  "bend",      "axis"};
  double v[7];
  int ax, known = 0;
  for (size_t k = 0; k < sizeof keys / sizeof keys[0]; k++) known |= !strcmp(key, keys[k]);
  if (!known) return fail(err, errlen, "unknown option '--%s'", key);
  if (!value) return fail(err, errlen, "--%s needs a value", key);
  if (!strcmp(key, "handle") || !strcmp(key, "fixed")) {
    int k = key[0] == 'f';
    lam_region r;
    const char *ids;
    if (d->region[k]) return fail(err, errlen, "--%s given twice", key);
    if (lam_cli_parse_region(value, &r, &ids))
      return fail(err, errlen,
                  "--%s: bad region '%s' (sphere:x,y,z,r with r >= 0, box:x0,y0,z0,x1,y1,z1 "
                  "with x0<=x1..., faces:FILE or vertices:FILE)", key, value);
    if (!(d->region[k] = strdup(value))) return fail(err, errlen, "out of memory");
  } else if (!strcmp(key, "translate")) {
    if (d->has_translate) return fail(err, errlen, "--translate given twice");
    if (lam_cli_parse_doubles(value, d->translate, 3))
      return fail(err, errlen, "--translate needs x,y,z (got '%s')", value);
    if (shift_ok(key, d->translate, 3, 1, err, errlen)) return -1;
    d->has_translate = 1;
  } else if (!strcmp(key, "rotate")) {
    if (d->has_rotate) return fail(err, errlen, "--rotate given twice");
    if (lam_cli_parse_doubles(value, v, 7) == 0) d->rotate_centre = 1;
    else if (lam_cli_parse_doubles(value, v, 4) == 0) d->rotate_centre = 0;
    else return fail(err, errlen, "--rotate needs DEG,ax,ay,az[,cx,cy,cz] (got '%s')", value);
    if (!(v[1] * v[1] + v[2] * v[2] + v[3] * v[3] > 0))
      return fail(err, errlen, "--rotate: the axis (%g,%g,%g) is zero", v[1], v[2], v[3]);
    if (angle_ok(key, v[0], err, errlen)) return -1;
    memcpy(d->rotate, v, sizeof d->rotate);
    d->has_rotate = 1;
  } else if (!strcmp(key, "scale")) {
    if (d->has_scale) return fail(err, errlen, "--scale given twice");
    if (lam_cli_parse_doubles(value, v, 4) == 0) d->scale_centre = 1;
    else if (lam_cli_parse_doubles(value, v, 1) == 0) d->scale_centre = 0;
    else return fail(err, errlen, "--scale needs S[,cx,cy,cz] (got '%s')", value);
    if (!(v[0] > 0)) return fail(err, errlen, "--scale: S = %g must be > 0", v[0]);
    memcpy(d->scale, v, sizeof d->scale);
    d->has_scale = 1;
  } else if (!strcmp(key, "matrix")) {
    if (d->has_matrix) return fail(err, errlen, "--matrix given twice");
    if (parse_matrix(key, value, d->matrix, err, errlen)) return -1;
    d->has_matrix = 1;
  } else if (!strcmp(key, "method")) {
    if (d->has_method) return fail(err, errlen, "--method given twice");
    if (!strcmp(value, "harmonic")) d->method = LAM_HANDLE_HARMONIC;
    else if (!strcmp(value, "biharmonic")) d->method = LAM_HANDLE_BIHARMONIC;
    else return fail(err, errlen, "--method needs harmonic or biharmonic (got '%s')", value);
    d->has_method = 1;
  } else if (!strcmp(key, "affine")) {
    if (parse_matrix(key, value, d->affine, err, errlen) ||
        add_op(d, OP_AFFINE, key, err, errlen))
      return -1;
  } else if (!strcmp(key, "taper")) {
    if (parse_numbers_axis(value, v, 2, &ax))
      return fail(err, errlen, "--taper needs A0,A1[,x|y|z] (got '%s')", value);
    if (!(v[0] > 0) || !(v[1] > 0))
      return fail(err, errlen, "--taper: scales %g and %g must be > 0", v[0], v[1]);
    if (add_op(d, OP_TAPER, key, err, errlen)) return -1;
    d->warp[OP_TAPER] = (lam_warp){.kind = LAM_WARP_TAPER, .axis = 0, .a0 = v[0], .a1 = v[1]};
    d->warp_axis[OP_TAPER] = ax;
  } else if (!strcmp(key, "twist")) {
    if (parse_numbers_axis(value, v, 2, &ax))
      return fail(err, errlen, "--twist needs DEG0,DEG1[,x|y|z] (got '%s')", value);
    if (angle_ok(key, v[0], err, errlen) || angle_ok(key, v[1], err, errlen)) return -1;
    if (add_op(d, OP_TWIST, key, err, errlen)) return -1;
    d->warp[OP_TWIST] = (lam_warp){.kind = LAM_WARP_TWIST, .axis = 0, .a0 = v[0] * DS_PI / 180,
                                   .a1 = v[1] * DS_PI / 180};
    d->warp_axis[OP_TWIST] = ax;
  } else if (!strcmp(key, "bend")) {
    if (parse_numbers_axis(value, v, 1, &ax))
      return fail(err, errlen, "--bend needs DEG[,x|y|z] (got '%s')", value);
    if (angle_ok(key, v[0], err, errlen)) return -1;
    if (add_op(d, OP_BEND, key, err, errlen)) return -1;
    d->warp[OP_BEND] = (lam_warp){.kind = LAM_WARP_BEND, .axis = 0, .a0 = v[0] * DS_PI / 180,
                                  .a1 = 0};
    d->warp_axis[OP_BEND] = ax;
  } else { /* axis */
    if (d->axis >= 0) return fail(err, errlen, "--axis given twice");
    if ((d->axis = parse_axis(value)) < 0)
      return fail(err, errlen, "--axis needs x, y or z (got '%s')", value);
  }
  return 0;
}

int lam_deformspec_check(const lam_deformspec *d, char *err, size_t errlen) {
  int moves = d->has_translate + d->has_rotate + d->has_scale + d->has_matrix;
  if (d->has_matrix && moves > 1)
    return fail(err, errlen, "--matrix cannot be combined with --translate, --rotate or --scale "
                             "(fold them into the matrix)");
  if (!d->region[0]) {
    if (moves)
      return fail(err, errlen, "--translate, --rotate, --scale and --matrix move a handle: "
                               "give --handle REGION");
    if (d->region[1]) return fail(err, errlen, "--fixed needs a --handle to deform against");
    if (d->has_method) return fail(err, errlen, "--method applies to a --handle edit only");
  } else if (!moves) {
    return fail(err, errlen, "--handle needs a transform: --translate, --rotate, --scale or "
                             "--matrix");
  }
  if (!d->region[0] && d->nops == 0)
    return fail(err, errlen, "nothing to deform: give --handle REGION with a transform, or "
                             "--affine, --taper, --twist or --bend");
  int warps = 0;
  for (int k = 0; k < d->nops; k++) warps += d->order[k] != OP_AFFINE;
  if (d->axis >= 0 && !warps)
    return fail(err, errlen, "--axis sets the axis of --taper, --twist or --bend: none given");
  return 0;
}

/* ---- apply -------------------------------------------------------------- */

void lam_deformspec_files(const lam_deformspec *d, void (*fn)(void *, const char *), void *arg) {
  for (int k = 0; d && k < 2; k++) {
    lam_region r;
    const char *path = NULL;
    if (d->region[k] && lam_cli_parse_region(d->region[k], &r, &path) == 0 && path) fn(arg, path);
  }
}

/* Vertex flags of a region spec: the corners of its triangles (weight > 0). */
static int region_flags(lam_ctx *ctx, const lam_domain *dom, const char *key, const char *spec,
                        uint8_t *flags) {
  const lam_mesh *m = lam_domain_mesh(dom);
  lam_region r;
  const char *path;
  int32_t *ids = NULL, n = 0;
  double *w = NULL;
  int st = LAM_OK;
  lam_cli_parse_region(spec, &r, &path); /* checked in set */
  if (path) {
    if ((st = lam_idlist_read(ctx, path, &ids, &n)) < 0) goto cleanup;
    r.ids = ids;
    r.nids = n;
    r.ids_source = path;
  }
  if (!(w = malloc(sizeof *w * ((size_t)m->nf + 1)))) {
    st = lam_ctx_seterror(ctx, LAM_ENOMEM, "out of memory for the %s region", key);
    goto cleanup;
  }
  if ((st = lam_region_weights(ctx, dom, &r, w)) < 0) {
    char msg[1024];
    snprintf(msg, sizeof msg, "%s", lam_errmsg(ctx));
    st = lam_ctx_seterror(ctx, st, "--%s %s: %s", key, spec, msg);
    goto cleanup;
  }
  int32_t count = 0;
  memset(flags, 0, (size_t)m->nv);
  for (int32_t f = 0; f < m->nf; f++)
    if (w[f] > 0)
      for (int c = 0; c < 3; c++) flags[m->F[3 * (size_t)f + c]] = 1;
  for (int32_t v = 0; v < m->nv; v++) count += flags[v];
  /* a vertex list selects the triangles with all three corners listed */
  if (count == 0 && r.kind == LAM_REGION_VERTICES)
    st = lam_ctx_seterror(ctx, LAM_EINVAL, "--%s %s: no triangle has all three corners among the "
                          "%d listed vertices, so nothing is selected", key, spec, (int)n);
  else if (count == 0)
    st = lam_ctx_seterror(ctx, LAM_EINVAL, "--%s %s selects no triangle of the mesh", key, spec);
cleanup:
  free(ids);
  free(w);
  return st;
}

/* M = T R S (about their centres, default c = the handle's centroid). */
static void handle_transform(const lam_deformspec *d, const double c[3], double M[12]) {
  if (d->has_matrix) {
    memcpy(M, d->matrix, 12 * sizeof *M);
    return;
  }
  double A[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, b[3] = {0, 0, 0};
  if (d->has_scale) {
    const double *o = d->scale_centre ? d->scale + 1 : c;
    double s = d->scale[0];
    for (int k = 0; k < 3; k++) {
      A[4 * k] = s;
      b[k] = o[k] - s * o[k];
    }
  }
  if (d->has_rotate) {
    const double *o = d->rotate_centre ? d->rotate + 4 : c;
    double n = sqrt(d->rotate[1] * d->rotate[1] + d->rotate[2] * d->rotate[2] +
                    d->rotate[3] * d->rotate[3]);
    double x = d->rotate[1] / n, y = d->rotate[2] / n, z = d->rotate[3] / n;
    double th = d->rotate[0] * DS_PI / 180, cs = cos(th), sn = sin(th), k1 = 1 - cs;
    double R[9] = {cs + x * x * k1,     x * y * k1 - z * sn, x * z * k1 + y * sn,
                   y * x * k1 + z * sn, cs + y * y * k1,     y * z * k1 - x * sn,
                   z * x * k1 - y * sn, z * y * k1 + x * sn, cs + z * z * k1};
    /* x -> R (A x + b - o) + o */
    double A2[9], b2[3];
    for (int r = 0; r < 3; r++) {
      b2[r] = o[r];
      for (int j = 0; j < 3; j++) {
        A2[3 * r + j] = R[3 * r] * A[j] + R[3 * r + 1] * A[3 + j] + R[3 * r + 2] * A[6 + j];
        b2[r] += R[3 * r + j] * (b[j] - o[j]);
      }
    }
    memcpy(A, A2, sizeof A);
    memcpy(b, b2, sizeof b);
  }
  if (d->has_translate)
    for (int k = 0; k < 3; k++) b[k] += d->translate[k];
  for (int r = 0; r < 3; r++) {
    for (int j = 0; j < 3; j++) M[4 * r + j] = A[3 * r + j];
    M[4 * r + 3] = b[r];
  }
}

static int handle_edit(lam_ctx *ctx, const lam_deformspec *d, const lam_mesh *m, double *X,
                       lam_deformspec_report *rep) {
  int st = LAM_OK, wst = LAM_OK;
  lam_domain *dom = NULL;
  lam_handle_deformer *h = NULL;
  uint8_t *hd = malloc((size_t)m->nv + 1), *fx = d->region[1] ? malloc((size_t)m->nv + 1) : NULL;
  if (!hd || (d->region[1] && !fx)) {
    st = lam_ctx_seterror(ctx, LAM_ENOMEM, "out of memory for the handle flags");
    goto cleanup;
  }
  /* a warning of the domain (degenerate triangles) is the edit's warning */
  if ((wst = lam_domain_new(ctx, &dom, m, NULL)) < 0) {
    st = wst;
    goto cleanup;
  }
  if ((st = region_flags(ctx, dom, "handle", d->region[0], hd)) < 0) goto cleanup;
  if (fx && (st = region_flags(ctx, dom, "fixed", d->region[1], fx)) < 0) goto cleanup;
  double c[3] = {0, 0, 0}, M[12];
  int32_t nh = 0;
  for (int32_t v = 0; v < m->nv; v++) {
    if (fx && hd[v]) fx[v] = 0; /* the handle wins */
    if (!hd[v]) continue;
    nh++;
    for (int k = 0; k < 3; k++) c[k] += m->V[3 * (size_t)v + k];
  }
  for (int k = 0; k < 3; k++) c[k] /= nh;
  handle_transform(d, c, M);
  if ((st = lam_handle_deformer_new_on(ctx, &h, dom, hd, fx, d->method)) < 0) goto cleanup;
  if ((st = lam_handle_deformer_apply(ctx, h, M, X)) < 0) goto cleanup;
  if (rep) {
    lam_handle_deformer_get_info(h, &rep->handle);
    memcpy(rep->centroid, c, sizeof c);
    memcpy(rep->transform, M, sizeof M);
  }
  st = wst;
cleanup:
  lam_handle_deformer_free(h);
  lam_domain_free(dom);
  free(hd);
  free(fx);
  return st;
}

int lam_deformspec_apply_report(lam_ctx *ctx, const lam_deformspec *d, const lam_mesh *m,
                                double *X, lam_deformspec_report *rep) {
  int st = LAM_OK;
  char err[256];
  if (rep) {
    memset(rep, 0, sizeof *rep);
    for (int k = 0; k < 3; k++) rep->warp_axis[k] = -1;
  }
  if (lam_deformspec_check(d, err, sizeof err)) return lam_ctx_seterror(ctx, LAM_EINVAL, "%s", err);
  memcpy(X, m->V, sizeof(double) * 3 * (size_t)m->nv);
  if (d->region[0] && (st = handle_edit(ctx, d, m, X, rep)) < 0) return st;
  for (int k = 0; k < d->nops; k++) {
    int op = d->order[k];
    if (op == OP_AFFINE) {
      lam_affine_apply(d->affine, m->nv, X, X);
      continue;
    }
    lam_warp w = d->warp[op];
    w.axis = d->warp_axis[op] >= 0 ? d->warp_axis[op] : d->axis;
    if (w.axis < 0) { /* the longest side of the current box */
      lam_mesh view = {.nv = m->nv, .nf = 0, .V = X, .F = NULL};
      double lo[3], hi[3];
      lam_mesh_bbox(&view, lo, hi);
      w.axis = 0;
      for (int a = 1; a < 3; a++)
        if (hi[a] - lo[a] > hi[w.axis] - lo[w.axis]) w.axis = a;
    }
    if (rep) rep->warp_axis[w.kind] = w.axis;
    int wst = lam_warp_apply(ctx, &w, m->nv, X, X);
    if (wst < 0) {
      char msg[1024];
      snprintf(msg, sizeof msg, "%s", lam_errmsg(ctx));
      return lam_ctx_seterror(ctx, wst, "--%s: %s", op_names[op], msg);
    }
  }
  return st;
}

int lam_deformspec_apply(lam_ctx *ctx, const lam_deformspec *d, const lam_mesh *m, double *X) {
  return lam_deformspec_apply_report(ctx, d, m, X, NULL);
}
