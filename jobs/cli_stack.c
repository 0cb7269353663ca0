/* cli_stack.c — the stack commands of `lamina`: decompose, encode, compose,
 * level (editing a stack file in place) and `info STACK.h5`.
 *
 * Every output is written atomically (lam_stack_write, lam_mesh_write,
 * lam_vtkhdf_write): a failure leaves no file and no partial file, and an
 * edited stack keeps its previous contents until the new ones are complete. */
#include "cli.h"
#include "recipe.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <sys/stat.h>

static void print_levels(const lam_stack *s) {
  int n = lam_stack_nlevels(s);
  printf("levels: %d\n", n);
  if (!n) return;
  printf("  %-3s %-24s %-8s %-12s %-8s %-5s %-5s %-7s %10s %12s\n", "#", "name", "enabled",
         "weight", "inverted", "mask", "rank", "storage", "stored", "bytes");
  for (int j = 0; j < n; j++) {
    lam_level_info li;
    if (lam_stack_level_info(s, j, &li)) continue;
    char w[32];
    if (li.has_weights)
      snprintf(w, sizeof w, li.weight == 1 ? "per-tri" : "%g*per-tri", li.weight);
    else
      snprintf(w, sizeof w, "%g", li.weight);
    printf("  %-3d %-24s %-8s %-12s %-8s %-5s %-5s %-7s %10lld %12zu\n", j, li.name,
           li.enabled ? "yes" : "no", w, li.inverted ? "yes" : "no", li.has_mask ? "yes" : "no",
           li.has_rank ? "yes" : "no", li.sparse ? "sparse" : "dense", (long long)li.stored,
           li.bytes);
  }
}

static const char lam_write_help[] =
    "  --f32                   store transforms and weights as float32 (see io/FORMAT.md\n"
    "                          for the error this costs; default float64)\n";

/* ---- decompose -------------------------------------------------------------- */

static const char lam_decompose_help[] =
    "usage: lamina decompose MESH -o STACK.h5 [--passes K] [--t T] [options]\n"
    "       lamina decompose MESH -o STACK.h5 --step SPEC [--step SPEC ...] [options]\n"
    "       lamina decompose MESH -o STACK.h5 --recipe FILE.json [options]\n"
    "\n"
    "Decomposition by a list of steps (--step, --recipe; see below), or by default\n"
    "(--passes) unsupervised global decomposition by implicit curvature flow\n"
    "(M + tL) X' = M X:\n"
    "K smoothing passes, each on the current surface (cotan L and lumped mass M of that\n"
    "surface), mesh boundary vertices fixed, t = T * (mean edge length of the connected\n"
    "component)^2. The stack's base is the last smoothed surface and level i maps the\n"
    "surface of pass K-i to that of pass K-i-1, so composing every level gives back\n"
    "MESH. Prints the round-trip error of that composition relative to the bounding-box\n"
    "diagonal.\n"
    "\n"
    "options:\n"
    "  -o, --output STACK.h5   the stack file to write (atomically)\n"
    "  --passes K              smoothing passes = detail levels (default 3)\n"
    "  --t T                   time step in mean-edge^2 units, [1e-9, 1e4] (default 1.0)\n"
    "  --step SPEC             one decomposition step (repeatable; one level each)\n"
    "  --recipe FILE.json      the steps from a recipe file\n"
    "\n";

