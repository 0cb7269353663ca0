/*
 * clrt.c — the OpenCL runtime of a lam_ctx: device selection, the program
 * (every embedded .cl file of kernels/, built once per context), a kernel
 * cache and launches over caller-owned host arrays.
 *
 * On a CPU device whose memory is the host's (PoCL's pthread device) buffers
 * wrap the caller's arrays in place (CL_MEM_USE_HOST_PTR: PoCL uses the host
 * pointer as the device pointer), so a launch moves no data; elsewhere the
 * arrays are copied in and read back. Launches run a bulk of fixed-size
 * work-groups and the remainder as single work-items, so every kernel is
 * compiled for two local sizes only (PoCL specialises per local size, ~0.1 s
 * each; a NULL local size would let PoCL pick a divisor of the global size,
 * 1 for prime sizes, and a new specialisation for each mesh).
 */
#include "clrt.h"

#include <ctype.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>

#include <CL/cl.h>
#include <CL/cl_ext.h>

#include "kernels/cl_sources.h"

/* Work-group size of bulk launches (a multiple of 8, NOTES.md; measured in
 * bench/kernels). */
#define LAM__CL_LOCAL 256
#define LAM__CL_MAXPLAT 16
#define LAM__CL_MAXDEV 16

typedef struct lam__cl_kernel {
  const char *name; /* as returned by CL_KERNEL_FUNCTION_NAME, owned */
  cl_kernel k;
  cl_uint nargs;
  size_t local; /* bulk work-group size for this kernel */
} lam__cl_kernel;

struct lam__cl {
  cl_platform_id platform;
  cl_device_id device;
  cl_context context;
  cl_command_queue queue;
  cl_program program;
  cl_mem dummy;      /* 1 byte, bound to zero-sized array arguments */
  int zero_copy;     /* device reads and writes host memory in place */
  size_t addr_align; /* bytes a host pointer needs for zero copy */
  double build_ms;
  lam__cl_kernel *kernels;
  cl_uint nkernels, kernels_cap;
  char name[256]; /* "device (platform)" */
};

/* ------------------------------------------------------------------------ */
/* cl_int names                                                              */
/* ------------------------------------------------------------------------ */

/* clang-format off */
#define LAM__E(x) {x, #x}
static const struct {
  cl_int code;
  const char *name;
} lam__clerrs[] = {
  LAM__E(CL_SUCCESS), LAM__E(CL_DEVICE_NOT_FOUND), LAM__E(CL_DEVICE_NOT_AVAILABLE),
  LAM__E(CL_COMPILER_NOT_AVAILABLE), LAM__E(CL_MEM_OBJECT_ALLOCATION_FAILURE),
  LAM__E(CL_OUT_OF_RESOURCES), LAM__E(CL_OUT_OF_HOST_MEMORY),
  LAM__E(CL_PROFILING_INFO_NOT_AVAILABLE), LAM__E(CL_MEM_COPY_OVERLAP),
  LAM__E(CL_IMAGE_FORMAT_MISMATCH), LAM__E(CL_IMAGE_FORMAT_NOT_SUPPORTED),
  LAM__E(CL_BUILD_PROGRAM_FAILURE), LAM__E(CL_MAP_FAILURE),
  LAM__E(CL_MISALIGNED_SUB_BUFFER_OFFSET), LAM__E(CL_EXEC_STATUS_ERROR_FOR_EVENTS_IN_WAIT_LIST),
  LAM__E(CL_COMPILE_PROGRAM_FAILURE), LAM__E(CL_LINKER_NOT_AVAILABLE),
  LAM__E(CL_LINK_PROGRAM_FAILURE), LAM__E(CL_DEVICE_PARTITION_FAILED),
  LAM__E(CL_KERNEL_ARG_INFO_NOT_AVAILABLE), LAM__E(CL_INVALID_VALUE),
  LAM__E(CL_INVALID_DEVICE_TYPE), LAM__E(CL_INVALID_PLATFORM), LAM__E(CL_INVALID_DEVICE),
  LAM__E(CL_INVALID_CONTEXT), LAM__E(CL_INVALID_QUEUE_PROPERTIES),
  LAM__E(CL_INVALID_COMMAND_QUEUE), LAM__E(CL_INVALID_HOST_PTR), LAM__E(CL_INVALID_MEM_OBJECT),
  LAM__E(CL_INVALID_IMAGE_FORMAT_DESCRIPTOR), LAM__E(CL_INVALID_IMAGE_SIZE),
  LAM__E(CL_INVALID_SAMPLER), LAM__E(CL_INVALID_BINARY), LAM__E(CL_INVALID_BUILD_OPTIONS),
  LAM__E(CL_INVALID_PROGRAM), LAM__E(CL_INVALID_PROGRAM_EXECUTABLE),
  LAM__E(CL_INVALID_KERNEL_NAME), LAM__E(CL_INVALID_KERNEL_DEFINITION), LAM__E(CL_INVALID_KERNEL),
  LAM__E(CL_INVALID_ARG_INDEX), LAM__E(CL_INVALID_ARG_VALUE), LAM__E(CL_INVALID_ARG_SIZE),
  LAM__E(CL_INVALID_KERNEL_ARGS), LAM__E(CL_INVALID_WORK_DIMENSION),
  LAM__E(CL_INVALID_WORK_GROUP_SIZE), LAM__E(CL_INVALID_WORK_ITEM_SIZE),
  LAM__E(CL_INVALID_GLOBAL_OFFSET), LAM__E(CL_INVALID_EVENT_WAIT_LIST), LAM__E(CL_INVALID_EVENT),
  LAM__E(CL_INVALID_OPERATION), LAM__E(CL_INVALID_GL_OBJECT), LAM__E(CL_INVALID_BUFFER_SIZE),
  LAM__E(CL_INVALID_MIP_LEVEL), LAM__E(CL_INVALID_GLOBAL_WORK_SIZE), LAM__E(CL_INVALID_PROPERTY),
  LAM__E(CL_INVALID_IMAGE_DESCRIPTOR), LAM__E(CL_INVALID_COMPILER_OPTIONS),
  LAM__E(CL_INVALID_LINKER_OPTIONS), LAM__E(CL_INVALID_DEVICE_PARTITION_COUNT),
  LAM__E(CL_PLATFORM_NOT_FOUND_KHR),
};
#undef LAM__E
/* clang-format on */

