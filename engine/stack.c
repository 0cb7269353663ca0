/*
 * stack.c — detail stacks: a base domain and an ordered list of levels of
 * per-triangle transforms in the base's frames (DESIGN.md §3-5), the editing
 * operations on them, and the rebuild
 *   compose -> deform -> divergence -> one 3-column back-substitution
 * with the Poisson factor the stack holds (made at the first compose and
 * reused by every later one: the domain is always the stack's base, also
 * when a deformed base P' is given, DESIGN §5). For speed the kernels cut
 * it differently: a weighted last level is weighted inside the deform
 * kernel, which writes the divergence's per-corner terms instead of the
 * field W, and the divergence is their sum per vertex (both bitwise the
 * same as the plain steps; kernels/levels.h).
 *
 * Gauge (DESIGN §3). A Poisson solve fixes translation only through pins.
 *  - Pins are the base domain's default pins (lam_domain_pins): the lowest
 *    vertex of every component after dropping degenerate triangles, every
 *    vertex on no kept triangle, and the vertices of islands pinned whole.
 *  - Reference triangle T(p) of pin p: its lowest-index kept incident
 *    triangle. A pin on no kept triangle takes the reference triangle of the
 *    nearest vertex that has one: fewest edges, then lowest vertex index, by
 *    breadth-first search over the vertex graph of ALL faces (dropped ones
 *    included). A part with no kept triangle at all (an isolated vertex, a
 *    component of degenerate faces) takes the mesh's lowest-index kept
 *    triangle.
 *  - Every level i stores one offset per pin, in the BASE frame Q0 of T(p):
 *      d_i = Q0_T^T (p in S_{i+1} - p in S_i),
 *    like K_i (recording in S_i's own frame breaks the round trip by 4e-4 to
 *    1e-2 of the diagonal). insert_identity: d = 0; insert_encoded(A, B):
 *    Q0^T (B - A); collapse: the baked factors (below) times d, summed;
 *    extract: the source's d unchanged.
 *  - Rebuild: pin p goes to its position on the current base (the stack's
 *    own or the deformed P') plus, over the levels taking part,
 *      sum_i  sigma_i a_i(T) delta_i(T) Q'_T D_T d_i,
 *    sigma_i = -1 when level i is inverted, a_i(T) its weight at T, delta_i
 *    its mask at T (0 also where its rank omits it on T), Q' = R Q0 and D
 *    from the deform kernel (s I for `area`, I for `none`, diag(U2, s) for
 *    `linear`); on the undeformed base Q' = Q0 and D = I.
 *  Hence a full composition of a decomposed stack gives back the input, a = 0
 *  gives the base, and a rigid motion (uniform scale, with `area`/`linear`)
 *  of the base moves (scales) the result the same way, all without any
 *  alignment step.
 *
 * Note (DESIGN §3): a fine level applied without the coarser ones (masks,
 * weights, --levels) is expressed in the base frame, not in its parent's,
 * which gives a small in-plane twist (median 0.1-0.4 degrees measured). This
 * is inherent in the operator algebra of the paper and is not corrected.
 *
 * Level order per triangle: a level without a rank array has the key of its
 * position in the stack; with one, rank[f] (< 0: omitted on f). On each
 * triangle the levels taking part apply in increasing key (ties: stack
 * order); later ones multiply on the left.
 */
#include "stack_priv.h"
#include "stack_ops.h"
#include "domain_priv.h"
#include "kernels/kernels.h"
#include "kernels/levels.h"

#include <math.h>
#include <stdio.h>

/* ---- small helpers -------------------------------------------------------- */

static const double ident9[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};

/* y = M x, M row-major 3x3 */
static void mat_vec(double y[3], const double M[9], const double x[3]) {
  for (int r = 0; r < 3; r++)
    y[r] = M[3 * r] * x[0] + M[3 * r + 1] * x[1] + M[3 * r + 2] * x[2];
}
/* y = M^T x */
static void mat_tvec(double y[3], const double M[9], const double x[3]) {
  for (int c = 0; c < 3; c++)
    y[c] = M[c] * x[0] + M[3 + c] * x[1] + M[6 + c] * x[2];
}

static int check_index(lam_ctx *ctx, const lam_stack *s, int j, const char *what) {
  if (!s) return LAM_ERROR(ctx, LAM_EINVAL, "stack is NULL");
  if (j < 0 || j >= s->nlev)
    return LAM_ERROR(ctx, LAM_EINVAL, "%s %d out of range (the stack has %d levels)", what, j,
                     s->nlev);
  return LAM_OK;
}

int lam__level_name_check(const char *name, char *why, size_t len) {
  size_t n = strlen(name);
  if (n >= LAM__NAME_MAX) return snprintf(why, len, "is longer than 127 bytes"), -1;
  /* names are printed in listings and reports, one per line */
  if (n == 0) return snprintf(why, len, "is empty"), -1;
  for (size_t i = 0; i < n; i++)
    if ((unsigned char)name[i] < 0x20 || name[i] == 0x7f)
      return snprintf(why, len, "has a control character (byte %zu)", i), -1;
  /* and is UTF-8 (HDF5 stores it as such; h5py decodes it) */
  for (size_t i = 0, k; i < n; i += k)
    if (!(k = (size_t)lam__utf8_len((const unsigned char *)name + i, n - i)))
      return snprintf(why, len, "is not UTF-8 (byte %zu)", i), -1;
  return 0;
}

static int copy_name(lam_ctx *ctx, char dst[LAM__NAME_MAX], const char *name) {
  char why[64];
  if (lam__level_name_check(name, why, sizeof why))
    return LAM_ERROR(ctx, LAM_EINVAL, "level name %s", why);
  memcpy(dst, name, strlen(name) + 1);
  return LAM_OK;
}

static void level_defaults(lam__level *l) {
  memset(l, 0, sizeof *l);
  l->weight = 1;
  l->enabled = 1;
}

void lam__level_drop_polar(lam__level *l) {
  free(l->polar);
  l->polar = NULL;
  l->nflip_ok = 0;
  l->weighted_once = 0;
}

void lam__level_clear(lam__level *l) {
  if (!l) return;
  lam__level_drop_polar(l);
  free(l->weights);
  free(l->mask);
  free(l->rank);
  free(l->idx);
  free(l->K);
  free(l->pin_offset);
  l->weights = NULL;
  l->mask = NULL;
  l->rank = NULL;
  l->idx = NULL;
  l->K = NULL;
  l->pin_offset = NULL;
  l->nstored = 0;
  l->sparse = 0;
}

static int dup_array(lam_ctx *ctx, void **dst, const void *src, size_t n, size_t sz,
                     const char *what) {
  *dst = NULL;
  if (!src) return LAM_OK;
  *dst = lam__alloc(ctx, n, sz, what);
  if (!*dst) return LAM_ENOMEM;
  if (n) memcpy(*dst, src, n * sz);
  return LAM_OK;
}

/* Deep copy of a level (the arrays of dst are new; dst is overwritten). */
static int level_copy(lam_ctx *ctx, const lam_stack *s, lam__level *dst, const lam__level *src) {
  int st = LAM_OK;
  size_t nf = (size_t)s->base->nf;
  *dst = *src;
  dst->weights = NULL;
  dst->mask = NULL;
  dst->rank = NULL;
  dst->idx = NULL;
  dst->K = NULL;
  dst->pin_offset = NULL;
  dst->polar = NULL;
  dst->nflip_ok = 0;
  dst->weighted_once = 0;
  LAM_TRY(st = dup_array(ctx, (void **)&dst->weights, src->weights, nf, sizeof(double),
                         "level weights"));
  LAM_TRY(st = dup_array(ctx, (void **)&dst->mask, src->mask, nf, 1, "level mask"));
  LAM_TRY(st = dup_array(ctx, (void **)&dst->rank, src->rank, nf, sizeof(int32_t), "level rank"));
  LAM_TRY(st = dup_array(ctx, (void **)&dst->idx, src->idx, (size_t)src->nstored, sizeof(int32_t),
                         "sparse level indices"));
  LAM_TRY(st = dup_array(ctx, (void **)&dst->K, src->K, (size_t)src->nstored, 9 * sizeof(double),
                         "level transforms"));
  LAM_TRY(st = dup_array(ctx, (void **)&dst->pin_offset, src->pin_offset, (size_t)s->npins,
                         3 * sizeof(double), "pin offsets"));
  return LAM_OK;
cleanup:
  lam__level_clear(dst);
  return st;
}

