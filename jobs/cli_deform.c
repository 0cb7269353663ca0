/* cli_deform.c — `lamina deform`: deform a stack's base (jobs/deformspec.c)
 * and rebuild the detailed surface on it with the stack's levels and the
 * deforming factors of DESIGN §5. Every option is checked before the stack
 * is read; outputs are written only after every computation succeeded. */
#include "cli.h"
#include "deformspec.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char lam_deform_help[] =
    "usage: lamina deform STACK.h5 [deformation] -o OUT [--base-out BASE_OUT] [options]\n"
    "\n"
    "Deforms the base of a stack (a handle edit solved harmonically or bi-harmonically,\n"
    "and/or global affine / taper / twist / bend maps), then rebuilds the detailed surface\n"
    "on the deformed base with the stack's levels: per-triangle rotations follow the base\n"
    "and heights are scaled by the deforming factor (DESIGN §5). OUT is a mesh file (.off\n"
    ".obj .ply .stl) or, ending in .hdf, a VTKHDF file ParaView opens.\n"
    "\n"
    "options:\n"
    "  -o, --output OUT        where to write the rebuilt surface (atomically)\n"
    "  --base-out BASE_OUT     also write the deformed base (a mesh file or .hdf)\n"
    "  --deform-factor area|none|linear\n"
    "                          how heights follow the deformed base: sqrt of the area\n"
    "                          ratio (default), not rescaled, or stretched like the\n"
    "                          tangent plane\n"
    "  --levels 0,2            only these levels (default: every enabled level)\n"
    "\n";