static const char *lam__clerr(cl_int e) {
  for (size_t i = 0; i < sizeof lam__clerrs / sizeof lam__clerrs[0]; i++)
    if (lam__clerrs[i].code == e) return lam__clerrs[i].name;
  return "unknown OpenCL error";
}

#define LAM__CLFAIL(ctx, err, ...) LAM_ERROR_BACKEND((ctx), LAM_ECL, (int)(err), __VA_ARGS__)

/* ------------------------------------------------------------------------ */
/* Device selection                                                          */
/* ------------------------------------------------------------------------ */

typedef struct lam__cl_dev {
  cl_platform_id platform;
  cl_device_id device;
  int p, d;
  cl_device_type type;
  int is_pocl;
  char label[320]; /* "platform-name device-name", what selectors match */
} lam__cl_dev;

typedef struct lam__cl_list {
  int n;
  int nplat;
  int empty_platforms; /* platforms reporting no device */
  lam__cl_dev dev[LAM__CL_MAXPLAT * LAM__CL_MAXDEV];
  char plat_names[LAM__CL_MAXPLAT][128];
} lam__cl_list;

static int lam__icontains(const char *hay, const char *needle) {
  size_t n = strlen(needle);
  for (const char *h = hay; *h; h++) {
    size_t i = 0;
    while (i < n && h[i] && tolower((unsigned char)h[i]) == tolower((unsigned char)needle[i]))
      i++;
    if (i == n) return 1;
  }
  return n == 0;
}

