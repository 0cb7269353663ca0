/* deform.c — the handle deformer on real meshes: set-up (domain, assembly,
 * analysis, factorization) once per handle/fixed choice, then a 3-column
 * back-substitution per transform. Beside it, the plain Poisson factor of
 * the same mesh (lam_solver_new on L with the default pins), the anchor the
 * harmonic system should match and the bi-harmonic one (2-ring stencil)
 * exceed. Medians over --reps runs (set-up) and 5x as many applies.
 *
 * Handle: the vertices within 15 % of the diagonal of the top (max z)
 * vertex, fixed: the lowest 20 % in z; the handle is lifted by 10 % of the
 * diagonal and turned 20 degrees. Wall-clock medians, and the set-up's CPU
 * time (user + system of this process: the machine may be shared). */
#include "bench.h"
#include "engine/lamina.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

static const char *const meshes[] = {"fandisk.off", "bunny00.off", "ChineseDragon-10kv.off",
                                     "elephant.off", "armadillo.off"};

int main(int argc, char **argv) {
  bench_start(argv);
  int reps = 3;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--reps") && i + 1 < argc) reps = atoi(argv[++i]);
    else {
      fprintf(stderr, "usage: %s [--reps N]\n", argv[0]);
      return 1;
    }
  }
  if (reps < 1 || reps > 100) reps = 3;
  lam_ctx_opts co;
  lam_ctx_opts_default(&co);
  co.device = LAM_DEVICE_C; /* the domain's kernels are not what is measured */
  lam_ctx *ctx;
  if (lam_ctx_new(&ctx, &co)) return 1;
  printf("handle deformer: set-up and apply (ms, median of %d / %d), %d threads\n", reps,
         5 * reps, lam_ctx_threads(ctx));
  printf("%-24s %7s %7s %-10s %8s %10s %10s %9s %9s %10s %12s\n", "mesh", "V", "free", "method",
         "nnz/row", "setup", "setup cpu", "apply", "residual", "poisson", "setup/poiss");
  for (size_t k = 0; k < sizeof meshes / sizeof meshes[0]; k++) {
    char path[1024];
    snprintf(path, sizeof path, "%s/%s", LAM_CGAL_DATA, meshes[k]);
    lam_mesh *m = NULL;
    if (lam_mesh_read(ctx, &m, path, LAM_FMT_AUTO, NULL) < 0) {
      printf("%-24s skipped: %s\n", meshes[k], lam_errmsg(ctx));
      continue;
    }
    double lo[3], hi[3], diag = lam_mesh_bbox(m, lo, hi), top[3] = {0, 0, -INFINITY};
    for (int32_t v = 0; v < m->nv; v++)
      if (m->V[3 * v + 2] > top[2]) memcpy(top, m->V + 3 * v, sizeof top);
    size_t nv = (uint32_t)m->nv; /* readers never return negative counts */
    uint8_t *hd = calloc(nv, 1), *fx = calloc(nv, 1);
    double *X = malloc(sizeof(double) * 3 * nv), *t = malloc(sizeof(double) * 5 * (size_t)reps);
    for (int32_t v = 0; v < m->nv; v++) {
      double dx = m->V[3 * v] - top[0], dy = m->V[3 * v + 1] - top[1], dz = m->V[3 * v + 2] - top[2];
      hd[v] = sqrt(dx * dx + dy * dy + dz * dz) < 0.15 * diag;
      fx[v] = !hd[v] && m->V[3 * v + 2] < lo[2] + 0.2 * (hi[2] - lo[2]);
    }
    /* anchor: the Poisson factor of L */
    double poisson;
    {
      for (int r = 0; r < reps; r++) {
        double t0 = bench_now_ms();
        lam_domain *d = NULL;
        lam_solver *s = NULL;
        int st = lam_domain_new(ctx, &d, m, NULL);
        if (st >= 0) st = lam_solver_new(ctx, &s, d, NULL, 0, NULL);
        t[r] = bench_now_ms() - t0;
        lam_solver_free(s);
        lam_domain_free(d);
        if (st < 0) t[r] = NAN;
      }
      poisson = bench_summarize(t, reps).med;
    }
    double th = 20 * 3.14159265358979323846 / 180, c = cos(th), s = sin(th);
    double M[12] = {c, -s, 0, top[0] - c * top[0] + s * top[1], s, c, 0,
                    top[1] - s * top[0] - c * top[1], 0, 0, 1, 0.1 * diag};
    for (int meth = 0; meth < 2; meth++) {
      lam_handle_deformer_info info;
      lam_handle_deformer *h = NULL;
      int st = 0;
      for (int r = 0; r < reps && st >= 0; r++) {
        lam_handle_deformer_free(h);
        h = NULL;
        double t0 = bench_now_ms();
        st = lam_handle_deformer_new(ctx, &h, m, hd, fx, (lam_handle_method)meth);
        t[r] = bench_now_ms() - t0;
      }
      if (st < 0) {
        printf("%-24s failed: %s\n", meshes[k], lam_errmsg(ctx));
        break;
      }
      double setup = bench_summarize(t, reps).med;
      double c0 = bench_cpu_ms();
      lam_handle_deformer_free(h);
      h = NULL;
      st = lam_handle_deformer_new(ctx, &h, m, hd, fx, (lam_handle_method)meth);
      double setup_cpu = bench_cpu_ms() - c0;
      for (int r = 0; r < 5 * reps && st >= 0; r++) {
        double t0 = bench_now_ms();
        st = lam_handle_deformer_apply(ctx, h, M, X);
        t[r] = bench_now_ms() - t0;
      }
      lam_handle_deformer_get_info(h, &info);
      double apply = bench_summarize(t, 5 * reps).med;
      printf("%-24s %7d %7lld %-10s %8.1f %10.2f %10.2f %9.3f %9.1e %10.2f %12.2f\n", meshes[k],
             m->nv, (long long)info.n_free, meth ? "biharmonic" : "harmonic",
             info.n_free ? (2.0 * info.nnz_A - info.n_free) / info.n_free : 0, setup, setup_cpu, apply,
             info.residual, poisson, setup / poisson);
      lam_handle_deformer_free(h);
    }
    free(hd);
    free(fx);
    free(X);
    free(t);
    lam_mesh_free(m);
  }
  lam_ctx_free(ctx);
  return 0;
}