/* ---- construction ----------------------------------------------------------- */

int lam__stack_grow(lam_ctx *ctx, lam_stack *s) {
  if (s->nlev >= 1 << 20)
    return LAM_ERROR(ctx, LAM_EINVAL, "a stack holds at most %d levels", 1 << 20);
  if (s->nlev == s->cap) {
    int cap = s->cap ? 2 * s->cap : 4;
    lam__level *l = lam__alloc(ctx, (size_t)cap, sizeof *l, "level list");
    if (!l) return LAM_ENOMEM;
    if (s->nlev) memcpy(l, s->lev, (size_t)s->nlev * sizeof *l);
    free(s->lev);
    s->lev = l;
    s->cap = cap;
  }
  level_defaults(&s->lev[s->nlev]);
  s->version++;
  return s->nlev++;
}

/* Grows the list by one level and moves the new (default) slot to position
 * j; returns j or a negative code. */
static int insert_slot(lam_ctx *ctx, lam_stack *s, int j) {
  if (j < 0 || j > s->nlev)
    return LAM_ERROR(ctx, LAM_EINVAL, "insert position %d out of range [0, %d]", j, s->nlev);
  int k = lam__stack_grow(ctx, s);
  if (k < 0) return k;
  lam__level tmp = s->lev[k];
  memmove(s->lev + j + 1, s->lev + j, (size_t)(k - j) * sizeof *s->lev);
  s->lev[j] = tmp;
  s->version++;
  return j;
}

static void remove_slot(lam_stack *s, int j) {
  lam__level_clear(&s->lev[j]);
  memmove(s->lev + j, s->lev + j + 1, (size_t)(s->nlev - j - 1) * sizeof *s->lev);
  s->nlev--;
  s->version++;
}

/* Reference triangles of the pins (gauge rule in the banner). */
static int ref_triangles(lam_ctx *ctx, lam_stack *s) {
  int st = LAM_OK;
  const lam_domain *d = s->domain;
  const lam_topology *t = lam_domain_topology(d);
  const uint8_t *kept = lam_domain_kept(d);
  const lam_mesh *m = lam_domain_mesh(d);
  int32_t nv = m->nv, nf = m->nf;
  int32_t *own = NULL, *queue = NULL, *seen = NULL;

  int32_t first = -1;
  for (int32_t f = 0; f < nf && first < 0; f++)
    if (kept[f]) first = f;
  if (first < 0) return LAM_ERROR(ctx, LAM_EEMPTY, "the base has no kept triangle");

  own = lam__alloc(ctx, (size_t)nv, sizeof *own, "own reference triangles");
  queue = lam__alloc(ctx, (size_t)nv, sizeof *queue, "search queue");
  seen = lam__alloc(ctx, (size_t)nv, sizeof *seen, "search marks");
  if (!own || !queue || !seen) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  /* incidence lists every face (kept or not), increasing in face id */
  for (int32_t v = 0; v < nv; v++) {
    own[v] = -1;
    seen[v] = -1;
    for (int32_t i = t->vt_off[v]; i < t->vt_off[v + 1]; i++)
      if (kept[t->vt[i] / 3]) {
        own[v] = t->vt[i] / 3;
        break;
      }
  }
  for (int32_t k = 0; k < s->npins; k++) {
    int32_t p = s->pins[k];
    if (own[p] >= 0) {
      s->pin_tri[k] = own[p];
      continue;
    }
    /* breadth-first, one distance at a time; the lowest vertex index with a
     * kept triangle at the first distance that has any wins */
    int32_t head = 0, tail = 0, found = -1;
    queue[tail++] = p;
    seen[p] = k;
    while (head < tail && found < 0) {
      int32_t level_end = tail;
      for (; head < level_end; head++) {
        int32_t v = queue[head];
        for (int32_t i = t->vt_off[v]; i < t->vt_off[v + 1]; i++) {
          const int32_t *tri = m->F + 3 * (size_t)(t->vt[i] / 3);
          for (int c = 0; c < 3; c++) {
            int32_t u = tri[c];
            if (seen[u] == k) continue;
            seen[u] = k;
            queue[tail++] = u;
            if (own[u] >= 0 && (found < 0 || u < found)) found = u;
          }
        }
      }
    }
    s->pin_tri[k] = found >= 0 ? own[found] : first;
  }
cleanup:
  free(own);
  free(queue);
  free(seen);
  return st;
}

int lam__stack_init_domain(lam_ctx *ctx, lam_stack *s) {
  lam_solver_free(s->solver);
  s->solver = NULL;
  lam_domain_free(s->domain);
  s->domain = NULL;
  free(s->pins);
  free(s->pin_tri);
  s->pins = s->pin_tri = NULL;
  s->npins = 0;

  /* a warning (dropped triangles) is kept as the result: the allocations
   * below only touch the message when they fail */
  int wst = lam_domain_new(ctx, &s->domain, s->base, &s->dopts);
  if (wst < 0) return wst;
  int32_t np;
  const int32_t *pins = lam_domain_pins(s->domain, &np);
  s->pins = lam__alloc(ctx, (size_t)np, sizeof *s->pins, "stack pins");
  s->pin_tri = lam__alloc(ctx, (size_t)np, sizeof *s->pin_tri, "pin reference triangles");
  if (!s->pins || !s->pin_tri) return LAM_ENOMEM;
  memcpy(s->pins, pins, (size_t)np * sizeof *pins);
  s->npins = np;
  int st = ref_triangles(ctx, s);
  return st < 0 ? st : wst;
}

int lam_stack_new(lam_ctx *ctx, lam_stack **out, const lam_mesh *base,
                  const lam_domain_opts *dopts) {
  *out = NULL;
  if (!base) return LAM_ERROR(ctx, LAM_EINVAL, "base mesh is NULL");
  lam_stack *s = lam__calloc(ctx, 1, sizeof *s, "stack");
  if (!s) return LAM_ENOMEM;
  int st = LAM_OK;
  if (dopts)
    s->dopts = *dopts;
  else
    lam_domain_opts_default(&s->dopts);
  LAM_TRY(st = lam_mesh_copy(ctx, &s->base, base));
  LAM_TRY(st = lam__stack_init_domain(ctx, s));
  *out = s;
  return st; /* LAM_OK or the domain's warning */
cleanup:
  lam_stack_free(s);
  return st;
}

void lam_stack_free(lam_stack *s) {
  if (!s) return;
  for (int j = 0; j < s->nlev; j++)
    lam__level_clear(&s->lev[j]);
  free(s->lev);
  lam_solver_free(s->solver);
  lam_domain_free(s->domain);
  lam_mesh_free(s->base);
  free(s->pins);
  free(s->pin_tri);
  free(s->ws);
  free(s);
}

int lam_stack_read_f32(const lam_stack *s) { return s ? s->read_f32 : 0; }

int lam_stack_nlevels(const lam_stack *s) {
  return s ? s->nlev : 0;
}
const lam_domain *lam_stack_domain(const lam_stack *s) {
  return s ? s->domain : NULL;
}