static int lam__cl_enumerate(lam_ctx *ctx, lam__cl_list *L) {
  cl_platform_id plats[LAM__CL_MAXPLAT];
  cl_uint np = 0;
  memset(L, 0, sizeof *L);
  cl_int err = clGetPlatformIDs(LAM__CL_MAXPLAT, plats, &np);
  if (err == CL_PLATFORM_NOT_FOUND_KHR || (err == CL_SUCCESS && np == 0))
    return LAM__CLFAIL(ctx, err == CL_SUCCESS ? CL_PLATFORM_NOT_FOUND_KHR : err,
                       "no OpenCL platform found (no ICD installed? Debian: "
                       "pocl-opencl-icd); use --device c to run the C path");
  if (err != CL_SUCCESS)
    return LAM__CLFAIL(ctx, err,
                       "clGetPlatformIDs failed: %s; use --device c "
                       "to run the C path",
                       lam__clerr(err));
  if (np > LAM__CL_MAXPLAT) np = LAM__CL_MAXPLAT;
  L->nplat = (int)np;
  for (cl_uint p = 0; p < np; p++) {
    char pname[128] = "", pvendor[128] = "";
    clGetPlatformInfo(plats[p], CL_PLATFORM_NAME, sizeof pname - 1, pname, NULL);
    clGetPlatformInfo(plats[p], CL_PLATFORM_VENDOR, sizeof pvendor - 1, pvendor, NULL);
    snprintf(L->plat_names[p], sizeof L->plat_names[p], "%s", pname);
    int pocl =
        lam__icontains(pname, "Portable Computing Language") || lam__icontains(pvendor, "pocl");
    cl_device_id devs[LAM__CL_MAXDEV];
    cl_uint nd = 0;
    err = clGetDeviceIDs(plats[p], CL_DEVICE_TYPE_ALL, LAM__CL_MAXDEV, devs, &nd);
    if (err != CL_SUCCESS || nd == 0) {
      L->empty_platforms++;
      continue;
    }
    if (nd > LAM__CL_MAXDEV) nd = LAM__CL_MAXDEV;
    for (cl_uint d = 0; d < nd; d++) {
      lam__cl_dev *e = &L->dev[L->n++];
      char dname[160] = "";
      clGetDeviceInfo(devs[d], CL_DEVICE_NAME, sizeof dname - 1, dname, NULL);
      e->type = 0;
      clGetDeviceInfo(devs[d], CL_DEVICE_TYPE, sizeof e->type, &e->type, NULL);
      e->platform = plats[p];
      e->device = devs[d];
      e->p = (int)p;
      e->d = (int)d;
      e->is_pocl = pocl;
      snprintf(e->label, sizeof e->label, "%s %s", pname, dname);
    }
  }
  return LAM_OK;
}

/* "P:D" with both parts decimal: 1 and the indices, else 0. */
static int lam__parse_pd(const char *s, int *p, int *d) {
  char *end;
  if (!isdigit((unsigned char)*s)) return 0;
  long a = strtol(s, &end, 10);
  if (*end != ':' || !isdigit((unsigned char)end[1])) return 0;
  long b = strtol(end + 1, &end, 10);
  if (*end || a > 1000 || b > 1000) return 0;
  *p = (int)a;
  *d = (int)b;
  return 1;
}

/* One line: "0:0 Platform Device; 1:0 ...", truncated to fit. */
static void lam__cl_describe(const lam__cl_list *L, char *buf, size_t cap) {
  size_t len = 0;
  buf[0] = 0;
  for (int i = 0; i < L->n && len + 1 < cap; i++) {
    int w = snprintf(buf + len, cap - len, "%s%d:%d %s", i ? "; " : "", L->dev[i].p, L->dev[i].d,
                     L->dev[i].label);
    if (w < 0) break;
    len += (size_t)w;
  }
  if (len >= cap) len = cap - 1;
  for (int p = 0; p < L->nplat && L->empty_platforms && len + 1 < cap; p++) {
    int has = 0;
    for (int i = 0; i < L->n; i++)
      has |= L->dev[i].p == p;
    if (has) continue;
    int w = snprintf(buf + len, cap - len, "%s%d: %s (no devices)", len ? "; " : "", p,
                     L->plat_names[p]);
    if (w < 0) break;
    len += (size_t)w;
    if (len >= cap) len = cap - 1;
  }
  if (!buf[0]) snprintf(buf, cap, "no devices");
}

static int lam__cl_select(lam_ctx *ctx, const lam__cl_list *L, const lam__cl_dev **out) {
  const char *sel = ctx->opts.cl_device, *from = "cl_device option";
  if (!sel || !*sel) {
    sel = getenv("LAMINA_CL_DEVICE");
    from = "LAMINA_CL_DEVICE";
  }
  if (sel && !*sel) sel = NULL;
  *out = NULL;
  if (sel) {
    int p, d;
    if (lam__parse_pd(sel, &p, &d)) {
      for (int i = 0; i < L->n; i++)
        if (L->dev[i].p == p && L->dev[i].d == d) *out = &L->dev[i];
    } else {
      for (int i = 0; i < L->n && !*out; i++)
        if (lam__icontains(L->dev[i].label, sel)) *out = &L->dev[i];
    }
  } else {
    for (int i = 0; i < L->n && !*out; i++)
      if (L->dev[i].is_pocl && (L->dev[i].type & CL_DEVICE_TYPE_CPU)) *out = &L->dev[i];
    for (int i = 0; i < L->n && !*out; i++)
      if (L->dev[i].type & CL_DEVICE_TYPE_CPU) *out = &L->dev[i];
    if (!*out && L->n > 0) *out = &L->dev[0];
  }
  if (*out) return LAM_OK;
  char list[768];
  lam__cl_describe(L, list, sizeof list);
  const char *hint =
      L->empty_platforms ? " (PoCL reports no devices when POCL_CACHE_DIR is unwritable)" : "";
  if (sel)
    return LAM__CLFAIL(ctx, CL_DEVICE_NOT_FOUND,
                       "no OpenCL device matches \"%s\" (%s); found: %s%s; use "
                       "\"P:D\" or a name substring, or --device c to run the C path",
                       sel, from, list, hint);
  return LAM__CLFAIL(ctx, CL_DEVICE_NOT_FOUND,
                     "no OpenCL device found; platforms: %s%s; use --device c to "
                     "run the C path",
                     list, hint);
}

