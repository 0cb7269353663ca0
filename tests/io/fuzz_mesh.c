/* fuzz_mesh.c — libFuzzer target for the four mesh readers. The first
 * byte picks the format, the rest is the file. Built only with Clang
 * (-DLAM_FUZZ=ON): run  ./fuzz_mesh -max_total_time=300 corpus/  with a
 * corpus seeded from tests/data. */
#include "engine/lamina.h"
#include "io/mesh_io.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  static const char *names[4] = {"f.off", "f.obj", "f.ply", "f.stl"};
  if (size < 1) return 0;
  lam_ctx *ctx = NULL;
  if (lam_ctx_new(&ctx, NULL)) return 0;
  lam_mesh *m = NULL;
  int st = lam__mesh_read_mem(ctx, &m, names[data[0] % 4], data + 1, size - 1, LAM_FMT_AUTO,
                              NULL);
  if (st >= 0) {
    if (!m || m->nf <= 0) abort();
    for (size_t i = 0; i < 3 * (size_t)m->nf; i++)
      if (m->F[i] < 0 || m->F[i] >= m->nv) abort();
  } else if (m || !lam_errmsg(ctx)[0]) {
    abort();
  }
  lam_mesh_free(m);
  lam_ctx_free(ctx);
  return 0;
}
