// eigen.cpp — Eigen's SimplicialLLT / SimplicialLDLT (libigl's solver path)
// on the same reduced stiffness matrix, for bench/solver.c. Built only for
// the benchmark.
#include <Eigen/Sparse>
#include <chrono>
#include <cstdint>
#include <vector>

namespace {
double now_ms() {
  using namespace std::chrono;
  return duration<double, std::milli>(steady_clock::now().time_since_epoch()).count();
}

template <class Solver>
int run(const Eigen::SparseMatrix<double> &A, const Eigen::MatrixXd &B, double *X, double t[4]) {
  Solver s;
  double t0 = now_ms();
  s.analyzePattern(A);
  double t1 = now_ms();
  s.factorize(A);
  double t2 = now_ms();
  if (s.info() != Eigen::Success) return -1;
  Eigen::MatrixXd Y = s.solve(B);
  double t3 = now_ms();
  t[0] = t1 - t0;
  t[1] = t2 - t1;
  t[2] = t3 - t2;
  t[3] = (double)s.matrixL().nestedExpression().nonZeros();
  Eigen::Map<Eigen::MatrixXd>(X, Y.rows(), Y.cols()) = Y;
  return 0;
}
}  // namespace

// A: n x n upper triangle in compressed-column form; B, X: n x 3 column-major.
// which: 0 = SimplicialLLT, 1 = SimplicialLDLT. t: analyze, factor, solve ms,
// nnz of the factor.
extern "C" int lam_bench_eigen(int64_t n, const int64_t *Ap, const int64_t *Ai,
                               const double *Ax, const double *B, double *X,
                               int which, double t[4]) {
  std::vector<Eigen::Triplet<double>> trip;
  trip.reserve((size_t)Ap[n]);
  for (int64_t j = 0; j < n; j++)
    for (int64_t p = Ap[j]; p < Ap[j + 1]; p++) trip.emplace_back((int)Ai[p], (int)j, Ax[p]);
  Eigen::SparseMatrix<double> A((int)n, (int)n);
  A.setFromTriplets(trip.begin(), trip.end());
  Eigen::Map<const Eigen::MatrixXd> Bm(B, n, 3);
  Eigen::MatrixXd Bc = Bm;
  if (which == 0)
    return run<Eigen::SimplicialLLT<Eigen::SparseMatrix<double>, Eigen::Upper>>(A, Bc, X, t);
  return run<Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>, Eigen::Upper>>(A, Bc, X, t);
}