int lam_cmd_decompose(int argc, char **argv) {
  const char *cmd = "decompose", *path = NULL, *out = NULL;
  long passes = 3;
  double t_rel = 1.0;
  int passes_given = 0, recipe_given = 0;
  char rerr[1024];
  lam_recipe *rec = NULL;
  if (lam_recipe_new(&rec)) {
    fprintf(stderr, "lamina %s: out of memory\n", cmd);
    return LAM_EXIT_INTERNAL;
  }
  lam_stack_write_opts wo = {0, 4};
  lam_cli_common c;
  lam_cli_common_init(&c);
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i];
    int r = lam_cli_common_arg(cmd, &c, argc, argv, &i);
    if (r < 0) {
      lam_recipe_free(rec);
      return LAM_EXIT_USAGE;
    }
    if (r > 0) continue;
    int ux = 0; /* usage error already printed */
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      printf("%s%s%s\n%s", lam_decompose_help, lam_write_help, lam_cli_common_help,
             lam_recipe_help);
      lam_recipe_free(rec);
      return LAM_EXIT_OK;
    } else if (!strcmp(a, "--step")) {
      if (++i >= argc)
        ux = lam_cli_usage_error(cmd, "--step needs a SPEC (see --help)");
      else if (lam_recipe_add_spec(rec, argv[i], rerr, sizeof rerr))
        ux = lam_cli_usage_error(cmd, "%s", rerr);
    } else if (!strcmp(a, "--recipe")) {
      if (++i >= argc)
        ux = lam_cli_usage_error(cmd, "--recipe needs a file name");
      else if (recipe_given++)
        ux = lam_cli_usage_error(cmd, "one --recipe only");
      else if (lam_recipe_load(rec, argv[i], rerr, sizeof rerr))
        ux = lam_cli_usage_error(cmd, "%s", rerr);
    } else if (!strcmp(a, "-o") || !strcmp(a, "--output")) {
      if (++i >= argc) return lam_cli_usage_error(cmd, "%s needs a file name", a);
      out = argv[i];
    } else if (!strcmp(a, "--passes")) {
      passes_given = 1;
      if (++i >= argc || lam_cli_parse_long(argv[i], 1, 64, &passes))
        ux = lam_cli_usage_error(cmd, "--passes needs an integer in [1, 64]");
    } else if (!strcmp(a, "--t")) {
      passes_given = 1;
      if (++i >= argc || lam_cli_parse_double(argv[i], &t_rel) ||
          !(t_rel >= LAM_SMOOTH_T_MIN) || t_rel > LAM_SMOOTH_T_MAX)
        ux = lam_cli_usage_error(cmd, "--t needs a number in [%g, %g] (mean-edge^2 units)",
                                 LAM_SMOOTH_T_MIN, LAM_SMOOTH_T_MAX);
    } else if (!strcmp(a, "--f32")) {
      wo.f32 = 1;
    } else if (a[0] == '-') {
      ux = lam_cli_usage_error(cmd, "unknown option '%s'", a);
    } else if (path) {
      ux = lam_cli_usage_error(cmd, "one MESH only (got '%s' and '%s')", path, a);
    } else {
      path = a;
    }
    if (ux) {
      lam_recipe_free(rec);
      return ux;
    }
  }
  int nsteps = lam_recipe_nsteps(rec), ux = 0;
  if (!path)
    ux = lam_cli_usage_error(cmd, "missing MESH");
  else if (!out)
    ux = lam_cli_usage_error(cmd, "missing -o STACK.h5");
  else if (lam_cli_ends_with(out, ".h5") == 0)
    ux = lam_cli_check_stack_out(cmd, out);
  else if (nsteps && passes_given)
    ux = lam_cli_usage_error(cmd, "--passes/--t and --step/--recipe exclude each other");
  if (ux) {
    lam_recipe_free(rec);
    return ux;
  }

  lam_ctx *ctx = NULL;
  lam_mesh *m = NULL;
  lam_stack *s = NULL;
  double *X = NULL;
  int st = lam_cli_make_ctx(cmd, &c, &ctx);
  if (st) {
    lam_recipe_free(rec);
    return st;
  }
  double t0 = lam_cli_now_ms();
  if ((st = lam_mesh_read(ctx, &m, path, LAM_FMT_AUTO, NULL)) < 0) goto done;
  lam_cli_note_defects(cmd, ctx, path, m);
  int dst = nsteps ? lam_recipe_run(ctx, rec, m, &s)
                   : lam_decompose_implicit(ctx, &s, m, (int)passes, t_rel);
  if ((st = dst) < 0) {
    st = lam_cli_fail_file(cmd, path, ctx, st);
    goto cleanup;
  }
  lam_cli_note(cmd, ctx, dst);
  double t_dec = lam_cli_now_ms() - t0;
  X = malloc(sizeof(double) * 3 * (size_t)m->nv);
  if (!X) {
    fprintf(stderr, "lamina %s: out of memory\n", cmd);
    st = LAM_EXIT_INTERNAL;
    goto cleanup;
  }
  lam_compose_stats cs;
  t0 = lam_cli_now_ms();
  if ((st = lam_stack_compose(ctx, s, NULL, X, &cs)) < 0) {
    st = lam_cli_fail_file(cmd, path, ctx, st);
    goto cleanup;
  }
  double t_comp = lam_cli_now_ms() - t0;
  double lo[3], hi[3], diag = lam_mesh_bbox(m, lo, hi), err = 0;
  for (size_t k = 0; k < 3 * (size_t)m->nv; k++)
    err = fmax(err, fabs(X[k] - m->V[k]));
  if ((st = lam_stack_write(ctx, s, out, &wo)) < 0) goto done;
  printf("mesh: %s\n", path);
  printf("vertices: %d  faces: %d\n", m->nv, m->nf);
  if (nsteps)
    printf("steps: %d\n", nsteps);
  else
    printf("passes: %ld  t: %g mean-edge^2\n", passes, t_rel);
  print_levels(s);
  printf("round trip max error / bbox diagonal: %.3e\n", diag > 0 ? err / diag : err);
  printf("timings (ms): decompose %.2f, compose %.2f (factor %.2f, solve %.2f)\n", t_dec, t_comp,
         cs.factor_ms, cs.solve_ms);
  printf("wrote: %s\n", out);
