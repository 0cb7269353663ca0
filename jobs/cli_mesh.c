/* cli_mesh.c — `lamina info MESH` and `lamina rebuild [MESH] -o OUT`. */
#include "cli.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char lam_info_help[] =
    "usage: lamina info MESH | STACK.h5\n"
    "\n"
    "Reads MESH (.off .obj .ply .stl) and prints vertex/face/edge counts, connected\n"
    "components, boundary loops, Euler characteristic and genus, degenerate,\n"
    "duplicate and non-manifold elements (with the first locations), isolated\n"
    "vertices, the bounding box and the mean edge length.\n"
    "For a stack file (.h5): the base's counts, the pins and every level with its\n"
    "attributes (enabled, weight, inversion, mask, rank) and storage (dense/sparse,\n"
    "stored triangles, bytes).\n"
    "Exit codes: 0 ok, 1 usage, 2 bad input, 3 internal failure.\n";

int lam_cmd_info(int argc, char **argv) {
  const char *path = NULL;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
      fputs(lam_info_help, stdout);
      return LAM_EXIT_OK;
    }
    if (argv[i][0] == '-') return lam_cli_usage_error("info", "unknown option '%s'", argv[i]);
    if (path) return lam_cli_usage_error("info", "one MESH only (got '%s' and '%s')", path, argv[i]);
    path = argv[i];
  }
  if (!path) return lam_cli_usage_error("info", "missing MESH");
  size_t plen = strlen(path);
  if (plen >= 3 && !strcmp(path + plen - 3, ".h5")) return lam_cmd_stack_info(path);

  lam_ctx *ctx = NULL;
  lam_mesh *m = NULL;
  int st = lam_ctx_new(&ctx, NULL);
  if (st) return lam_cli_fail("info", ctx, st);
  lam_read_info ri;
  if ((st = lam_mesh_read(ctx, &m, path, LAM_FMT_AUTO, &ri)) < 0) goto done;
  static const char *const fmt_names[] = {"auto", "OFF", "OBJ", "PLY", "STL"};
  printf("file: %s\n", path);
  printf("format: %s%s, %zu bytes\n", fmt_names[ri.format], ri.binary ? " (binary)" : "", ri.bytes);
  if (ri.polygons)
    printf("polygons: %lld triangulated into %lld extra triangles\n",
           (long long)ri.polygons, (long long)ri.triangles_added);
  if (ri.polygons_folded)
    printf("folded polygons: %lld concave polygons kept their fan, whose triangles fold "
           "(not simple in their plane, or too many corners to clip)\n",
           (long long)ri.polygons_folded);
  if (ri.stl_welded) printf("welded corners: %lld\n", (long long)ri.stl_welded);
  lam_mesh_report rep;
  if ((st = lam_mesh_check(ctx, m, &rep)) < 0) goto done;
  lam_mesh_report_print(&rep, stdout);
done:
  if (st < 0) st = lam_cli_fail("info", ctx, st);
  else st = LAM_EXIT_OK;
  lam_mesh_free(m);
  lam_ctx_free(ctx);
  return st;
}

static const char lam_rebuild_help[] =
    "usage: lamina rebuild [MESH] [-o OUT] [options]\n"
    "\n"
    "Builds the domain of MESH (cotangent stiffness, per-triangle geometry), takes the\n"
    "gradient field of its own coordinates, solves the Poisson equation with one pin\n"
    "per connected component, and writes the rebuilt surface to OUT (.off .obj .ply\n"
    ".stl, written atomically). Prints the maximum vertex error relative to the\n"
    "bounding-box diagonal (should be ~1e-12: the identity P(grad S) = S) and the time\n"
    "of each stage. Without MESH, an embedded generated bumpy sphere is used.\n"
    "\n"
    "options:\n"
    "  -o, --output OUT        where to write the rebuilt mesh (optional)\n"
    "  --demo-level L          subdivision level of the embedded mesh (default 5)\n";