int lam_stack_level_info(const lam_stack *s, int j, lam_level_info *info) {
  if (!s || j < 0 || j >= s->nlev) return LAM_EINVAL;
  const lam__level *l = &s->lev[j];
  size_t nf = (size_t)s->base->nf;
  info->name = l->name;
  info->weight = l->weight;
  info->has_weights = l->weights != NULL;
  info->inverted = l->inverted;
  info->enabled = l->enabled;
  info->has_mask = l->mask != NULL;
  info->has_rank = l->rank != NULL;
  info->sparse = l->sparse;
  info->stored = l->nstored;
  info->bytes = (size_t)l->nstored * 9 * sizeof(double) +
                (l->idx ? (size_t)l->nstored * sizeof(int32_t) : 0) +
                (l->weights ? nf * sizeof(double) : 0) + (l->mask ? nf : 0) +
                (l->rank ? nf * sizeof(int32_t) : 0) + (size_t)s->npins * 3 * sizeof(double);
  return LAM_OK;
}

/* ---- levels from transforms --------------------------------------------------- */

int lam_stack_insert_identity(lam_ctx *ctx, lam_stack *s, int j, const char *name) {
  if (!s) return LAM_ERROR(ctx, LAM_EINVAL, "stack is NULL");
  lam__level l;
  level_defaults(&l);
  int st = copy_name(ctx, l.name, name ? name : "identity");
  if (st) return st;
  /* an identity level stores nothing: sparse with no triangle */
  l.sparse = 1;
  l.pin_offset = lam__calloc(ctx, (size_t)s->npins, 3 * sizeof(double), "pin offsets");
  if (!l.pin_offset) return LAM_ENOMEM;
  if ((st = insert_slot(ctx, s, j)) < 0) {
    lam__level_clear(&l);
    return st;
  }
  s->lev[j] = l;
  return LAM_OK;
}

/* The encoded level A -> B (dense), not yet inserted; *ndeg counts the
 * triangles degenerate in A (K = I there). A B (named bname in messages)
 * of zero area everywhere else is refused: a curve or a point is no detail
 * (a wrong file, most likely), where a few collapsed triangles are
 * encoded. */
static int encode_level(lam_ctx *ctx, const lam_stack *s, const double *A, const double *B,
                        const char *bname, lam__level *l, int32_t *ndeg) {
  int st = LAM_OK;
  const lam_mesh *m = s->base;
  size_t nf = (size_t)m->nf;
  *ndeg = 0;
  for (size_t i = 0; i < 3 * (size_t)m->nv; i++)
    if (!isfinite(A[i]) || !isfinite(B[i]))
      return LAM_ERROR(ctx, LAM_ENONFINITE, "vertex %zu of the %s is not finite", i / 3,
                       isfinite(A[i]) ? bname : "source surface");
  level_defaults(l);
  l->nstored = (int64_t)nf;
  l->K = lam__alloc(ctx, nf, 9 * sizeof(double), "level transforms");
  l->pin_offset = lam__alloc(ctx, (size_t)s->npins, 3 * sizeof(double), "pin offsets");
  uint8_t *fl = lam__alloc(ctx, nf, 1, "encode flags");
  if (!l->K || !l->pin_offset || !fl) {
    free(fl);
    st = LAM_ENOMEM;
    goto cleanup;
  }
  const double *Q0 = lam_domain_frames(s->domain);
  st = lam__k_encode(ctx, m->nv, A, B, m->nf, m->F, Q0, s->dopts.degenerate_eps, l->K, fl, ndeg);
  size_t ncol = 0;
  for (size_t f = 0; f < nf; f++) ncol += (fl[f] & LAM_LV_COLLAPSED) != 0;
  free(fl);
  if (st < 0) goto cleanup;
  if (ncol > 0 && ncol == nf - (size_t)*ndeg) {
    st = LAM_ERROR(ctx, LAM_EEMPTY, "the %s has zero area everywhere (%zu triangles): nothing to "
                   "encode", bname, ncol);
    goto cleanup;
  }
  for (int32_t k = 0; k < s->npins; k++) {
    size_t p = (size_t)s->pins[k];
    double dp[3] = {B[3 * p] - A[3 * p], B[3 * p + 1] - A[3 * p + 1], B[3 * p + 2] - A[3 * p + 2]};
    mat_tvec(l->pin_offset + 3 * (size_t)k, Q0 + 9 * (size_t)s->pin_tri[k], dp);
  }
  return LAM_OK;
cleanup:
  lam__level_clear(l);
  return st;
}

/* Inserts the level A -> B at j; *ndeg as in encode_level (no warning set). */
static int insert_encoded(lam_ctx *ctx, lam_stack *s, int j, const char *name, const double *A,
                          const double *B, const char *bname, int32_t *ndeg) {
  if (!s) return LAM_ERROR(ctx, LAM_EINVAL, "stack is NULL");
  if (!A || !B) return LAM_ERROR(ctx, LAM_EINVAL, "encoded level needs two surfaces");
  if (j < 0 || j > s->nlev)
    return LAM_ERROR(ctx, LAM_EINVAL, "insert position %d out of range [0, %d]", j, s->nlev);
  lam__level l;
  int st = encode_level(ctx, s, A, B, bname, &l, ndeg);
  if (st < 0) return st;
  if ((st = copy_name(ctx, l.name, name ? name : "encoded")) < 0 ||
      (st = insert_slot(ctx, s, j)) < 0) {
    lam__level_clear(&l);
    return st;
  }
  s->lev[j] = l;
  return LAM_OK;
}

int lam_stack_insert_encoded(lam_ctx *ctx, lam_stack *s, int j, const char *name, const double *A,
                             const double *B) {
  int32_t ndeg = 0;
  int st = insert_encoded(ctx, s, j, name, A, B, "target surface", &ndeg);
  if (st < 0) return st;
  if (ndeg)
    return LAM_ERROR(ctx, LAM_WDEGENERATE,
                     "%d of %d triangles are degenerate in the source surface: their "
                     "transform is the identity",
                     (int)ndeg, (int)s->base->nf);
  return LAM_OK;
}

int lam_stack_remove(lam_ctx *ctx, lam_stack *s, int j) {
  int st = check_index(ctx, s, j, "level");
  if (st) return st;
  remove_slot(s, j);
  return LAM_OK;
}

int lam_stack_reorder(lam_ctx *ctx, lam_stack *s, const int *perm) {
  if (!s) return LAM_ERROR(ctx, LAM_EINVAL, "stack is NULL");
  if (!perm && s->nlev) return LAM_ERROR(ctx, LAM_EINVAL, "permutation is NULL");
  int st = LAM_OK;
  uint8_t *used = lam__calloc(ctx, (size_t)s->nlev, 1, "permutation marks");
  lam__level *l = lam__alloc(ctx, (size_t)s->cap, sizeof *l, "level list");
  if (!used || !l) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (int k = 0; k < s->nlev; k++) {
    if (perm[k] < 0 || perm[k] >= s->nlev || used[perm[k]]) {
      st = LAM_ERROR(ctx, LAM_EINVAL, "order entry %d is %d: not a permutation of the %d levels", k,
                     perm[k], s->nlev);
      goto cleanup;
    }
    used[perm[k]] = 1;
    l[k] = s->lev[perm[k]];
  }
  free(s->lev);
  s->lev = l;
  l = NULL;
  s->version++;
cleanup:
  free(used);
  free(l);
  return st;
}

/* ---- attributes ----------------------------------------------------------------- */

int lam_stack_set_weight(lam_ctx *ctx, lam_stack *s, int j, double a) {
  int st = check_index(ctx, s, j, "level");
  if (st) return st;
  if (!(fabs(a) <= LAM_WEIGHT_MAX))
    return LAM_ERROR(ctx, LAM_EINVAL, "weight %.15g of level %d is outside [-%g, %g]", a, j,
                     LAM_WEIGHT_MAX, LAM_WEIGHT_MAX);
  /* unchanged: keep the version, so cached compositions stay valid */
  if (s->lev[j].weight == a) return LAM_OK;
  s->lev[j].weight = a;
  s->version++;
  return LAM_OK;
}