done:
  st = st < 0 ? lam_cli_fail(cmd, ctx, st) : LAM_EXIT_OK;
cleanup:
  lam_recipe_free(rec);
  free(X);
  lam_stack_free(s);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
  return st;
}

/* ---- encode ----------------------------------------------------------------- */

static const char lam_encode_help[] =
    "usage: lamina encode BASE DETAIL -o STACK.h5 [options]\n"
    "\n"
    "Base-first decomposition: a stack on BASE with one level mapping BASE onto DETAIL\n"
    "(same vertex count and faces), per-triangle transforms in the base's frames.\n"
    "\n"
    "options:\n"
    "  -o, --output STACK.h5   the stack file to write (atomically)\n";

int lam_cmd_encode(int argc, char **argv) {
  const char *cmd = "encode", *paths[2] = {NULL, NULL}, *out = NULL;
  int np = 0;
  lam_stack_write_opts wo = {0, 4};
  lam_cli_common c;
  lam_cli_common_init(&c);
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i];
    int r = lam_cli_common_arg(cmd, &c, argc, argv, &i);
    if (r < 0) return LAM_EXIT_USAGE;
    if (r > 0) continue;
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      printf("%s%s%s", lam_encode_help, lam_write_help, lam_cli_common_help);
      return LAM_EXIT_OK;
    } else if (!strcmp(a, "-o") || !strcmp(a, "--output")) {
      if (++i >= argc) return lam_cli_usage_error(cmd, "%s needs a file name", a);
      out = argv[i];
    } else if (!strcmp(a, "--f32")) {
      wo.f32 = 1;
    } else if (a[0] == '-') {
      return lam_cli_usage_error(cmd, "unknown option '%s'", a);
    } else if (np == 2) {
      return lam_cli_usage_error(cmd, "BASE and DETAIL only (extra '%s')", a);
    } else {
      paths[np++] = a;
    }
  }
  if (np < 2) return lam_cli_usage_error(cmd, "needs BASE and DETAIL");
  if (!out) return lam_cli_usage_error(cmd, "missing -o STACK.h5");
  int ux = lam_cli_check_stack_out(cmd, out);
  if (ux) return ux;

  lam_ctx *ctx = NULL;
  lam_mesh *b = NULL, *d = NULL;
  lam_stack *s = NULL;
  int st = lam_cli_make_ctx(cmd, &c, &ctx);
  if (st) return st;
  if ((st = lam_mesh_read(ctx, &b, paths[0], LAM_FMT_AUTO, NULL)) < 0) goto done;
  if ((st = lam_mesh_read(ctx, &d, paths[1], LAM_FMT_AUTO, NULL)) < 0) goto done;
  lam_cli_note_defects(cmd, ctx, paths[0], b);
  int est = lam_encode_base_first(ctx, &s, b, d);
  if ((st = est) < 0) { /* the engine's message says which mesh is at fault */
    st = lam_cli_fail_file(cmd, strncmp(lam_errmsg(ctx), "the base", 8) ? paths[1] : paths[0],
                           ctx, st);
    goto cleanup;
  }
  lam_cli_note(cmd, ctx, est);
  if ((st = lam_stack_write(ctx, s, out, &wo)) < 0) goto done;
  printf("base: %s\ndetail: %s\nvertices: %d  faces: %d\n", paths[0], paths[1], b->nv, b->nf);
  print_levels(s);
  printf("wrote: %s\n", out);
done:
  st = st < 0 ? lam_cli_fail(cmd, ctx, st) : LAM_EXIT_OK;
cleanup:
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(d);
  lam_ctx_free(ctx);
  return st;
}

/* ---- compose ---------------------------------------------------------------- */