int lam_cmd_rebuild(int argc, char **argv) {
  const char *path = NULL, *out = NULL;
  int demo_level = 5;
  lam_cli_common c;
  lam_cli_common_init(&c);
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i];
    int r = lam_cli_common_arg("rebuild", &c, argc, argv, &i);
    if (r < 0) return LAM_EXIT_USAGE;
    if (r > 0) continue;
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      printf("%s%s", lam_rebuild_help, lam_cli_common_help);
      return LAM_EXIT_OK;
    } else if (!strcmp(a, "-o") || !strcmp(a, "--output")) {
      if (++i >= argc) return lam_cli_usage_error("rebuild", "%s needs a file name", a);
      out = argv[i];
    } else if (!strcmp(a, "--demo-level")) {
      long l;
      if (++i >= argc) return lam_cli_usage_error("rebuild", "--demo-level needs a value");
      if (lam_cli_parse_long(argv[i], 0, 9, &l))
        return lam_cli_usage_error("rebuild", "--demo-level must be 0..9 (got '%s')", argv[i]);
      demo_level = (int)l;
    } else if (a[0] == '-') {
      return lam_cli_usage_error("rebuild", "unknown option '%s'", a);
    } else if (path) {
      return lam_cli_usage_error("rebuild", "one MESH only (got '%s' and '%s')", path, a);
    } else {
      path = a;
    }
  }

  if (out && lam_cli_check_surface_out("rebuild", "-o", out)) return LAM_EXIT_USAGE;
  lam_ctx *ctx = NULL;
  lam_mesh *m = NULL, *x = NULL;
  lam_domain *d = NULL;
  lam_solver *s = NULL;
  double *J = NULL, *b = NULL, *pinpos = NULL;
  int st = lam_ctx_new(&ctx, &c.ctx);
  if (st) return lam_cli_fail("rebuild", ctx, st);
  double t0 = 0, t_read = 0, t_domain = 0, t_jac = 0, t_div = 0, t_build = 0;

  if (c.ctx.device == LAM_DEVICE_CL && (st = lam_ctx_cl_init(ctx, &t_build)) < 0) goto done;
  t0 = lam_cli_now_ms();
  if (path) st = lam_mesh_read(ctx, &m, path, LAM_FMT_AUTO, NULL);
  else st = lam_mesh_bumpy_sphere(ctx, &m, demo_level, 0.15);
  if (st < 0) goto done;
  t_read = lam_cli_now_ms() - t0;
  if (path) lam_cli_note_defects("rebuild", ctx, path, m);

  t0 = lam_cli_now_ms();
  int dst = lam_domain_new(ctx, &d, m, NULL);
  if ((st = dst) < 0) goto done;
  t_domain = lam_cli_now_ms() - t0;
  if (dst == LAM_WDEGENERATE) fprintf(stderr, "lamina rebuild: note: %s\n", lam_errmsg(ctx));
  lam_domain_info di;
  lam_domain_get_info(d, &di);

  if ((st = lam_solver_new(ctx, &s, d, NULL, 0, &c.solver)) < 0) goto done;
  int32_t npins;
  const int32_t *pins = lam_solver_pins(s, &npins);

  size_t nf = (size_t)m->nf, nv = (size_t)m->nv;
  J = malloc(sizeof(double) * 9 * (nf ? nf : 1));
  b = malloc(sizeof(double) * 3 * (nv ? nv : 1));
  pinpos = malloc(sizeof(double) * 3 * (npins ? (size_t)npins : 1));
  if ((st = lam_mesh_copy(ctx, &x, m)) < 0) goto done;
  if (!J || !b || !pinpos) {
    st = LAM_ENOMEM;
    fprintf(stderr, "lamina rebuild: out of memory\n");
    goto done;
  }
  for (int32_t k = 0; k < npins; k++)
    memcpy(pinpos + 3 * (size_t)k, m->V + 3 * (size_t)pins[k], 3 * sizeof(double));

  t0 = lam_cli_now_ms();
  if ((st = lam_domain_jacobian(ctx, d, m->V, J)) < 0) goto done;
  t_jac = lam_cli_now_ms() - t0;
  t0 = lam_cli_now_ms();
  if ((st = lam_domain_divergence(ctx, d, J, b)) < 0) goto done;
  t_div = lam_cli_now_ms() - t0;
  double residual = 0;
  if ((st = lam_solver_solve(ctx, s, b, pinpos, x->V, &residual)) < 0) goto done;

  double err = 0;
  for (size_t i = 0; i < nv; i++) {
    const double *p = m->V + 3 * i, *q = x->V + 3 * i;
    double e = sqrt((p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) +
                    (p[2] - q[2]) * (p[2] - q[2]));
    if (!(e <= err)) err = e;
  }
  if (out && (st = lam_mesh_write(ctx, x, out, LAM_FMT_AUTO)) < 0) goto done;

  lam_solver_stats ss;
  lam_solver_get_stats(s, &ss);
  static const char *const kinds[] = {"auto", "simplicial", "supernodal"};
  static const char *const orders[] = {"auto", "amd", "metis", "nesdis"};
  printf("mesh: %s\n", path ? path : "(embedded bumpy sphere)");
  printf("vertices: %d  faces: %d  components: %d  pins: %d\n", di.nv, di.nf, di.components, npins);
  if (di.dropped || di.clamped)
    printf("degenerate: %d triangles dropped, %d clamped\n", di.dropped, di.clamped);
  if (c.ctx.device == LAM_DEVICE_CL) printf("device: OpenCL %s\n", lam_ctx_cl_device_name(ctx));
  else printf("device: C\n");
  printf("threads: %d\n", lam_ctx_threads(ctx));
  printf("solver: %s, %s ordering, nnz(L) %lld, nnz(factor) %.0f\n", kinds[ss.kind],
         orders[ss.ordering], (long long)di.nnz_L, ss.nnz_factor);
  printf("max vertex error / bbox diagonal: %.3e\n", di.bbox_diag > 0 ? err / di.bbox_diag : err);
  printf("solver residual: %.3e\n", residual);
  printf("timings (ms):\n");
  if (c.ctx.device == LAM_DEVICE_CL) printf("  kernel build  %10.2f\n", t_build);
  printf("  read          %10.2f\n", t_read);
  printf("  geometry      %10.2f\n", di.geometry_ms);
  printf("  assemble      %10.2f\n", di.assemble_ms);
  printf("  domain total  %10.2f\n", t_domain);
  printf("  analyze       %10.2f\n", ss.analyze_ms);
  printf("  factor        %10.2f\n", ss.factor_ms);
  printf("  jacobian      %10.2f\n", t_jac);
  printf("  divergence    %10.2f\n", t_div);
  printf("  solve (3 rhs) %10.2f\n", ss.solve_ms);
  if (out) printf("wrote: %s\n", out);
done:
  /* past the read, the messages are about the mesh: name its file */
  if (st < 0) st = m && path ? lam_cli_fail_file("rebuild", path, ctx, st)
                             : lam_cli_fail("rebuild", ctx, st);
  else st = LAM_EXIT_OK;
  free(J);
  free(b);
  free(pinpos);
  lam_mesh_free(m);
  lam_mesh_free(x);
  lam_solver_free(s);
  lam_domain_free(d);
  lam_ctx_free(ctx);
  return st;
}