int lam_stack_set_weights(lam_ctx *ctx, lam_stack *s, int j, const double *w) {
  int st = check_index(ctx, s, j, "level");
  if (st) return st;
  size_t nf = (size_t)s->base->nf;
  double *c = NULL;
  if (w) {
    for (size_t f = 0; f < nf; f++)
      if (!(fabs(w[f]) <= LAM_WEIGHT_MAX))
        return LAM_ERROR(ctx, LAM_EINVAL, "weight %.15g of triangle %zu (level %d) is outside "
                         "[-%g, %g]", w[f], f, j, LAM_WEIGHT_MAX, LAM_WEIGHT_MAX);
    if ((st = dup_array(ctx, (void **)&c, w, nf, sizeof *c, "level weights"))) return st;
  }
  free(s->lev[j].weights);
  s->lev[j].weights = c;
  s->version++;
  return LAM_OK;
}

int lam_stack_set_inverted(lam_ctx *ctx, lam_stack *s, int j, int on) {
  int st = check_index(ctx, s, j, "level");
  if (st) return st;
  if (s->lev[j].inverted == (on != 0)) return LAM_OK;
  s->lev[j].inverted = on != 0;
  s->version++;
  return LAM_OK;
}

int lam_stack_set_enabled(lam_ctx *ctx, lam_stack *s, int j, int on) {
  int st = check_index(ctx, s, j, "level");
  if (st) return st;
  if (s->lev[j].enabled == (on != 0)) return LAM_OK;
  s->lev[j].enabled = on != 0;
  s->version++;
  return LAM_OK;
}

int lam_stack_set_mask(lam_ctx *ctx, lam_stack *s, int j, const uint8_t *mask) {
  int st = check_index(ctx, s, j, "level");
  if (st) return st;
  size_t nf = (size_t)s->base->nf;
  uint8_t *c = NULL;
  if (mask) {
    c = lam__alloc(ctx, nf, 1, "level mask");
    if (!c) return LAM_ENOMEM;
    for (size_t f = 0; f < nf; f++)
      c[f] = mask[f] != 0;
  }
  free(s->lev[j].mask);
  s->lev[j].mask = c;
  s->version++;
  return LAM_OK;
}

int lam_stack_set_rank(lam_ctx *ctx, lam_stack *s, int j, const int32_t *rank) {
  int st = check_index(ctx, s, j, "level");
  if (st) return st;
  int32_t *c = NULL;
  if (rank &&
      (st = dup_array(ctx, (void **)&c, rank, (size_t)s->base->nf, sizeof *c, "level rank")))
    return st;
  free(s->lev[j].rank);
  s->lev[j].rank = c;
  s->version++;
  return LAM_OK;
}

int lam_stack_set_name(lam_ctx *ctx, lam_stack *s, int j, const char *name) {
  int st = check_index(ctx, s, j, "level");
  if (st) return st;
  if (!name) return LAM_ERROR(ctx, LAM_EINVAL, "name of level %d is NULL", j);
  return copy_name(ctx, s->lev[j].name, name);
}

static double max_dev_identity(const double *K) {
  double e = 0;
  for (int k = 0; k < 9; k++) {
    double x = fabs(K[k] - ident9[k]);
    if (!(x <= e)) e = x; /* NaN counts as a difference */
  }
  return e;
}

/* Dense #F by 9 copy of a level's transforms (I where a sparse level stores
 * nothing). */
static int level_dense_K(lam_ctx *ctx, const lam_stack *s, const lam__level *l, double **out) {
  size_t nf = (size_t)s->base->nf;
  double *K = lam__alloc(ctx, nf, 9 * sizeof(double), "level transforms");
  *out = K;
  if (!K) return LAM_ENOMEM;
  if (!l->sparse) {
    memcpy(K, l->K, nf * 9 * sizeof(double));
    return LAM_OK;
  }
  for (size_t f = 0; f < nf; f++)
    memcpy(K + 9 * f, ident9, sizeof ident9);
  for (int64_t i = 0; i < l->nstored; i++)
    memcpy(K + 9 * (size_t)l->idx[i], l->K + 9 * (size_t)i, 9 * sizeof(double));
  return LAM_OK;
}

/* Sets level l's storage from a dense K (taken over or freed): sparse keeps
 * the triangles with max|K - I| > tol. */
static int level_store(lam_ctx *ctx, const lam_stack *s, lam__level *l, double *K, int sparse,
                       double tol) {
  size_t nf = (size_t)s->base->nf;
  lam__level_drop_polar(l);
  free(l->idx);
  free(l->K);
  l->idx = NULL;
  l->K = NULL;
  l->nstored = 0;
  l->sparse = sparse;
  if (!sparse) {
    l->K = K;
    l->nstored = (int64_t)nf;
    return LAM_OK;
  }
  int64_t n = 0;
  for (size_t f = 0; f < nf; f++)
    n += max_dev_identity(K + 9 * f) > tol;
  l->idx = lam__alloc(ctx, (size_t)n, sizeof *l->idx, "sparse level indices");
  l->K = lam__alloc(ctx, (size_t)n, 9 * sizeof(double), "level transforms");
  if (!l->idx || !l->K) {
    free(K);
    free(l->idx);
    free(l->K);
    l->idx = NULL;
    l->K = NULL;
    /* the level is left as an identity: callers fail the whole operation */
    return LAM_ENOMEM;
  }
  for (size_t f = 0; f < nf; f++)
    if (max_dev_identity(K + 9 * f) > tol) {
      l->idx[l->nstored] = (int32_t)f;
      memcpy(l->K + 9 * (size_t)l->nstored, K + 9 * f, 9 * sizeof(double));
      l->nstored++;
    }
  free(K);
  return LAM_OK;
}

int lam_stack_set_sparse(lam_ctx *ctx, lam_stack *s, int j, int sparse, double tol) {
  int st = check_index(ctx, s, j, "level");
  if (st) return st;
  if (!(tol >= 0) || !isfinite(tol))
    return LAM_ERROR(ctx, LAM_EINVAL, "sparse tolerance %g must be finite and >= 0", tol);
  lam__level *l = &s->lev[j];
  if (!sparse && !l->sparse) return LAM_OK;
  double *K;
  if ((st = level_dense_K(ctx, s, l, &K))) return st;
  /* on failure of the sparse copy, keep the dense one: no data is lost */
  lam__level tmp = *l;
  tmp.idx = NULL;
  tmp.K = NULL;
  tmp.polar = NULL; /* still l's */
  if ((st = level_store(ctx, s, &tmp, K, sparse != 0, tol))) return st;
  lam__level_drop_polar(l);
  free(l->idx);
  free(l->K);
  l->idx = tmp.idx;
  l->K = tmp.K;
  l->nstored = tmp.nstored;
  l->sparse = tmp.sparse;
  s->version++;
  return LAM_OK;
}

/* ---- composition ------------------------------------------------------------------ */

/* Factor of level l at triangle f for pin offsets: sign, weight, mask and
 * omission by rank. */
static double level_factor(const lam__level *l, int32_t f) {
  double a = l->weights ? l->weight * l->weights[f] : l->weight;
  if (l->mask && !l->mask[f]) a = 0;
  if (l->rank && l->rank[f] < 0) a = 0;
  return l->inverted ? -a : a;
}

/* Weighting a = 1, not inverted, no per-triangle weights: K^1 = R S = K,
 * so H = delta K + (1 - delta) I needs no polar decomposition. */
static int level_unweighted(const lam__level *l) {
  return l->weight == 1 && !l->weights && !l->inverted;
}

/* The weighting of level l over its stored triangles: a_t and mask
 * gathered for a sparse level; the scalar weight times the per-triangle
 * array (enhancing an extracted level by 2 doubles it inside, keeps 0
 * outside; the kernels read a_t alone). *own: scratch to free. */