static const char lam_compose_help[] =
    "usage: lamina compose STACK.h5 -o OUT [options]\n"
    "\n"
    "Rebuilds the surface of a stack: per-triangle product of the levels (with their\n"
    "weights, inversion, masks and order), deforming factors if a deformed base is\n"
    "given, divergence and one Poisson solve. OUT is a mesh file (.off .obj .ply .stl)\n"
    "or, ending in .hdf, a VTKHDF file ParaView opens. The attribute options apply to\n"
    "this composition only (the stack file is not changed).\n"
    "\n"
    "options:\n"
    "  -o, --output OUT        where to write the rebuilt surface (atomically)\n"
    "  --levels 0,2            only these levels (default: every enabled level)\n"
    "  --weight J=A            influence weight A of level J (repeatable; 0 removes,\n"
    "                          >1 enhances, <1 suppresses)\n"
    "  --invert J              invert level J (bumps become dents; repeatable)\n"
    "  --mask J=0|1            hide (0) or show (1) level J everywhere\n"
    "  --base MESH             a deformed base (the stack base's connectivity)\n"
    "  --deform-factor area|none|linear\n"
    "                          how heights follow the deformed base (default area)\n";

typedef struct {
  int j;
  double v;
} assign;

typedef struct {
  const char *path, *out, *base_path;
  int *levels, nlevels; /* nlevels -1: every enabled level */
  assign *wts, *masks;
  int *invs;
  int nw, nm, ni;
  lam_deform_mode mode;
  lam_cli_common c;
} compose_args;

static void compose_args_free(compose_args *o) {
  free(o->levels);
  free(o->wts);
  free(o->masks);
  free(o->invs);
}

/* Parses the command line: -1 to go on, else the exit code. */
static int compose_parse(int argc, char **argv, compose_args *o) {
  const char *cmd = "compose";
  memset(o, 0, sizeof *o);
  o->nlevels = -1;
  o->mode = LAM_DEFORM_AREA;
  lam_cli_common_init(&o->c);
  o->wts = calloc((size_t)argc, sizeof *o->wts);
  o->masks = calloc((size_t)argc, sizeof *o->masks);
  o->invs = calloc((size_t)argc, sizeof *o->invs);
  if (!o->wts || !o->masks || !o->invs) {
    fprintf(stderr, "lamina %s: out of memory\n", cmd);
    return LAM_EXIT_INTERNAL;
  }
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i];
    int r = lam_cli_common_arg(cmd, &o->c, argc, argv, &i);
    if (r < 0) return LAM_EXIT_USAGE;
    if (r > 0) continue;
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      printf("%s%s", lam_compose_help, lam_cli_common_help);
      return LAM_EXIT_OK;
    } else if (!strcmp(a, "-o") || !strcmp(a, "--output")) {
      if (++i >= argc) return lam_cli_usage_error(cmd, "%s needs a file name", a);
      o->out = argv[i];
    } else if (!strcmp(a, "--levels")) {
      free(o->levels);
      o->levels = NULL;
      if (++i >= argc || lam_cli_parse_int_list(argv[i], &o->levels, &o->nlevels))
        return lam_cli_usage_error(cmd, "--levels needs a list of level indices like 0,2");
    } else if (!strcmp(a, "--weight") || !strcmp(a, "--mask")) {
      int mask = !strcmp(a, "--mask");
      assign *x = mask ? &o->masks[o->nm] : &o->wts[o->nw];
      if (++i >= argc || lam_cli_parse_assign(argv[i], &x->j, &x->v) || (mask && x->v != 0 && x->v != 1))
        return lam_cli_usage_error(cmd, "%s needs %s", a, mask ? "J=0 or J=1" : "J=A (a number)");
      if (mask)
        o->nm++;
      else
        o->nw++;
    } else if (!strcmp(a, "--invert")) {
      long j;
      if (++i >= argc || lam_cli_parse_long(argv[i], 0, 1 << 20, &j))
        return lam_cli_usage_error(cmd, "--invert needs a level index");
      o->invs[o->ni++] = (int)j;
    } else if (!strcmp(a, "--base")) {
      if (++i >= argc) return lam_cli_usage_error(cmd, "--base needs a mesh file");
      o->base_path = argv[i];
    } else if (!strcmp(a, "--deform-factor")) {
      if (++i >= argc || lam_cli_parse_deform_mode(argv[i], &o->mode))
        return lam_cli_usage_error(cmd, "--deform-factor needs area, none or linear");
    } else if (a[0] == '-') {
      return lam_cli_usage_error(cmd, "unknown option '%s'", a);
    } else if (o->path) {
      return lam_cli_usage_error(cmd, "one STACK only (got '%s' and '%s')", o->path, a);
    } else {
      o->path = a;
    }
  }
  if (!o->path) return lam_cli_usage_error(cmd, "missing STACK.h5");
  if (!o->out) return lam_cli_usage_error(cmd, "missing -o OUT");
  if (lam_cli_check_surface_out(cmd, "-o", o->out)) return LAM_EXIT_USAGE;
  if (o->base_path && lam_cli_same_file(o->out, o->base_path))
    return lam_cli_usage_error(cmd, "-o '%s' is the --base mesh: write the result elsewhere",
                               o->out);
  return -1;
}