/* ------------------------------------------------------------------------ */
/* Open, build, free                                                         */
/* ------------------------------------------------------------------------ */

/* Process-wide environment PoCL reads when the platform first opens. */
static void lam__cl_env(lam_ctx *ctx) {
  /* An empty POCL_CACHE_DIR aborts PoCL (NOTES.md); unset means its default. */
  const char *cache = getenv("POCL_CACHE_DIR");
  if (cache && !*cache) unsetenv("POCL_CACHE_DIR");
  /* PoCL ignores the affinity mask and starts one thread per core, so the
   * context's thread budget is passed on. This is process-wide and PoCL reads
   * it once, when the platform opens: the first context to open wins, later
   * contexts (and an explicit user setting) are left alone. */
  if (!getenv("POCL_MAX_PTHREAD_COUNT")) {
    char buf[16];
    snprintf(buf, sizeof buf, "%d", ctx->threads > 0 ? ctx->threads : 1);
    setenv("POCL_MAX_PTHREAD_COUNT", buf, 0);
  }
}

void lam__cl_free(struct lam__cl *cl) {
  if (!cl) return;
  for (cl_uint i = 0; i < cl->nkernels; i++) {
    clReleaseKernel(cl->kernels[i].k);
    free((void *)cl->kernels[i].name);
  }
  free(cl->kernels);
  if (cl->dummy) clReleaseMemObject(cl->dummy);
  if (cl->program) clReleaseProgram(cl->program);
  if (cl->queue) clReleaseCommandQueue(cl->queue);
  if (cl->context) clReleaseContext(cl->context);
  free(cl);
}

/* Build failure: the log, whitespace collapsed to one line, in the message;
 * the full log on stderr when verbose. */
static int lam__cl_build_error(lam_ctx *ctx, struct lam__cl *cl, cl_int err) {
  size_t n = 0;
  char *log = NULL;
  if (clGetProgramBuildInfo(cl->program, cl->device, CL_PROGRAM_BUILD_LOG, 0, NULL, &n) ==
          CL_SUCCESS &&
      n > 0)
    log = lam__alloc(ctx, n + 1, 1, "OpenCL build log");
  if (!log)
    return LAM__CLFAIL(ctx, err,
                       "OpenCL program (kernels/*.cl) failed to build "
                       "on %s: %s",
                       cl->name, lam__clerr(err));
  clGetProgramBuildInfo(cl->program, cl->device, CL_PROGRAM_BUILD_LOG, n, log, NULL);
  log[n] = 0;
  if (ctx->opts.verbose) fprintf(stderr, "lamina: OpenCL build log:\n%s\n", log);
  size_t w = 0;
  for (size_t r = 0; log[r]; r++) {
    if (isspace((unsigned char)log[r])) {
      if (w && log[w - 1] != ' ') log[w++] = ' ';
    } else {
      log[w++] = log[r];
    }
  }
  log[w] = 0;
  int st = LAM__CLFAIL(ctx, err,
                       "OpenCL program (kernels/*.cl) failed to build on "
                       "%s (%s): %s",
                       cl->name, lam__clerr(err), log);
  free(log);
  return st;
}

/* PoCL asks LLVM to vectorize its work-item loops and LLVM reports every loop
 * it could not vectorize as a warning, printed straight to stderr ("6
 * warnings generated.") where it would pollute every command's output: they
 * are remarks about PoCL's own loops, not about our code, so silence them.
 * Real build errors still come back through the build log. */
#define LAM__CL_BUILD_OPTS "-cl-std=CL1.2 -w"

/* The built program's binary, kept in the folder $LAMINA_CL_BINARY_CACHE
 * when set (the batch runner sets it to each worker's own PoCL cache
 * folder, so no two processes write one file): a program built from it
 * skips PoCL's preprocessing of the sources, which is most of a build from
 * PoCL's cache (measured 13-18 ms from the binary, 48-50 ms from the
 * sources). The file name hashes the sources, the build options, the
 * device and its driver; anything amiss falls back to the sources. */