static int level_weighting(lam_ctx *ctx, const lam__level *l, lam__weight *w, void **own) {
  size_t n = (size_t)l->nstored;
  *w = (lam__weight){l->weight, l->weights, l->inverted, l->mask};
  *own = NULL;
  int gather = l->sparse && (l->weights || l->mask);
  if (!gather && !(l->weights && l->weight != 1)) return LAM_OK;
  double *a = NULL;
  uint8_t *mk = NULL;
  *own = lam__alloc(ctx, n ? n : 1, sizeof(double) + 1, "level weighting");
  if (!*own) return LAM_ENOMEM;
  if (l->weights) a = *own;
  if (l->mask && l->sparse) mk = (uint8_t *)((double *)*own + n);
  for (size_t i = 0; i < n; i++) {
    size_t f = l->sparse ? (size_t)l->idx[i] : i;
    if (a) a[i] = l->weight * l->weights[f];
    if (mk) mk[i] = l->mask[f];
  }
  if (a) w->a_t = a;
  if (mk) w->mask = mk;
  return LAM_OK;
}

/* The polar (q, S) of level l's stored transforms, from its cache (made
 * here at the first call); adds the polar flips to *nflipped. */
static int level_polar(lam_ctx *ctx, lam__level *l, const double **q, const double **S,
                       int32_t *nflipped) {
  size_t n = (size_t)l->nstored;
  if (!l->polar) {
    double *c = lam__alloc(ctx, n ? n : 1, 13 * sizeof(double), "polar cache");
    if (!c) return LAM_ENOMEM;
    int32_t nfl = 0;
    int st = lam__k_polar(ctx, (int32_t)n, l->K, c, c + 4 * n, NULL, &nfl);
    if (st) {
      free(c);
      return st;
    }
    l->polar = c;
    l->nflip = nfl;
    l->nflip_ok = 1;
  }
  *q = l->polar;
  *S = l->polar + 4 * n;
  *nflipped += l->nflip;
  return LAM_OK;
}

/* The polar flips of level l without its polar (the a = 1 path). */
static int32_t level_nflip(const lam_ctx *ctx, lam__level *l) {
  if (!l->nflip_ok) {
    l->nflip = lam__polar_nflipped((int32_t)l->nstored, l->K, ctx->threads);
    l->nflip_ok = 1;
  }
  return l->nflip;
}

/* Stored triangle i of l is triangle f of the mesh. */
static size_t level_tri(const lam__level *l, size_t i) {
  return l->sparse ? (size_t)l->idx[i] : i;
}

/* C <- H C for level l, H = delta K^a + (1 - delta) I with inversion
 * applied (I where a sparse level stores nothing), C #F by 9: the
 * weighting fused with the product, no #F by 9 H. Adds the polar flips. */
static int level_mul(lam_ctx *ctx, lam__level *l, double *C, int32_t *nflipped) {
  int st = LAM_OK;
  size_t n = (size_t)l->nstored;
  double *Cs = C;
  void *own = NULL;
  if (n == 0) return LAM_OK;
  if (l->sparse) {
    if (!(Cs = lam__alloc(ctx, n, 9 * sizeof(double), "composite (stored triangles)")))
      return LAM_ENOMEM;
    for (size_t i = 0; i < n; i++)
      memcpy(Cs + 9 * i, C + 9 * level_tri(l, i), 9 * sizeof(double));
  }
  lam__weight w;
  LAM_TRY(st = level_weighting(ctx, l, &w, &own));
  if (level_unweighted(l)) {
    const double *Kl = l->K;
    const uint8_t *ml = w.mask;
    LAM_TRY(st = lam__k_mask_mul(ctx, (int32_t)n, 1, &Kl, &ml, 0, Cs));
    *nflipped += level_nflip(ctx, l);
  } else {
    const double *q = NULL, *S = NULL;
    LAM_TRY(st = level_polar(ctx, l, &q, &S, nflipped));
    LAM_TRY(st = lam__k_weight_mul(ctx, (int32_t)n, q, S, &w, Cs));
  }
  if (l->sparse)
    for (size_t i = 0; i < n; i++)
      memcpy(C + 9 * level_tri(l, i), Cs + 9 * i, 9 * sizeof(double));
cleanup:
  if (Cs != C) free(Cs);
  free(own);
  return st;
}

/* H = delta K^a + (1 - delta) I of level l (inversion applied), #F by 9
 * (exactly I where a sparse level stores nothing): level_mul on I, H I = H
 * exactly. Adds the polar flips. (The per-triangle-order compose; stack
 * order multiplies in place.) */
static int level_H(lam_ctx *ctx, const lam_stack *s, lam__level *l, double *H,
                   int32_t *nflipped) {
  int st = lam__k_mask_mul(ctx, s->base->nf, 0, NULL, NULL, 1, H);
  return st ? st : level_mul(ctx, l, H, nflipped);
}

/* Key of level j (position in the stack) at triangle f. */
static int32_t level_key(const lam_stack *s, int j, int32_t f) {
  const lam__level *l = &s->lev[j];
  return l->rank ? l->rank[f] : (int32_t)j;
}

/* The stack's compose workspace, grown to at least n doubles. */
static double *stack_ws(lam_ctx *ctx, lam_stack *s, size_t n) {
  if (n > s->ws_len) {
    free(s->ws);
    s->ws = lam__alloc(ctx, n, sizeof(double), "weighted levels");
    s->ws_len = s->ws ? n : 0;
  }
  return s->ws;
}

/* Whether any of the levels act[0..nact) has a per-triangle order. */
static int any_ranked(const lam_stack *s, const int *act, int nact) {
  for (int k = 0; k < nact; k++)
    if (s->lev[act[k]].rank) return 1;
  return 0;
}

/* Kc = product of the levels act[0..nact) (stack indices, increasing) with
 * their attributes, in each triangle's logical order. Kc is #F by 9. */
static int compose_levels(lam_ctx *ctx, lam_stack *s, const int *act, int nact, double *Kc,
                          int32_t *nflipped) {
  int st = LAM_OK;
  int32_t nf = s->base->nf;
  double *H = NULL;
  int8_t *order = NULL;
  int ranked = any_ranked(s, act, nact);
  if (ranked && nact > 127)
    return LAM_ERROR(ctx, LAM_EINVAL,
                     "%d levels with per-triangle ranks take part; at most 127 can", nact);
  if (!ranked) {
    /* stack order on every triangle: from Kc = I, Kc <- H_k Kc level by
     * level; runs of dense a = 1 levels LAM_LV_MASK_MAX per pass (the
     * product is bound by memory traffic), the first from I directly */
    int first = 1;
    for (int k = 0; k < nact;) {
      lam__level *l = &s->lev[act[k]];
      const double *Kg[LAM_LV_MASK_MAX];
      const uint8_t *mg[LAM_LV_MASK_MAX];
      int nk = 0;
      while (k < nact && nk < LAM_LV_MASK_MAX && !(l = &s->lev[act[k]])->sparse &&
             level_unweighted(l)) {
        Kg[nk] = l->K;
        mg[nk++] = l->mask;
        *nflipped += level_nflip(ctx, l);
        k++;
      }
      if (nk) {
        st = lam__k_mask_mul(ctx, nf, nk, Kg, mg, first, Kc);
      } else {
        st = first ? lam__k_mask_mul(ctx, nf, 0, NULL, NULL, 1, Kc) : LAM_OK; /* Kc = I */
        if (!st) st = level_mul(ctx, l, Kc, nflipped);
        k++;
      }
      first = 0;
      if (st) return st;
    }
    return first ? lam__k_mask_mul(ctx, nf, 0, NULL, NULL, 1, Kc) : LAM_OK;
  }
  size_t nh;
  if (lam__mul((size_t)nact * (size_t)nf, 9, &nh))
    return LAM_ERROR(ctx, LAM_ENOMEM, "%d levels of %d triangles overflow memory", nact, (int)nf);
  H = stack_ws(ctx, s, nh ? nh : 1);
  if (!H) return LAM_ENOMEM;
  for (int k = 0; k < nact; k++)
    LAM_TRY(st = level_H(ctx, s, &s->lev[act[k]], H + 9 * (size_t)k * (size_t)nf, nflipped));
  if (ranked) {
    order = lam__alloc(ctx, (size_t)nf, (size_t)nact, "per-triangle level order");
    if (!order) {
      st = LAM_ENOMEM;
      goto cleanup;
    }
#pragma omp parallel for if (nf > 20000) num_threads(ctx->threads)
    for (int32_t f = 0; f < nf; f++) {
      int8_t *o = order + (size_t)f * (size_t)nact;
      int32_t key[127];
      int n = 0;
      /* insertion by key; equal keys keep stack order (act is increasing) */
      for (int k = 0; k < nact; k++) {
        int32_t kk = level_key(s, act[k], f);
        if (kk < 0) continue;
        int i = n++;
        while (i > 0 && key[i - 1] > kk) {
          key[i] = key[i - 1];
          o[i] = o[i - 1];
          i--;
        }
        key[i] = kk;
        o[i] = (int8_t)k;
      }
      for (int i = n; i < nact; i++)
        o[i] = -1;
    }
  }
  LAM_TRY(st = lam__k_compose(ctx, nf, nact, H, order, Kc));
cleanup:
  free(order);
  return st;
}