int lam_cmd_compose(int argc, char **argv) {
  const char *cmd = "compose";
  compose_args o;
  int st = compose_parse(argc, argv, &o);
  if (st >= 0) {
    compose_args_free(&o);
    return st;
  }
  lam_ctx *ctx = NULL;
  lam_stack *s = NULL;
  lam_mesh *pb = NULL, *res = NULL;
  uint8_t *use = NULL, *zero = NULL;
  if ((st = lam_cli_make_ctx(cmd, &o.c, &ctx))) {
    compose_args_free(&o);
    return st;
  }
  if ((st = lam_stack_read(ctx, &s, o.path)) < 0) {
    st = lam_cli_fail(cmd, ctx, st);
    goto cleanup;
  }
  const lam_mesh *base = lam_domain_mesh(lam_stack_domain(s));
  int nl = lam_stack_nlevels(s);
  /* attribute changes on the copy in memory only */
  for (int k = 0; k < o.nw && st >= 0; k++)
    st = lam_stack_set_weight(ctx, s, o.wts[k].j, o.wts[k].v);
  for (int k = 0; k < o.ni && st >= 0; k++) {
    lam_level_info li;
    st = lam_stack_level_info(s, o.invs[k], &li)
             ? lam_stack_set_inverted(ctx, s, o.invs[k], 1)
             : lam_stack_set_inverted(ctx, s, o.invs[k], !li.inverted);
  }
  if (st >= 0 && o.nm && !(zero = calloc((size_t)base->nf, 1))) st = LAM_ENOMEM;
  for (int k = 0; k < o.nm && st >= 0; k++)
    st = lam_stack_set_mask(ctx, s, o.masks[k].j, o.masks[k].v ? NULL : zero);
  if (st < 0) {
    st = lam_cli_fail_file(cmd, o.path, ctx, st);
    goto cleanup;
  }
  lam_compose_opts co = {NULL, NULL, o.mode, &o.c.solver};
  if (o.nlevels >= 0) {
    if ((st = lam_cli_levels_use(cmd, o.path, o.levels, o.nlevels, nl, &use))) goto cleanup;
    co.use = use;
  }
  if (o.base_path) {
    if ((st = lam_mesh_read(ctx, &pb, o.base_path, LAM_FMT_AUTO, NULL)) < 0) {
      st = lam_cli_fail(cmd, ctx, st);
      goto cleanup;
    }
    if (pb->nv != base->nv || pb->nf != base->nf ||
        memcmp(pb->F, base->F, sizeof(int32_t) * 3 * (size_t)base->nf)) {
      fprintf(stderr,
              "lamina %s: %s: not the stack's connectivity (%d vertices / %d faces, the stack "
              "has %d / %d, faces must match)\n",
              cmd, o.base_path, pb->nv, pb->nf, base->nv, base->nf);
      st = LAM_EXIT_INPUT;
      goto cleanup;
    }
    co.base = pb->V;
  }
  lam_compose_stats cs;
  double t0 = lam_cli_now_ms();
  if ((st = lam_mesh_copy(ctx, &res, base)) < 0 ||
      (st = lam_stack_compose(ctx, s, &co, res->V, &cs)) < 0) {
    st = lam_cli_fail_file(cmd, o.path, ctx, st);
    goto cleanup;
  }
  double t_all = lam_cli_now_ms() - t0;
  if ((st = lam_cli_write_surface(ctx, res, o.out)) < 0) {
    st = lam_cli_fail(cmd, ctx, st);
    goto cleanup;
  }
  printf("stack: %s (%d levels)\n", o.path, nl);
  printf("vertices: %d  faces: %d\n", base->nv, base->nf);
  if (o.base_path)
    printf("deformed base: %s (%s)\n", o.base_path,
           o.mode == LAM_DEFORM_AREA   ? "area"
           : o.mode == LAM_DEFORM_NONE ? "none"
                                       : "linear");
  printf("flipped triangles: %d\n", cs.flipped);
  printf("solver residual: %.3e\n", cs.residual);
  printf("timings (ms): compose %.2f, deform %.2f, divergence %.2f, factor %.2f, solve %.2f, "
         "total %.2f\n",
         cs.compose_ms, cs.deform_ms, cs.divergence_ms, cs.factor_ms, cs.solve_ms, t_all);
  printf("wrote: %s\n", o.out);
  st = LAM_EXIT_OK;
cleanup:
  free(use);
  free(zero);
  lam_mesh_free(pb);
  lam_mesh_free(res);
  lam_stack_free(s);
  lam_ctx_free(ctx);
  compose_args_free(&o);
  return st;
}