static int lam__cl_binary_path(const struct lam__cl *cl, char *path, size_t cap) {
  const char *dir = getenv("LAMINA_CL_BINARY_CACHE");
  if (!dir || !*dir) return -1;
  char drv[128] = "";
  clGetDeviceInfo(cl->device, CL_DRIVER_VERSION, sizeof drv - 1, drv, NULL);
  uint64_t h = 1469598103934665603ull; /* FNV-1a, 64 bits */
  const char *parts[LAM__CL_NSOURCES + 3] = {LAM__CL_BUILD_OPTS, cl->name, drv};
  for (int k = 0; k < LAM__CL_NSOURCES; k++)
    parts[3 + k] = lam__cl_sources[k];
  for (int k = 0; k < LAM__CL_NSOURCES + 3; k++)
    for (const unsigned char *c = (const unsigned char *)parts[k];; c++) {
      h = (h ^ *c) * 1099511628211ull; /* the terminator separates the parts */
      if (!*c) break;
    }
  return snprintf(path, cap, "%s/lamina-program-%016llx.bin", dir, (unsigned long long)h) <
                 (int)cap
             ? 0
             : -1;
}

static cl_program lam__cl_from_binary(struct lam__cl *cl, const char *path) {
  FILE *f = fopen(path, "rb");
  if (!f) return NULL;
  unsigned char *bin = NULL;
  long n = fseek(f, 0, SEEK_END) == 0 ? ftell(f) : -1;
  if (n > 0 && fseek(f, 0, SEEK_SET) == 0 && (bin = malloc((size_t)n)) &&
      fread(bin, 1, (size_t)n, f) != (size_t)n) {
    free(bin);
    bin = NULL;
  }
  fclose(f);
  if (!bin) return NULL;
  size_t len = (size_t)n;
  cl_int err, status;
  cl_program p = clCreateProgramWithBinary(cl->context, 1, &cl->device, &len,
                                           (const unsigned char **)&bin, &status, &err);
  free(bin);
  if (err != CL_SUCCESS || status != CL_SUCCESS) {
    if (p) clReleaseProgram(p);
    return NULL;
  }
  if (clBuildProgram(p, 1, &cl->device, LAM__CL_BUILD_OPTS, NULL, NULL) != CL_SUCCESS) {
    clReleaseProgram(p);
    return NULL;
  }
  return p;
}

/* Best effort: a cache that cannot be written only costs the next build. */
static void lam__cl_save_binary(struct lam__cl *cl, const char *path) {
  size_t len = 0;
  if (clGetProgramInfo(cl->program, CL_PROGRAM_BINARY_SIZES, sizeof len, &len, NULL) !=
          CL_SUCCESS ||
      len == 0)
    return;
  unsigned char *bin = malloc(len);
  char tmp[4200];
  if (!bin || clGetProgramInfo(cl->program, CL_PROGRAM_BINARIES, sizeof bin, &bin, NULL) !=
                  CL_SUCCESS ||
      snprintf(tmp, sizeof tmp, "%s.tmp-%ld", path, (long)getpid()) >= (int)sizeof tmp) {
    free(bin);
    return;
  }
  FILE *f = fopen(tmp, "wb");
  int ok = f && fwrite(bin, 1, len, f) == len;
  if (f && fclose(f) != 0) ok = 0;
  if (!ok || rename(tmp, path) != 0) remove(tmp); /* renamed whole or not at all */
  free(bin);
}

static int lam__cl_build(lam_ctx *ctx, struct lam__cl *cl) {
  cl_int err;
  char bpath[4096];
  int cached = lam__cl_binary_path(cl, bpath, sizeof bpath) == 0;
  double t0 = lam__now_ms();
  if (cached && (cl->program = lam__cl_from_binary(cl, bpath))) {
    cl->build_ms = lam__now_ms() - t0;
  } else {
    cl->program = clCreateProgramWithSource(cl->context, LAM__CL_NSOURCES,
                                            (const char **)lam__cl_sources, NULL, &err);
    if (err != CL_SUCCESS)
      return LAM__CLFAIL(ctx, err, "clCreateProgramWithSource failed: %s", lam__clerr(err));
    t0 = lam__now_ms();
    err = clBuildProgram(cl->program, 1, &cl->device, LAM__CL_BUILD_OPTS, NULL, NULL);
    cl->build_ms = lam__now_ms() - t0;
    if (err != CL_SUCCESS) return lam__cl_build_error(ctx, cl, err);
    if (cached) lam__cl_save_binary(cl, bpath);
  }
  size_t nk = 0;
  err = clGetProgramInfo(cl->program, CL_PROGRAM_NUM_KERNELS, sizeof nk, &nk, NULL);
  if (err != CL_SUCCESS)
    return LAM__CLFAIL(ctx, err, "clGetProgramInfo(CL_PROGRAM_NUM_KERNELS) failed: %s",
                       lam__clerr(err));
  cl->kernels = lam__calloc(ctx, nk, sizeof *cl->kernels, "OpenCL kernel table");
  if (!cl->kernels) return LAM_ENOMEM;
  cl->kernels_cap = (cl_uint)nk;
  if (ctx->opts.verbose) {
    fprintf(stderr, "lamina: OpenCL program (%d sources, %zu kernels) built in %.1f ms\n",
            LAM__CL_NSOURCES, nk, cl->build_ms);
    /* warnings, if the compiler had any */
    char log[4096] = "";
    clGetProgramBuildInfo(cl->program, cl->device, CL_PROGRAM_BUILD_LOG, sizeof log - 1, log, NULL);
    if (log[strspn(log, " \t\r\n")]) fprintf(stderr, "lamina: OpenCL build log:\n%s\n", log);
  }
  return LAM_OK;
}

