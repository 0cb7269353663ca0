/*
 * bench/io.c — mesh file reading speed per format, against a plain fread of
 * the same file measured in the same run.
 *
 *   bench_io [level=8] [reps=7]
 *
 * Generates an icosphere (level 8: 655 362 vertices, 1 310 720 triangles),
 * writes it as binary PLY, OBJ, OFF and binary STL into a temporary folder,
 * then reads each file `reps` times (warm page cache, one thread) and
 * prints median / min / max wall time, MB/s and triangles/s, the median CPU
 * time (the honest figure on a shared machine) and a fread of the same file
 * into a reused buffer measured in the same run. Targets (issue):
 * binary PLY >= 500 MB/s, OBJ >= 100 MB/s.
 */
#include "engine/lamina.h"

#include <dirent.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "bench.h"

static size_t file_size(const char *path) {
  struct stat sb;
  return stat(path, &sb) == 0 ? (size_t)sb.st_size : 0;
}

/* The baseline: fread of the whole file into one buffer. */
static bench_stats bench_fread(const char *path, int reps) {
  size_t n = file_size(path);
  char *buf = malloc(n + 1);
  double t[64];
  for (int r = 0; r < reps; r++) {
    double t0 = bench_now_ms();
    FILE *f = fopen(path, "rb");
    size_t got = f ? fread(buf, 1, n, f) : 0;
    if (f) fclose(f);
    t[r] = bench_now_ms() - t0;
    if (got != n) fprintf(stderr, "short fread of %s\n", path);
  }
  free(buf);
  return bench_summarize(t, reps);
}

int main(int argc, char **argv) {
  bench_start(argv);
  int level = argc > 1 ? atoi(argv[1]) : 8;
  int reps = argc > 2 ? atoi(argv[2]) : 7;
  if (reps < 5) reps = 5;
  if (reps > 64) reps = 64;
  lam_ctx_opts o;
  lam_ctx_opts_default(&o);
  o.device = LAM_DEVICE_C;
  o.threads = 1;
  lam_ctx *ctx = NULL;
  if (lam_ctx_new(&ctx, &o)) return 1;
  lam_mesh *m = NULL;
  double t0 = bench_now_ms();
  if (lam_mesh_sphere(ctx, &m, level, 1.0)) {
    fprintf(stderr, "%s\n", lam_errmsg(ctx));
    return 1;
  }
  printf("mesh: icosphere level %d, %d vertices, %d triangles (generated in %.0f ms)\n", level,
         m->nv, m->nf, bench_now_ms() - t0);

  const char *tmp = getenv("TMPDIR");
  char dir[4096];
  snprintf(dir, sizeof dir, "%s/lamina-bench-io-XXXXXX", tmp && *tmp ? tmp : "/tmp");
  if (!mkdtemp(dir)) {
    perror("mkdtemp");
    return 1;
  }
  printf("folder: %s; %d reads per format, one thread, warm page cache\n\n", dir, reps);

  static const struct { const char *ext, *label; } fmts[] = {
      {"ply", "PLY binary LE"}, {"obj", "OBJ"}, {"off", "OFF"}, {"stl", "STL binary"}};
  printf("%-14s %8s %8s %8s %19s %7s %7s %8s %8s %10s %10s\n", "format", "size MB",
         "write ms", "read ms", "(min - max)", "MB/s", "Mtri/s", "cpu ms", "cpu MB/s",
         "fread MB/s", "read/fread");
  int rc = 0;
  for (size_t k = 0; k < sizeof fmts / sizeof fmts[0]; k++) {
    char path[4200];
    snprintf(path, sizeof path, "%s/sphere.%s", dir, fmts[k].ext);
    double w0 = bench_now_ms();
    if (lam_mesh_write(ctx, m, path, LAM_FMT_AUTO)) {
      fprintf(stderr, "%s\n", lam_errmsg(ctx));
      rc = 1;
      break;
    }
    double wms = bench_now_ms() - w0;
    double mb = file_size(path) / 1e6;
    double t[64], c[64];
    for (int r = 0; r < reps; r++) {
      lam_mesh *in = NULL;
      double r0 = bench_now_ms(), c0 = bench_cpu_ms();
      int st = lam_mesh_read(ctx, &in, path, LAM_FMT_AUTO, NULL);
      t[r] = bench_now_ms() - r0;
      c[r] = bench_cpu_ms() - c0;
      if (st < 0 || in->nf != m->nf) {
        fprintf(stderr, "reading %s: %s\n", path, lam_errmsg(ctx));
        rc = 1;
      }
      lam_mesh_free(in);
    }
    bench_stats s = bench_summarize(t, reps), sc = bench_summarize(c, reps);
    bench_stats f = bench_fread(path, reps);
    printf("%-14s %8.1f %8.0f %8.1f %8.1f - %8.1f %7.0f %7.2f %8.1f %8.0f %10.0f %9.1fx\n",
           fmts[k].label, mb, wms, s.med, s.lo, s.hi, mb / (s.med * 1e-3),
           m->nf / (s.med * 1e-3) / 1e6, sc.med, mb / (sc.med * 1e-3), mb / (f.med * 1e-3),
           s.med / f.med);
    unlink(path);
  }
  rmdir(dir);
  printf("\ntargets: PLY binary >= 500 MB/s, OBJ >= 100 MB/s (text numbers are %%.17g)\n");
  lam_mesh_free(m);
  lam_ctx_free(ctx);
  return rc;
}