/* ---- level ------------------------------------------------------------------ */

static const char lam_level_help[] =
    "usage: lamina level STACK.h5 OPERATION ARGS... [options]\n"
    "\n"
    "Edits the levels of a stack file in place (the file is replaced atomically: a\n"
    "failure leaves it as it was). Level indices J count from 0 (the coarsest level,\n"
    "next to the base).\n"
    "\n"
    "operations:\n"
    "  insert J [--name N]     insert an identity level at position J (J = #levels\n"
    "                          appends)\n"
    "  remove J                delete level J\n"
    "  disable J | enable J    skip level J in compositions, or use it again\n"
    "  collapse J              replace levels J and J+1 by one level, their sequential\n"
    "                          composition with weights, inversion, masks baked in\n"
    "  reorder P0,P1,...       new order: position k takes the old level Pk\n"
    "  invert J                toggle the inversion of level J (bumps <-> dents)\n"
    "  weight J A              influence weight A of level J (>1 enhances, <1\n"
    "                          suppresses, 0 removes)\n"
    "  extract J REGION [--falloff W] [--at POS] [--name N]\n"
    "                          insert at POS (default J+1) a copy of level J weighted by\n"
    "                          a region: 1 inside, 0 outside, smooth over a band of\n"
    "                          width W outside (default 0). REGION is one of\n"
    "                            --sphere x,y,z,r        centroid within r of (x,y,z)\n"
    "                            --box x0,y0,z0,x1,y1,z1 centroid in the box\n"
    "                            --faces FILE            listed triangle ids\n"
    "                            --vertices FILE         triangles with all 3 corners listed\n"
    "                          (FILE: whitespace-separated ids, '#' comments)\n"
    "  sparse J [TOL]          store only triangles with max|K - I| > TOL (default 0)\n"
    "  dense J                 store every triangle of level J\n"
    "  rename J NAME           set the name of level J\n"
    "\n"
    "options:\n";

static const char lam_level_precision_help[] =
    "  --f32 | --f64           store transforms and weights as float32 / float64 (default:\n"
    "                          as the file stored them; io/FORMAT.md states float32's error)\n";

static int need_args(const char *op, int have, int want) {
  if (have < want)
    return lam_cli_usage_error("level", "%s needs %d argument%s", op, want, want > 1 ? "s" : "");
  return 0;
}