int lam__cl_open(lam_ctx *ctx) {
  if (ctx->cl) return LAM_OK;
  lam__cl_env(ctx);
  lam__cl_list *L = lam__alloc(ctx, 1, sizeof *L, "OpenCL device list");
  struct lam__cl *cl = NULL;
  int st;
  cl_int err;
  if (!L) return LAM_ENOMEM;
  const lam__cl_dev *dev;
  if ((st = lam__cl_enumerate(ctx, L)) < 0) goto cleanup;
  if ((st = lam__cl_select(ctx, L, &dev)) < 0) goto cleanup;
  cl = lam__calloc(ctx, 1, sizeof *cl, "OpenCL runtime");
  if (!cl) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  cl->platform = dev->platform;
  cl->device = dev->device;
  {
    char dname[160] = "";
    clGetDeviceInfo(cl->device, CL_DEVICE_NAME, sizeof dname - 1, dname, NULL);
    snprintf(cl->name, sizeof cl->name, "%s (%s)", dname, L->plat_names[dev->p]);
  }

  /* fp64 is not optional: every kernel works in double */
  cl_device_fp_config fp64 = 0;
  err = clGetDeviceInfo(cl->device, CL_DEVICE_DOUBLE_FP_CONFIG, sizeof fp64, &fp64, NULL);
  char ext[4096] = "";
  clGetDeviceInfo(cl->device, CL_DEVICE_EXTENSIONS, sizeof ext - 1, ext, NULL);
  if (err != CL_SUCCESS || fp64 == 0 || !strstr(ext, "cl_khr_fp64")) {
    st = LAM__CLFAIL(ctx, err != CL_SUCCESS ? err : CL_INVALID_DEVICE,
                     "OpenCL device %d:%d %s has no double precision (cl_khr_fp64); "
                     "pick another with LAMINA_CL_DEVICE or use --device c to run "
                     "the C path",
                     dev->p, dev->d, dev->label);
    goto cleanup;
  }

  /* Zero copy where the device addresses host memory: a CPU device with
   * unified memory. PoCL's CPU driver then uses the host pointer itself;
   * its kernels only need the element alignment, which malloc's 16 bytes
   * cover (CL_DEVICE_MEM_BASE_ADDR_ALIGN, 128 bytes, is the alignment PoCL
   * itself allocates with). Elsewhere: the reported base alignment. */
  cl_bool unified = CL_FALSE;
  cl_uint align_bits = 0;
  clGetDeviceInfo(cl->device, CL_DEVICE_HOST_UNIFIED_MEMORY, sizeof unified, &unified, NULL);
  clGetDeviceInfo(cl->device, CL_DEVICE_MEM_BASE_ADDR_ALIGN, sizeof align_bits, &align_bits, NULL);
  cl->zero_copy = unified && (dev->type & CL_DEVICE_TYPE_CPU);
  cl->addr_align = dev->is_pocl ? 16 : (align_bits >= 8 ? align_bits / 8 : 16);

  cl_context_properties props[] = {CL_CONTEXT_PLATFORM, (cl_context_properties)cl->platform, 0};
  cl->context = clCreateContext(props, 1, &cl->device, NULL, NULL, &err);
  if (err != CL_SUCCESS) {
    st = LAM__CLFAIL(ctx, err, "clCreateContext on %s failed: %s", cl->name, lam__clerr(err));
    goto cleanup;
  }
  cl->queue = clCreateCommandQueue(cl->context, cl->device, 0, &err);
  if (err != CL_SUCCESS) {
    st = LAM__CLFAIL(ctx, err, "clCreateCommandQueue on %s failed: %s", cl->name, lam__clerr(err));
    goto cleanup;
  }
  cl->dummy = clCreateBuffer(cl->context, CL_MEM_READ_WRITE, 1, NULL, &err);
  if (err != CL_SUCCESS) {
    st = LAM__CLFAIL(ctx, err, "clCreateBuffer (1 byte) on %s failed: %s", cl->name,
                     lam__clerr(err));
    goto cleanup;
  }
  if (ctx->opts.verbose)
    fprintf(stderr, "lamina: OpenCL device %d:%d %s (%s, %s threads)\n", dev->p, dev->d, dev->label,
            cl->zero_copy ? "zero copy" : "copying",
            getenv("POCL_MAX_PTHREAD_COUNT") ? getenv("POCL_MAX_PTHREAD_COUNT") : "default");
  if ((st = lam__cl_build(ctx, cl)) < 0) goto cleanup;
  ctx->cl = cl;
  cl = NULL;
  st = LAM_OK;
cleanup:
  lam__cl_free(cl);
  free(L);
  return st;
}