/* The levels taking part: opts->use, else the enabled ones (act: nlev). */
static int active_levels(const lam_stack *s, const lam_compose_opts *opts, int *act) {
  int nact = 0;
  for (int j = 0; j < s->nlev; j++)
    if (opts && opts->use ? opts->use[j] != 0 : s->lev[j].enabled) act[nact++] = j;
  return nact;
}

int lam__stack_composite(lam_ctx *ctx, lam_stack *s, const lam_compose_opts *opts, double *Kc,
                         int32_t *nflipped) {
  int *act = lam__alloc(ctx, (size_t)s->nlev + 1, sizeof *act, "active levels");
  if (!act) return LAM_ENOMEM;
  *nflipped = 0;
  int st = compose_levels(ctx, s, act, active_levels(s, opts, act), Kc, nflipped);
  free(act);
  return st;
}

int lam__stack_field(lam_ctx *ctx, lam_stack *s, const lam_compose_opts *opts,
                     const double *Kc_in, double *W, double *B, double *pos,
                     lam_compose_stats *cs) {
  int st = LAM_OK;
  const lam_mesh *m = s->base;
  const lam_domain *d = s->domain;
  int32_t nv = m->nv, nf = m->nf, np = s->npins;
  const double *P = opts && opts->base ? opts->base : m->V;
  int mode = opts ? (int)opts->deform : (int)LAM_DEFORM_AREA;
  int *act = NULL, nact = 0;
  double *Kc = NULL;
  lam__deform_level fused, *lev = NULL; /* the last level, weighted in deform */
  void *own = NULL;                     /* its weighting's scratch */
  double *sub = NULL; /* reference-triangle deform: n, Q0, grad, K, W, Qp, D */
  int32_t *subF = NULL, *slot = NULL, *uniq = NULL;
  uint8_t *flags = NULL;

  if (mode != LAM_DEFORM_AREA && mode != LAM_DEFORM_NONE && mode != LAM_DEFORM_LINEAR)
    return LAM_ERROR(ctx, LAM_EINVAL, "unknown deform mode %d", mode);
  if (P != m->V) {
    /* one parallel pass (the rebuild's cost at 1.3 M faces: ~3 ms alone),
     * the first bad vertex only when there is one */
    size_t n3 = 3 * (size_t)nv;
    int bad = 0;
    double big = 0;
#pragma omp parallel for reduction(| : bad) reduction(max : big) num_threads(ctx->threads) \
    if (n3 > 60000)
    for (size_t i = 0; i < n3; i++) {
      bad |= !isfinite(P[i]);
      big = fmax(big, fabs(P[i]));
    }
    for (size_t i = 0; bad && i < n3; i++)
      if (!isfinite(P[i]))
        return LAM_ERROR(ctx, LAM_ENONFINITE, "vertex %zu of the deformed base is not finite",
                         i / 3);
    if (big > LAM__COORD_MAX) /* the domain's range (domain_priv.h) */
      return LAM_ERROR(ctx, LAM_ENONFINITE, "the deformed base is out of range (largest "
                       "coordinate %g): lamina computes with coordinates up to %g",
                       big, LAM__COORD_MAX);
  }

  act = lam__alloc(ctx, (size_t)s->nlev + 1, sizeof *act, "active levels");
  flags = lam__alloc(ctx, (size_t)nf, 1, "deform flags");
  if (!act || !flags) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  nact = active_levels(s, opts, act);

  double t0 = lam__now_ms();
  if (!Kc_in) {
    /* a weighted last level (dense, stack order everywhere) is weighted and
     * multiplied inside the deform kernel from its cached polar: the
     * composite of the others never goes to memory twice */
    int32_t nfl = 0, ncomp = nact;
    lam__level *last = nact > 0 ? &s->lev[act[nact - 1]] : NULL;
    double *H = NULL; /* the last level weighted, without its polar kept */
    if (B && last && !any_ranked(s, act, nact) && !last->sparse && !level_unweighted(last)) {
      LAM_TRY(st = level_weighting(ctx, last, &fused.w, &own));
      ncomp--;
      if (last->polar || last->weighted_once) {
        LAM_TRY(st = level_polar(ctx, last, &fused.q, &fused.S, &nfl));
        lev = &fused;
      } else {
        /* its first weighted rebuild: H from K in one pass (polar and
         * weighting fused, 56 against 65 ns a triangle with the polar
         * kept, 82 k triangles; no 104 bytes a triangle of cache) */
        if (!(H = Kc = lam__alloc(ctx, (size_t)nf, 9 * sizeof(double), "weighted level"))) {
          st = LAM_ENOMEM;
          goto cleanup;
        }
        LAM_TRY(st = lam__k_polar_weight(ctx, nf, last->K, &fused.w, H, NULL, &nfl));
        last->weighted_once = 1;
        Kc_in = H;
      }
    }
    lam__level *one = ncomp == 1 ? &s->lev[act[0]] : NULL;
    if (!H && one && !one->sparse && !one->mask && !one->rank && level_unweighted(one)) {
      Kc_in = one->K; /* the product of one plain level is the level */
      nfl += level_nflip(ctx, one);
    } else if (ncomp > 0 || (!lev && !H)) {
      /* the others' composite C, then C <- H C when H */
      double *C = lam__alloc(ctx, (size_t)nf, 9 * sizeof(double), "composite transforms");
      if (!C) {
        st = LAM_ENOMEM;
        goto cleanup;
      }
      st = compose_levels(ctx, s, act, ncomp, C, &nfl);
      const double *Hl = H;
      const uint8_t *nomask = NULL;
      if (st >= 0 && H) st = lam__k_mask_mul(ctx, nf, 1, &Hl, &nomask, 0, C);
      free(Kc); /* H, or nothing */
      Kc = C;
      Kc_in = C;
      LAM_TRY(st);
    }
    cs->flipped += nfl;
    cs->compose_ms = lam__now_ms() - t0;
  }

  t0 = lam__now_ms();
  lam__deform_in in = {
      nv, P, nf, m->F, d->kept, lam_domain_frames(d), d->tgrad, Kc_in, mode, d->tdiv, lev};
  lam__deform_out dout = {W, NULL, NULL, flags, B};
  LAM_TRY(st = lam__k_deform(ctx, &in, &dout, NULL));
  int32_t nflip = 0, ndeg = 0, nkept = nf - d->info.dropped;
#pragma omp parallel for reduction(+ : nflip, ndeg) num_threads(ctx->threads) if (nf > 20000)
  for (int32_t f = 0; f < nf; f++) {
    nflip += (flags[f] & LAM_LV_FLIPPED) != 0;
    ndeg += (flags[f] & LAM_LV_DEGENERATE) != 0; /* kept triangles only */
  }
  cs->flipped += nflip;
  /* a base collapsed everywhere has no tangent planes to carry the detail */
  if (nkept > 0 && ndeg == nkept) {
    st = LAM_ERROR(ctx, LAM_EEMPTY, "every triangle of the deformed base has zero area (%d "
                   "triangles): there is no surface to rebuild the detail on", (int)nkept);
    goto cleanup;
  }

  /* pins: position on the current base plus the levels' offsets */
  const double *Q0 = lam_domain_frames(d);
  for (int32_t k = 0; k < np; k++)
    memcpy(pos + 3 * (size_t)k, P + 3 * (size_t)s->pins[k], 3 * sizeof(double));
  const double *Qp = NULL, *Dp = NULL; /* per pin-slot 3x3, NULL = Q0 and I */
  if (P != m->V && nact > 0) {
    /* Q' and D at the reference triangles only: the deform kernel on that
     * subset (K = I there; Q' and D do not depend on K) */
    slot = lam__alloc(ctx, (size_t)np, sizeof *slot, "pin slots");
    uniq = lam__alloc(ctx, (size_t)np, sizeof *uniq, "reference triangles");
    if (!slot || !uniq) {
      st = LAM_ENOMEM;
      goto cleanup;
    }
    /* few pins share few triangles; with many (islands) one slot per pin
     * avoids a quadratic search */
    int32_t nu = 0;
    for (int32_t k = 0; k < np; k++) {
      int32_t i = 0;
      if (np <= 64)
        while (i < nu && uniq[i] != s->pin_tri[k])
          i++;
      else
        i = nu;
      if (i == nu) uniq[nu++] = s->pin_tri[k];
      slot[k] = i;
    }
    /* Q0, tg, K, W, Q', D, and a double's room for the kept byte */
    sub = lam__alloc(ctx, (size_t)nu, (9 + 4 + 9 + 9 + 9 + 9 + 1) * sizeof(double),
                     "reference-triangle deform");
    subF = lam__alloc(ctx, (size_t)nu, 3 * sizeof *subF, "reference-triangle faces");
    if (!sub || !subF) {
      st = LAM_ENOMEM;
      goto cleanup;
    }
    double *sQ = sub, *sg = sQ + 9 * (size_t)nu;
    double *sK = sg + 4 * (size_t)nu, *sW = sK + 9 * (size_t)nu;
    double *sQp = sW + 9 * (size_t)nu, *sD = sQp + 9 * (size_t)nu;
    uint8_t *skept = (uint8_t *)(sD + 9 * (size_t)nu);
    for (int32_t i = 0; i < nu; i++) {
      size_t f = (size_t)uniq[i];
      memcpy(subF + 3 * (size_t)i, m->F + 3 * f, 3 * sizeof(int32_t));
      skept[i] = d->kept[f];
      memcpy(sQ + 9 * (size_t)i, Q0 + 9 * f, 9 * sizeof(double));
      memcpy(sg + 4 * (size_t)i, d->tgrad + 4 * f, 4 * sizeof(double));
      memcpy(sK + 9 * (size_t)i, ident9, sizeof ident9);
    }
    lam__deform_in rin = {nv, P, nu, subF, skept, sQ, sg, sK, mode, NULL, NULL};
    lam__deform_out rout = {sW, sQp, sD, NULL, NULL};
    LAM_TRY(st = lam__k_deform(ctx, &rin, &rout, NULL));
    Qp = sQp;
    Dp = sD;
  }
  for (int32_t k = 0; k < np; k++) {
    int32_t T = s->pin_tri[k];
    double acc[3] = {0, 0, 0};
    for (int q = 0; q < nact; q++) {
      const lam__level *l = &s->lev[act[q]];
      if (!l->pin_offset) continue; /* no offsets recorded: zero */
      double a = level_factor(l, T);
      const double *dd = l->pin_offset + 3 * (size_t)k;
      for (int c = 0; c < 3; c++)
        acc[c] += a * dd[c];
    }
    double y[3], z[3];
    if (Qp) {
      mat_vec(y, Dp + 9 * (size_t)slot[k], acc);
      mat_vec(z, Qp + 9 * (size_t)slot[k], y);
    } else {
      mat_vec(z, Q0 + 9 * (size_t)T, acc);
    }
    for (int c = 0; c < 3; c++)
      pos[3 * (size_t)k + c] += z[c];
  }
  cs->deform_ms = lam__now_ms() - t0;
  st = LAM_OK;

cleanup:
  free(act);
  free(Kc);
  free(own);
  free(flags);
  free(sub);
  free(subF);
  free(slot);
  free(uniq);
  return st;
}