int lam_cmd_deform(int argc, char **argv) {
  const char *cmd = "deform", *path = NULL, *out = NULL, *base_out = NULL;
  lam_deform_mode mode = LAM_DEFORM_AREA;
  int *levels = NULL, nlevels = -1, st;
  lam_cli_common c;
  lam_cli_common_init(&c);
  lam_deformspec *spec = NULL;
  lam_ctx *ctx = NULL;
  lam_stack *s = NULL;
  lam_mesh *pb = NULL, *res = NULL;
  uint8_t *use = NULL;
  char err[512];
  if (lam_deformspec_new(&spec)) {
    fprintf(stderr, "lamina %s: out of memory\n", cmd);
    return LAM_EXIT_INTERNAL;
  }
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i];
    int r = lam_cli_common_arg(cmd, &c, argc, argv, &i);
    if (r < 0) {
      st = LAM_EXIT_USAGE;
      goto cleanup;
    }
    if (r > 0) continue;
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      printf("%s%s\noptions common to computing commands:\n%s", lam_deform_help,
             lam_deformspec_help, lam_cli_common_help);
      st = LAM_EXIT_OK;
      goto cleanup;
    } else if (!strcmp(a, "-o") || !strcmp(a, "--output") || !strcmp(a, "--base-out")) {
      if (++i >= argc) {
        st = lam_cli_usage_error(cmd, "%s needs a file name", a);
        goto cleanup;
      }
      *(a[2] == 'b' ? &base_out : &out) = argv[i];
    } else if (!strcmp(a, "--deform-factor")) {
      if (++i >= argc || lam_cli_parse_deform_mode(argv[i], &mode)) {
        st = lam_cli_usage_error(cmd, "--deform-factor needs area, none or linear");
        goto cleanup;
      }
    } else if (!strcmp(a, "--levels")) {
      free(levels);
      levels = NULL;
      if (++i >= argc || lam_cli_parse_int_list(argv[i], &levels, &nlevels)) {
        st = lam_cli_usage_error(cmd, "--levels needs a list of level indices like 0,2");
        goto cleanup;
      }
    } else if (a[0] == '-' && a[1] == '-') {
      const char *v = i + 1 < argc ? argv[i + 1] : NULL;
      if (lam_deformspec_set(spec, a + 2, v, err, sizeof err)) {
        st = lam_cli_usage_error(cmd, "%s", err);
        goto cleanup;
      }
      i++;
    } else if (a[0] == '-') {
      st = lam_cli_usage_error(cmd, "unknown option '%s'", a);
      goto cleanup;
    } else if (path) {
      st = lam_cli_usage_error(cmd, "one STACK only (got '%s' and '%s')", path, a);
      goto cleanup;
    } else {
      path = a;
    }
  }
  if (!path) {
    st = lam_cli_usage_error(cmd, "missing STACK.h5");
    goto cleanup;
  }
  if (!out) {
    st = lam_cli_usage_error(cmd, "missing -o OUT");
    goto cleanup;
  }
  if (lam_cli_check_surface_out(cmd, "-o", out) ||
      (base_out && lam_cli_check_surface_out(cmd, "--base-out", base_out))) {
    st = LAM_EXIT_USAGE;
    goto cleanup;
  }
  if (base_out && lam_cli_same_file(out, base_out)) {
    st = lam_cli_usage_error(cmd, "-o and --base-out are the same file '%s'", out);
    goto cleanup;
  }
  if (lam_deformspec_check(spec, err, sizeof err)) {
    st = lam_cli_usage_error(cmd, "%s", err);
    goto cleanup;
  }

  if ((st = lam_cli_make_ctx(cmd, &c, &ctx))) goto cleanup;
  if ((st = lam_stack_read(ctx, &s, path)) < 0) {
    st = lam_cli_fail(cmd, ctx, st);
    goto cleanup;
  }
  const lam_mesh *base = lam_domain_mesh(lam_stack_domain(s));
  int nl = lam_stack_nlevels(s);
  if (nlevels >= 0 && (st = lam_cli_levels_use(cmd, path, levels, nlevels, nl, &use)))
    goto cleanup;

  /* deformed base */
  lam_deformspec_report rep;
  double t0 = lam_cli_now_ms();
  if ((st = lam_mesh_copy(ctx, &pb, base)) < 0 || (st = lam_mesh_copy(ctx, &res, base)) < 0) {
    st = lam_cli_fail(cmd, ctx, st);
    goto cleanup;
  }
  int dst = lam_deformspec_apply_report(ctx, spec, base, pb->V, &rep);
  if (dst < 0) {
    st = lam_cli_fail_file(cmd, path, ctx, dst);
    goto cleanup;
  }
  lam_cli_note(cmd, ctx, dst);
  double t_def = lam_cli_now_ms() - t0;

  /* rebuild on it */
  lam_compose_opts co = {.use = use, .base = pb->V, .deform = mode, .solver = &c.solver};
  lam_compose_stats cs;
  t0 = lam_cli_now_ms();
  if ((st = lam_stack_compose(ctx, s, &co, res->V, &cs)) < 0) {
    st = lam_cli_fail_file(cmd, path, ctx, st);
    goto cleanup;
  }
  double t_comp = lam_cli_now_ms() - t0;

  /* outputs last: the rebuilt surface, then the base (removing the first if
   * the second fails, so a failure leaves neither) */
  if ((st = lam_cli_write_surface(ctx, res, out)) < 0) {
    st = lam_cli_fail(cmd, ctx, st);
    goto cleanup;
  }
  if (base_out && (st = lam_cli_write_surface(ctx, pb, base_out)) < 0) {
    remove(out);
    st = lam_cli_fail(cmd, ctx, st);
    goto cleanup;
  }

  static const char *const modes[] = {"area", "none", "linear"};
  printf("stack: %s (%d levels)\n", path, nl);
  printf("vertices: %d  faces: %d\n", base->nv, base->nf);
  if (rep.handle.handle) {
    const lam_handle_deformer_info *h = &rep.handle;
    printf("handle: %d vertices, fixed: %d, held: %d, free: %lld (%s)\n", h->handle, h->fixed,
           h->held, (long long)h->n_free,
           h->method == LAM_HANDLE_HARMONIC ? "harmonic" : "biharmonic");
    printf("handle centroid: %.9g %.9g %.9g\n", rep.centroid[0], rep.centroid[1],
           rep.centroid[2]);
    printf("handle solve: factor %.2f ms, solve %.2f ms, residual %.3e\n", h->factor_ms,
           h->solve_ms, h->residual);
  }
  static const char *const warps[] = {"taper", "twist", "bend"};
  for (int k = 0; k < 3; k++)
    if (rep.warp_axis[k] >= 0) printf("%s axis: %c\n", warps[k], "xyz"[rep.warp_axis[k]]);
  printf("deform factor: %s\n", modes[mode]);
  printf("flipped triangles: %d\n", cs.flipped);
  printf("solver residual: %.3e\n", cs.residual);
  printf("timings (ms): base deformation %.2f, compose %.2f, deform %.2f, divergence %.2f, "
         "factor %.2f, solve %.2f, rebuild total %.2f\n",
         t_def, cs.compose_ms, cs.deform_ms, cs.divergence_ms, cs.factor_ms, cs.solve_ms, t_comp);
  printf("wrote: %s\n", out);
  if (base_out) printf("wrote: %s\n", base_out);
  st = LAM_EXIT_OK;
cleanup:
  free(levels);
  free(use);
  lam_mesh_free(pb);
  lam_mesh_free(res);
  lam_stack_free(s);
  lam_ctx_free(ctx);
  lam_deformspec_free(spec);
  return st;
}