int lam_ctx_cl_init(lam_ctx *ctx, double *build_ms) {
  int had = ctx->cl != NULL;
  int st = lam__cl_open(ctx);
  if (build_ms) *build_ms = (st == LAM_OK && !had) ? ctx->cl->build_ms : 0.0;
  return st;
}

const char *lam_ctx_cl_device_name(const lam_ctx *ctx) {
  return ctx && ctx->cl ? ctx->cl->name : "";
}

/* ------------------------------------------------------------------------ */
/* Kernels and launches                                                      */
/* ------------------------------------------------------------------------ */

static int lam__cl_kernel_get(lam_ctx *ctx, const char *name, lam__cl_kernel **out) {
  struct lam__cl *cl = ctx->cl;
  for (cl_uint i = 0; i < cl->nkernels; i++)
    if (strcmp(cl->kernels[i].name, name) == 0) {
      *out = &cl->kernels[i];
      return LAM_OK;
    }
  /* The table has one slot per kernel of the program, so a miss past it is
   * a name the program does not define. */
  cl_int err = CL_INVALID_KERNEL_NAME;
  cl_kernel k = NULL;
  if (cl->nkernels < cl->kernels_cap) k = clCreateKernel(cl->program, name, &err);
  if (err != CL_SUCCESS)
    return LAM__CLFAIL(ctx, err, "no kernel \"%s\" in the OpenCL program (kernels/*.cl): %s", name,
                       lam__clerr(err));
  lam__cl_kernel *e = &cl->kernels[cl->nkernels];
  size_t wg = 0;
  e->nargs = 0;
  clGetKernelInfo(k, CL_KERNEL_NUM_ARGS, sizeof e->nargs, &e->nargs, NULL);
  err = clGetKernelWorkGroupInfo(k, cl->device, CL_KERNEL_WORK_GROUP_SIZE, sizeof wg, &wg, NULL);
  e->local = (err == CL_SUCCESS && wg < LAM__CL_LOCAL) ? (wg >= 8 ? wg / 8 * 8 : 1) : LAM__CL_LOCAL;
  size_t len = strlen(name);
  char *copy = lam__alloc(ctx, len + 1, 1, "kernel name");
  if (!copy) {
    clReleaseKernel(k);
    return LAM_ENOMEM;
  }
  memcpy(copy, name, len + 1);
  e->name = copy;
  e->k = k;
  cl->nkernels++;
  *out = e;
  return LAM_OK;
}

static int lam__aligned(const void *p, size_t a) {
  return (uintptr_t)p % a == 0;
}