int lam_stack_compose(lam_ctx *ctx, lam_stack *s, const lam_compose_opts *opts, double *X,
                      lam_compose_stats *stats) {
  int st = LAM_OK;
  lam_compose_stats cs = {0};
  if (!s) return LAM_ERROR(ctx, LAM_EINVAL, "stack is NULL");
  if (!X) return LAM_ERROR(ctx, LAM_EINVAL, "output array is NULL");
  double *B = lam__alloc(ctx, (size_t)s->base->nf, 9 * sizeof(double), "divergence terms");
  double *b = lam__alloc(ctx, (size_t)s->base->nv, 3 * sizeof(double), "divergence");
  double *pos = lam__alloc(ctx, (size_t)s->npins, 3 * sizeof(double), "pin positions");
  if (!B || !b || !pos) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  LAM_TRY(st = lam__stack_field(ctx, s, opts, NULL, NULL, B, pos, &cs));
  LAM_TRY(st = lam__stack_solve(ctx, s, opts ? opts->solver : NULL, B, pos, b, X, &cs));

cleanup:
  if (stats) *stats = cs;
  free(B);
  free(b);
  free(pos);
  return st;
}

int lam__check_composed(lam_ctx *ctx, size_t n3, const double *X) {
  double big = 0;
#pragma omp parallel for reduction(max : big) num_threads(ctx->threads) if (n3 > 60000)
  for (size_t i = 0; i < n3; i++)
    big = fmax(big, fabs(X[i]));
  if (big > LAM__COORD_MAX)
    return LAM_ERROR(ctx, LAM_ENONFINITE, "the composed surface is out of range (largest "
                     "coordinate %g): lamina computes with coordinates up to %g (a level's "
                     "stretch or a weight too large for it)", big, LAM__COORD_MAX);
  return LAM_OK;
}

int lam__stack_solve(lam_ctx *ctx, lam_stack *s, const lam_solver_opts *sopts, const double *B,
                     const double *pos, double *b, double *X, lam_compose_stats *cs) {
  int st = LAM_OK;
  const lam_domain *d = s->domain;
  double t0 = lam__now_ms();
  LAM_TRY(st = lam__k_corner_sum(ctx, d->mesh->nv, d->mesh->nf, d->topo->vt_off, d->topo->vt,
                                 B, b));
  cs->divergence_ms = lam__now_ms() - t0;
  /* an overflow anywhere upstream ends here: say so, not the solver */
  int bad = 0;
  size_t n3 = 3 * (size_t)d->mesh->nv;
#pragma omp parallel for reduction(| : bad) num_threads(ctx->threads) if (n3 > 60000)
  for (size_t i = 0; i < n3; i++)
    bad |= !isfinite(b[i]);
  if (bad)
    return LAM_ERROR(ctx, LAM_ENONFINITE, "the composed field is not finite (it overflowed: "
                     "a weight too large for these levels' stretch, or a deformed base too far "
                     "out of range)");
  if (!s->solver) {
    lam_solver_opts so;
    lam_solver_opts_default(&so);
    so.reuse = 1; /* the factor serves every later compose */
    if (sopts) so = *sopts;
    t0 = lam__now_ms();
    LAM_TRY(st = lam_solver_new(ctx, &s->solver, d, s->pins, s->npins, &so));
    cs->factor_ms = lam__now_ms() - t0;
  }
  t0 = lam__now_ms();
  LAM_TRY(st = lam_solver_solve(ctx, s->solver, b, pos, X, &cs->residual));
  cs->solve_ms = lam__now_ms() - t0;
  LAM_TRY(st = lam__check_composed(ctx, n3, X));
  st = LAM_OK;
cleanup:
  return st;
}