int lam_cmd_level(int argc, char **argv) {
  const char *cmd = "level", *path = NULL, *op = NULL, *name = NULL, *ids_path = NULL;
  const char *pos[4] = {NULL, NULL, NULL, NULL};
  int npos = 0;
  long at = -1;
  lam_region reg;
  memset(&reg, 0, sizeof reg);
  int have_region = 0;
  char spec[600]; /* ids_path points into it: it must outlive the option loop */
  lam_stack_write_opts wo = {0, 4};
  int precision = 0; /* --f32: 32, --f64: 64, else the file's */
  lam_cli_common c;
  lam_cli_common_init(&c);
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i];
    int r = lam_cli_common_arg(cmd, &c, argc, argv, &i);
    if (r < 0) return LAM_EXIT_USAGE;
    if (r > 0) continue;
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      printf("%s%s%s", lam_level_help, lam_level_precision_help, lam_cli_common_help);
      return LAM_EXIT_OK;
    } else if (!strcmp(a, "--name")) {
      if (++i >= argc) return lam_cli_usage_error(cmd, "--name needs a value");
      name = argv[i];
    } else if (!strcmp(a, "--at")) {
      if (++i >= argc || lam_cli_parse_long(argv[i], 0, 1 << 20, &at))
        return lam_cli_usage_error(cmd, "--at needs a level position");
    } else if (!strcmp(a, "--falloff")) {
      if (++i >= argc || lam_cli_parse_double(argv[i], &reg.falloff) || reg.falloff < 0)
        return lam_cli_usage_error(cmd, "--falloff needs a non-negative width");
    } else if (!strcmp(a, "--sphere") || !strcmp(a, "--box") || !strcmp(a, "--faces") ||
               !strcmp(a, "--vertices")) {
      if (have_region) return lam_cli_usage_error(cmd, "one region only");
      have_region = 1;
      if (++i >= argc) return lam_cli_usage_error(cmd, "%s needs a value", a);
      double falloff = reg.falloff;
      snprintf(spec, sizeof spec, "%s:%s", a + 2, argv[i]);
      if (strlen(argv[i]) > 512 || lam_cli_parse_region(spec, &reg, &ids_path))
        return lam_cli_usage_error(cmd, "bad %s '%s' (sphere: x,y,z,r with r >= 0; box: "
                                   "x0,y0,z0,x1,y1,z1 with x0<=x1, ...)", a, argv[i]);
      reg.falloff = falloff;
    } else if (!strcmp(a, "--f32") || !strcmp(a, "--f64")) {
      precision = !strcmp(a, "--f32") ? 32 : 64;
    } else if (a[0] == '-' && !(op && a[1] >= '0' && a[1] <= '9')) {
      return lam_cli_usage_error(cmd, "unknown option '%s'", a);
    } else if (!path) {
      path = a;
    } else if (!op) {
      op = a;
    } else if (npos < 4) {
      pos[npos++] = a;
    } else {
      return lam_cli_usage_error(cmd, "too many arguments ('%s')", a);
    }
  }
  if (!path) return lam_cli_usage_error(cmd, "missing STACK.h5");
  if (!op) return lam_cli_usage_error(cmd, "missing OPERATION");

  /* operation and its arguments, checked before any file is touched */
  static const char *const ops[] = {"insert", "remove", "disable", "enable", "collapse", "reorder",
                                    "invert", "weight", "extract", "sparse", "dense",    "rename"};
  static const int nargs[] = {1, 1, 1, 1, 1, 1, 1, 2, 1, 1, 1, 2};
  int k = -1;
  for (int q = 0; q < (int)(sizeof ops / sizeof ops[0]); q++)
    if (!strcmp(op, ops[q])) k = q;
  if (k < 0) return lam_cli_usage_error(cmd, "unknown operation '%s'", op);
  if (need_args(op, npos, nargs[k])) return LAM_EXIT_USAGE;
  int maxargs = k == 9 ? 2 : nargs[k];
  if (npos > maxargs)
    return lam_cli_usage_error(cmd, "%s: unexpected argument '%s'", op, pos[maxargs]);
  if ((name && k != 0 && k != 8) || ((at >= 0 || have_region || reg.falloff > 0) && k != 8))
    return lam_cli_usage_error(cmd, "--name, --at, --falloff and regions belong to insert/extract");
  if (k == 8 && !have_region)
    return lam_cli_usage_error(cmd, "extract needs --sphere, --box, --faces or --vertices");
  long j = -1;
  int *perm = NULL, nperm = 0;
  double val = 0;
  if (k == 5) {
    if (lam_cli_parse_int_list(pos[0], &perm, &nperm))
      return lam_cli_usage_error(cmd, "reorder needs a permutation like 2,0,1");
  } else if (lam_cli_parse_long(pos[0], 0, 1 << 20, &j)) {
    return lam_cli_usage_error(cmd, "%s: '%s' is not a level index", op, pos[0]);
  }
  if (k == 7 && lam_cli_parse_double(pos[1], &val))
    return free(perm), lam_cli_usage_error(cmd, "weight needs a number (got '%s')", pos[1]);
  if (k == 9 && npos > 1 && (lam_cli_parse_double(pos[1], &val) || val < 0))
    return free(perm), lam_cli_usage_error(cmd, "sparse needs a tolerance >= 0 (got '%s')", pos[1]);

  lam_ctx *ctx = NULL;
  lam_stack *s = NULL;
  int32_t *ids = NULL;
  int lock = -1;
  int st = lam_cli_make_ctx(cmd, &c, &ctx);
  if (st) {
    free(perm);
    return st;
  }
  /* a concurrent edit would read the file before this one rewrites it and
   * drop this change when it rewrites it in turn */
  lock = lam_cli_edit_lock(cmd, path);
  if ((st = lam_stack_read(ctx, &s, path)) < 0) goto done;
  int J = (int)j;
  lam_level_info li;
  switch (k) {
  case 0:
    st = lam_stack_insert_identity(ctx, s, J, name);
    break;
  case 1:
    st = lam_stack_remove(ctx, s, J);
    break;
  case 2:
    st = lam_stack_set_enabled(ctx, s, J, 0);
    break;
  case 3:
    st = lam_stack_set_enabled(ctx, s, J, 1);
    break;
  case 4:
    st = lam_stack_collapse(ctx, s, J);
    break;
  case 5:
    if (nperm != lam_stack_nlevels(s)) {
      fprintf(stderr, "lamina %s: reorder: %d entries for the %d levels of %s\n", cmd, nperm,
              lam_stack_nlevels(s), path);
      st = LAM_EXIT_USAGE;
      goto cleanup;
    }
    st = lam_stack_reorder(ctx, s, perm);
    break;
  case 6:
    st = lam_stack_level_info(s, J, &li);
    st =
        st ? lam_stack_set_inverted(ctx, s, J, 1) : lam_stack_set_inverted(ctx, s, J, !li.inverted);
    break;
  case 7:
    st = lam_stack_set_weight(ctx, s, J, val);
    break;
  case 8:
    if (ids_path) {
      int32_t n = 0;
      if ((st = lam_idlist_read(ctx, ids_path, &ids, &n)) < 0) goto done;
      reg.ids = ids;
      reg.nids = n;
      reg.ids_source = ids_path;
    }
    st = lam_stack_extract(ctx, s, J, &reg, at >= 0 ? (int)at : J + 1, name);
    break;
  case 9:
    st = lam_stack_set_sparse(ctx, s, J, 1, val);
    break;
  case 10:
    st = lam_stack_set_sparse(ctx, s, J, 0, 0);
    break;
  default:
    st = lam_stack_set_name(ctx, s, J, pos[1]);
    break;
  }
  if (st < 0) {
    st = lam_cli_fail_file(cmd, path, ctx, st);
    goto cleanup;
  }
  /* the file's precision is kept unless --f32 / --f64 says otherwise */
  wo.f32 = precision ? precision == 32 : lam_stack_read_f32(s);
  if ((st = lam_stack_write(ctx, s, path, &wo)) < 0) goto done;
  printf("stack: %s\n", path);
  print_levels(s);