int lam__cl_launch(lam_ctx *ctx, const char *name, size_t global, const lam__clarg *args,
                   int nargs) {
  int st = lam__cl_open(ctx);
  if (st < 0) return st;
  struct lam__cl *cl = ctx->cl;
  lam__cl_kernel *kern = NULL;
  if ((st = lam__cl_kernel_get(ctx, name, &kern)) < 0) return st;
  if (nargs < 0 || (cl_uint)nargs != kern->nargs)
    return LAM_ERROR(ctx, LAM_EINTERNAL, "kernel %s takes %u arguments, launch passed %d", name,
                     kern->nargs, nargs);

  cl_mem *mem = lam__calloc(ctx, (size_t)nargs ? (size_t)nargs : 1, sizeof *mem, "OpenCL buffers");
  uint8_t *copied = lam__calloc(ctx, (size_t)nargs ? (size_t)nargs : 1, 1, "OpenCL flags");
  cl_int err = CL_SUCCESS;
  const char *what = "";
  int failed_arg = -1;
  if (!mem || !copied) {
    st = LAM_ENOMEM;
    goto cleanup;
  }

  for (int i = 0; i < nargs; i++) {
    const lam__clarg *a = &args[i];
    failed_arg = i;
    if (a->kind == LAM__ARG_SCALAR) {
      what = "clSetKernelArg";
      if ((err = clSetKernelArg(kern->k, (cl_uint)i, a->bytes, a->ptr)) != CL_SUCCESS) goto clfail;
      continue;
    }
    cl_mem b = cl->dummy;
    if (a->bytes > 0) {
      cl_mem_flags fl = a->kind == LAM__ARG_IN    ? CL_MEM_READ_ONLY
                        : a->kind == LAM__ARG_OUT ? CL_MEM_WRITE_ONLY
                                                  : CL_MEM_READ_WRITE;
      if (cl->zero_copy && lam__aligned(a->ptr, cl->addr_align)) {
        fl |= CL_MEM_USE_HOST_PTR;
      } else {
        copied[i] = 1;
        if (a->kind != LAM__ARG_OUT) fl |= CL_MEM_COPY_HOST_PTR;
      }
      what = "clCreateBuffer";
      mem[i] =
          clCreateBuffer(cl->context, fl, a->bytes,
                         (fl & (CL_MEM_USE_HOST_PTR | CL_MEM_COPY_HOST_PTR)) ? a->ptr : NULL, &err);
      if (err != CL_SUCCESS) goto clfail;
      b = mem[i];
    }
    what = "clSetKernelArg";
    if ((err = clSetKernelArg(kern->k, (cl_uint)i, sizeof b, &b)) != CL_SUCCESS) goto clfail;
  }
  failed_arg = -1;

  /* Bulk in fixed work-groups, then the remainder one item per group from
   * an offset: exactly `global` items, two compiled local sizes. */
  size_t L = kern->local;
  size_t bulk = global / L * L, rest = global - bulk, one = 1;
  what = "clEnqueueNDRangeKernel";
  if (bulk > 0 && (err = clEnqueueNDRangeKernel(cl->queue, kern->k, 1, NULL, &bulk, &L, 0, NULL,
                                                NULL)) != CL_SUCCESS)
    goto clfail;
  if (rest > 0 && (err = clEnqueueNDRangeKernel(cl->queue, kern->k, 1, &bulk, &rest, &one, 0, NULL,
                                                NULL)) != CL_SUCCESS)
    goto clfail;

  /* Make the results visible in the host arrays: read copies back; map and
   * unmap zero-copy buffers (the synchronisation point OpenCL requires).
   * All enqueued without blocking: the queue is in order, one clFinish
   * waits for everything. */
  for (int i = 0; i < nargs; i++) {
    const lam__clarg *a = &args[i];
    if (!mem[i] || a->kind == LAM__ARG_IN || a->kind == LAM__ARG_SCALAR) continue;
    failed_arg = i;
    if (copied[i]) {
      what = "clEnqueueReadBuffer";
      err = clEnqueueReadBuffer(cl->queue, mem[i], CL_FALSE, 0, a->bytes, a->ptr, 0, NULL, NULL);
      if (err != CL_SUCCESS) goto clfail;
    } else {
      what = "clEnqueueMapBuffer";
      void *p = clEnqueueMapBuffer(cl->queue, mem[i], CL_FALSE, CL_MAP_READ, 0, a->bytes, 0, NULL,
                                   NULL, &err);
      if (err != CL_SUCCESS) goto clfail;
      what = "clEnqueueUnmapMemObject";
      if ((err = clEnqueueUnmapMemObject(cl->queue, mem[i], p, 0, NULL, NULL)) != CL_SUCCESS)
        goto clfail;
    }
  }
  failed_arg = -1;
  what = "clFinish";
  if ((err = clFinish(cl->queue)) != CL_SUCCESS) goto clfail;
  st = LAM_OK;
  goto cleanup;

clfail:
  if (failed_arg >= 0)
    st = LAM__CLFAIL(ctx, err, "kernel %s over %zu items: %s failed on argument %d: %s", name,
                     global, what, failed_arg, lam__clerr(err));
  else
    st = LAM__CLFAIL(ctx, err, "kernel %s over %zu items: %s failed: %s", name, global, what,
                     lam__clerr(err));
  clFinish(cl->queue); /* nothing may still use the buffers released below */
cleanup:
  if (mem)
    for (int i = 0; i < nargs; i++)
      if (mem[i]) clReleaseMemObject(mem[i]);
  free(mem);
  free(copied);
  return st;
}