/* ---- operations on levels ------------------------------------------------------------ */

int lam_stack_collapse(lam_ctx *ctx, lam_stack *s, int j) {
  int st = check_index(ctx, s, j, "level");
  if (st) return st;
  if (j + 1 >= s->nlev)
    return LAM_ERROR(ctx, LAM_EINVAL, "level %d is the last one: nothing to collapse it with", j);
  const lam__level *l0 = &s->lev[j], *l1 = &s->lev[j + 1];
  int32_t nf = s->base->nf;
  lam__level r;
  level_defaults(&r);
  double *K = NULL;
  int act[2], nact = 0, nfl = 0;
  /* a disabled level is baked as compose treats it: the identity */
  if (l0->enabled) act[nact++] = j;
  if (l1->enabled) act[nact++] = j + 1;

  snprintf(r.name, sizeof r.name, "%.62s+%.62s", l0->name, l1->name);
  K = lam__alloc(ctx, (size_t)nf, 9 * sizeof(double), "collapsed transforms");
  r.pin_offset = lam__calloc(ctx, (size_t)s->npins, 3 * sizeof(double), "pin offsets");
  if (!K || !r.pin_offset) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  LAM_TRY(st = compose_levels(ctx, s, act, nact, K, &nfl));
  for (int32_t k = 0; k < s->npins; k++)
    for (int q = 0; q < nact; q++) {
      const lam__level *l = &s->lev[act[q]];
      if (!l->pin_offset) continue;
      double a = level_factor(l, s->pin_tri[k]);
      for (int c = 0; c < 3; c++)
        r.pin_offset[3 * (size_t)k + c] += a * l->pin_offset[3 * (size_t)k + c];
    }
  /* the baked order: the collapsed level sits where the first of the two
   * applied on each triangle (exact unless another level's key falls
   * between the two keys on that triangle) */
  if (nact && (l0->rank || l1->rank)) {
    r.rank = lam__alloc(ctx, (size_t)nf, sizeof *r.rank, "level rank");
    if (!r.rank) {
      st = LAM_ENOMEM;
      goto cleanup;
    }
    for (int32_t f = 0; f < nf; f++) {
      int32_t best = -1;
      for (int q = 0; q < nact; q++) {
        int32_t kk = level_key(s, act[q], f);
        if (kk >= 0 && (best < 0 || kk < best)) best = kk;
      }
      r.rank[f] = best;
    }
  }
  int sparse = l0->sparse && l1->sparse;
  st = level_store(ctx, s, &r, K, sparse, 0.0); /* takes K, also on failure */
  K = NULL;
  if (st) goto cleanup;
  remove_slot(s, j + 1);
  lam__level_clear(&s->lev[j]);
  s->lev[j] = r;
  return LAM_OK;
cleanup:
  free(K);
  lam__level_clear(&r);
  return st;
}

int lam_stack_extract(lam_ctx *ctx, lam_stack *s, int j, const lam_region *reg, int at,
                      const char *name) {
  int st = check_index(ctx, s, j, "source level");
  if (st) return st;
  if (!reg) return LAM_ERROR(ctx, LAM_EINVAL, "region is NULL");
  if (at < 0 || at > s->nlev)
    return LAM_ERROR(ctx, LAM_EINVAL, "insert position %d out of range [0, %d]", at, s->nlev);
  lam__level r;
  double *w = lam__alloc(ctx, (size_t)s->base->nf, sizeof *w, "region weights");
  if (!w) return LAM_ENOMEM;
  if ((st = lam_region_weights(ctx, s->domain, reg, w)) < 0) {
    free(w);
    return st;
  }
  int32_t inside = 0;
  for (int32_t f = 0; f < s->base->nf; f++)
    inside += w[f] != 0;
  if (!inside) {
    free(w);
    return LAM_ERROR(ctx, LAM_EINVAL, "the region selects no triangle of the stack's base%s: "
                     "the extracted level would be empty",
                     reg->kind == LAM_REGION_VERTICES
                         ? " (a vertex list selects the triangles with all three corners listed)"
                         : "");
  }
  if ((st = level_copy(ctx, s, &r, &s->lev[j]))) {
    free(w);
    return st;
  }
  free(r.weights);
  r.weights = w;
  r.weight = 1;
  /* stored: the region's support only (K^0 = I exactly, so the composition
   * is the same as with a full copy, for a fraction of the storage) */
  double *K = NULL;
  if ((st = level_dense_K(ctx, s, &r, &K))) {
    lam__level_clear(&r);
    return st;
  }
  for (int32_t f = 0; f < s->base->nf; f++)
    if (w[f] == 0) memcpy(K + 9 * (size_t)f, ident9, sizeof ident9);
  if ((st = level_store(ctx, s, &r, K, 1, 0.0))) {
    lam__level_clear(&r);
    return st;
  }
  if (name)
    st = copy_name(ctx, r.name, name);
  else
    snprintf(r.name, sizeof r.name, "%.100s (region)", s->lev[j].name);
  if (st < 0 || (st = insert_slot(ctx, s, at)) < 0) {
    lam__level_clear(&r);
    return st;
  }
  s->lev[at] = r;
  return LAM_OK;
}

/* ---- decompositions built on the operations ------------------------------------------ */

int lam_encode_base_first(lam_ctx *ctx, lam_stack **out, const lam_mesh *base,
                          const lam_mesh *detail) {
  *out = NULL;
  if (!base || !detail) return LAM_ERROR(ctx, LAM_EINVAL, "base or detail mesh is NULL");
  if (base->nv != detail->nv || base->nf != detail->nf)
    return LAM_ERROR(ctx, LAM_EMISMATCH,
                     "detail has %d vertices / %d faces, the base %d / %d: not compatible",
                     (int)detail->nv, (int)detail->nf, (int)base->nv, (int)base->nf);
  if (base->nf && memcmp(base->F, detail->F, 3 * sizeof(int32_t) * (size_t)base->nf)) {
    int32_t f = 0;
    while (!memcmp(base->F + 3 * (size_t)f, detail->F + 3 * (size_t)f, 3 * sizeof(int32_t)))
      f++;
    return LAM_ERROR(ctx, LAM_EMISMATCH, "face %d of the detail differs from the base's", (int)f);
  }
  lam_stack *s = NULL;
  int wst = lam_stack_new(ctx, &s, base, NULL);
  if (wst < 0) {
    char m[sizeof ctx->err_msg];
    snprintf(m, sizeof m, "%s", lam_errmsg(ctx));
    return LAM_ERROR(ctx, wst, "the base: %s", m);
  }
  int32_t ndeg = 0;
  /* ndeg counts the base's degenerate triangles, which its domain dropped
   * (the warning wst says so); collapsed detail triangles are encoded */
  int st = insert_encoded(ctx, s, 0, "base-first", base->V, detail->V, "detail", &ndeg);
  if (st < 0) {
    lam_stack_free(s);
    return st;
  }
  *out = s;
  if (ndeg && wst == LAM_OK)
    return LAM_ERROR(ctx, LAM_WDEGENERATE,
                     "%d of %d triangles are degenerate in the base: their transform is the "
                     "identity", (int)ndeg, (int)base->nf);
  return wst;
}

int lam__stack_insert_encoded_count(lam_ctx *ctx, lam_stack *s, int j, const char *name,
                                    const double *A, const double *B, int32_t *ndeg) {
  return insert_encoded(ctx, s, j, name, A, B, "finer surface", ndeg);
}
