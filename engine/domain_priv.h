/*
 * domain_priv.h — the domain's layout, shared by engine/domain.c and
 * engine/solver.c (library-internal; not part of lamina.h).
 */
#ifndef LAM_DOMAIN_PRIV_H
#define LAM_DOMAIN_PRIV_H

#include "internal.h"

/* A component is pinned whole when its kept area is at most
 * LAM__ISLAND_AREA_REL * s^2, s = max(bbox diagonal, largest |coordinate|):
 * then sqrt(area) <= 1e-10 s, so its edge vectors, formed from coordinates
 * rounded at ~1e-16 s, keep fewer than ~6 correct digits and the solve of
 * that component (relative to its own size) would be noise (DESIGN §2). */
#define LAM__ISLAND_AREA_REL 1e-20

/* Largest coordinate, and 1 / the smallest bounding-box diagonal, that a
 * domain accepts (domain.c validate: squared areas must stay normal). */
#define LAM__COORD_MAX 1e50

struct lam_domain {
  lam_mesh *mesh;          /* own copy */
  lam_topology *topo;      /* over kept triangles */
  lam_domain_opts opts;
  lam_domain_info info;
  /* per triangle (kernels/kernels.h lam__geom_out) */
  double *area, *normal, *grad, *frame, *cot, *g;
  double *tgrad, *tdiv;    /* #F by 4: lam__deform_tgrad (kernels/levels.h) of
                              grad and of g */
  uint8_t *flags;          /* LAM_TRI_* */
  uint8_t *kept;           /* 0/1 */
  /* cotan stiffness: upper triangle (row <= col) in compressed columns,
   * #V columns, sorted rows, diagonal last in each column (every column has
   * one, 0 for vertices on no kept triangle). Lp #V+1, Li/Lx Lp[#V]. */
  int64_t *Lp, *Li;
  double *Lx;
  /* default gauge */
  int32_t *pins, npins;
  int32_t islands;         /* components pinned whole (LAM__ISLAND_AREA_REL) */
  int32_t island_vertices;
};

#endif