done:
  st = st < 0 ? lam_cli_fail(cmd, ctx, st) : LAM_EXIT_OK;
cleanup:
  if (lock >= 0) close(lock);
  free(perm);
  free(ids);
  lam_stack_free(s);
  lam_ctx_free(ctx);
  return st;
}

/* ---- info STACK.h5 ------------------------------------------------------------ */

int lam_cmd_stack_info(const char *path) {
  lam_ctx *ctx = NULL;
  lam_stack *s = NULL;
  /* the C twin: a listing is not worth opening the OpenCL device */
  lam_ctx_opts o;
  lam_ctx_opts_default(&o);
  o.device = LAM_DEVICE_C;
  int st = lam_ctx_new(&ctx, &o);
  if (st) return lam_cli_fail("info", ctx, st);
  if ((st = lam_stack_read(ctx, &s, path)) < 0) goto done;
  const lam_domain *d = lam_stack_domain(s);
  lam_domain_info di;
  lam_domain_get_info(d, &di);
  struct stat sb;
  printf("file: %s\n", path);
  if (stat(path, &sb) == 0) printf("file size: %lld bytes\n", (long long)sb.st_size);
  printf("base: %d vertices, %d faces, %d components\n", di.nv, di.nf, di.components);
  if (di.dropped || di.clamped)
    printf("base degenerate: %d triangles dropped, %d clamped\n", di.dropped, di.clamped);
  printf("pins: %d\n", di.npins);
  printf("bbox diagonal: %.6g\n", di.bbox_diag);
  print_levels(s);
  size_t total = 0;
  for (int j = 0; j < lam_stack_nlevels(s); j++) {
    lam_level_info li;
    if (!lam_stack_level_info(s, j, &li)) total += li.bytes;
  }
  printf("level storage: %zu bytes in memory\n", total);
done:
  st = st < 0 ? lam_cli_fail("info", ctx, st) : LAM_EXIT_OK;
  lam_stack_free(s);
  lam_ctx_free(ctx);
  return st;
}
