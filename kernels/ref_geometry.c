/* PLACEHOLDER: replaced by the real implementation before commit. */
#include "kernels.h"
void lam__ref_geometry(int32_t nv, const double *V, int32_t nf, const int32_t *F, double eps, double cot_max, const lam__geom_out *out, int threads) {}
void lam__ref_jacobian(int32_t nv, const double *Y, int32_t nf, const int32_t *F, const double *grad, double *J, int threads) {}
void lam__ref_divergence(int32_t nv, int32_t nf, const int32_t *vt_off, const int32_t *vt, const double *g, const double *W, double *b, int threads) {}
