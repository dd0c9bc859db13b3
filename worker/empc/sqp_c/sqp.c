/* The whole Gauss-Newton SQP solve of worker/empc/nmpc.py in C (the Python back end is
 * worker/empc/sqp_python.py): warm-start shift, cold start, the SQP iterations with the l1-merit
 * line search, the box QP (primal-dual active set, finished by a primal active set) or, with rate
 * bounds, the general-inequality active-set QP, the termination tests and the exact clipping of
 * the plan into the bounds.
 *
 * This file is appended to the CasADi-generated C of the stage model (empc_sqp_stage: x, u ->
 * x_next, A = dx_next/dx, B = dx_next/du) and of the tracking error (empc_sqp_track: x -> e,
 * de/dx), after a prelude of #defines written by worker/empc/compiled_sqp.py (sizes and the
 * algorithm's constants, taken from the Python modules so that there is one definition of each).
 * Every branch mirrors the Python reference (PythonSQP.solve and worker/empc/dense_qp.py) line by
 * line: the same active-set decisions, the same tie-breaking (first index of a minimum), the same
 * tolerances; only the rounding of sums differs (about 1e-16 relative).
 *
 * Matrices are dense and row-major here; CasADi's outputs are column-major. Everything lives on
 * the stack or in caller-owned buffers, so instances never share memory and the call is re-entrant
 * (ctypes releases the GIL around it).
 */

#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define NXS EMPC_STATE_SIZE
#define NUS EMPC_INPUT_SIZE
#define P EMPC_HORIZON
#define N (NUS * P)  /* decision variables of the condensed QP: the inputs u_0..u_{p-1} */
#define NS (NXS * P) /* states x_1..x_p of the multiple-shooting iterate */
#define MAX_ROWS (4 * N)

/* settings[]: problem data, written once by Python (compiled_sqp.ProblemData.settings). */
#define SET_BOUND 0                  /* [NUS] |u| bound per input (N*m, rad) */
#define SET_RATE (SET_BOUND + NUS)   /* [NUS] |u_k - u_{k-1}| bound (inf = none) */
#define SET_Q0 (SET_RATE + NUS)      /* weight of e(x_0)^2 (1/m^2) */
#define SET_WTRACK (SET_Q0 + 1)      /* [P] weight of e(x_k)^2, k = 1..p */
#define SET_WINPUT (SET_WTRACK + P)  /* [N] weight of each input squared */

/* state[]: warm-start memory kept between solves (views of it live in NMPC). */
#define ST_HAS_PREVIOUS 0
#define ST_HAS_ACTIVE 1
#define ST_U 2
#define ST_X (ST_U + N)
#define ST_ACTIVE (ST_X + NS)

/* out[]: the plan (bounded), its states with x_0 first, its cost, the last iterate (raw). */
#define OUT_PLAN 0
#define OUT_X (OUT_PLAN + N)
#define OUT_COST (OUT_X + NXS + NS)
#define OUT_ITER_U (OUT_COST + 1)
#define OUT_ITER_X (OUT_ITER_U + N)

/* info[]: attempts made, then (status, iterations) per attempt, then converged. */
#define INFO_ATTEMPTS 0
#define INFO_CONVERGED 5

enum {
  STATUS_CONVERGED = 1,
  STATUS_NON_FINITE = 2,
  STATUS_QP_FAILED = 3,
  STATUS_LINE_SEARCH_FAILED = 4,
  STATUS_MAX_ITERATIONS = 5,
};

typedef struct {
  double *settings;
  double *state;
  const double *x0;
  const double *u_prev;
  double *out;
  int *info;
  void *work; /* empc_sqp_layout's sizes[5] doubles: the large temporaries, off the stack */
} empc_sqp_buffers;

typedef struct {
  double H[N * N]; /* condensed Gauss-Newton Hessian J'J + regularisation */
  double g[N];     /* condensed gradient J'r */
  double S[NS * N];/* state steps per input step */
  double s[NS];    /* state steps at zero input step */
  double cost;
  double defect_l1;
  double model_cost;
} linearisation;

/* Temporaries too large for the stack at long horizons (about 1.2 kB * p^2). */
typedef struct {
  linearisation lin[2]; /* the current and the trial linearisation */
  double kkt[(N + MAX_ROWS) * (N + MAX_ROWS)];
  double C[MAX_ROWS * N];
} workspace;

typedef struct {
  const double *settings;
  workspace *ws;
  double lower[N], upper[N]; /* the input box, tiled over the horizon */
  double rate[N];            /* rate bound per element (inf = none) */
  int has_rate;
  const double *seed_active; /* active set of the previous solve, or NULL */
} problem;

/* --- CasADi calls ------------------------------------------------------------------------ */

static int stage_eval(const double *x, const double *u, double *x_next, double *A, double *B) {
  const casadi_real *arg[EMPC_STAGE_SZ_ARG];
  casadi_real *res[EMPC_STAGE_SZ_RES];
  casadi_int iw[EMPC_STAGE_SZ_IW + 1];
  casadi_real w[EMPC_STAGE_SZ_W + 1];
  arg[0] = x;
  arg[1] = u;
  res[0] = x_next;
  res[1] = A; /* NULL skips storing an output (the cold-start rollout needs x_next only) */
  res[2] = B;
  return empc_sqp_stage(arg, res, iw, w, 0);
}

static int track_eval(const double *x, double *error, double *gradient) {
  const casadi_real *arg[EMPC_TRACK_SZ_ARG];
  casadi_real *res[EMPC_TRACK_SZ_RES];
  casadi_int iw[EMPC_TRACK_SZ_IW + 1];
  casadi_real w[EMPC_TRACK_SZ_W + 1];
  arg[0] = x;
  res[0] = error;
  res[1] = gradient;
  return empc_sqp_track(arg, res, iw, w, 0);
}

/* --- small dense linear algebra ----------------------------------------------------------- */

/* Solve A x = b (A n x n row-major, overwritten) by LU with partial pivoting as LAPACK's dgesv:
 * the pivot is the first entry of largest magnitude; an exactly zero pivot is singular (1). */
static int lu_solve(int n, double *A, double *b) {
  for (int k = 0; k < n; ++k) {
    int pivot = k;
    double largest = fabs(A[k * n + k]);
    for (int i = k + 1; i < n; ++i) {
      double value = fabs(A[i * n + k]);
      if (value > largest) {
        largest = value;
        pivot = i;
      }
    }
    if (A[pivot * n + k] == 0.0) return 1;
    if (pivot != k) {
      for (int j = 0; j < n; ++j) {
        double t = A[k * n + j];
        A[k * n + j] = A[pivot * n + j];
        A[pivot * n + j] = t;
      }
      double t = b[k];
      b[k] = b[pivot];
      b[pivot] = t;
    }
    double inverse = 1.0 / A[k * n + k];
    for (int i = k + 1; i < n; ++i) {
      double factor = A[i * n + k] * inverse;
      A[i * n + k] = factor;
      if (factor != 0.0) {
        for (int j = k + 1; j < n; ++j) A[i * n + j] -= factor * A[k * n + j];
        b[i] -= factor * b[k];
      }
    }
  }
  for (int i = n - 1; i >= 0; --i) {
    double sum = b[i];
    for (int j = i + 1; j < n; ++j) sum -= A[i * n + j] * b[j];
    b[i] = sum / A[i * n + i];
  }
  return 0;
}

static void hessian_times(const double *H, const double *x, const double *g, double *out) {
  for (int i = 0; i < N; ++i) {
    double sum = 0.0;
    for (int j = 0; j < N; ++j) sum += H[i * N + j] * x[j];
    out[i] = sum + g[i];
  }
}

static double clip(double value, double lower, double upper) {
  /* np.clip(a, lo, hi) is minimum(maximum(a, lo), hi) */
  double raised = value < lower ? lower : value;
  return raised > upper ? upper : raised;
}

static int all_finite(const double *x, int n) {
  for (int i = 0; i < n; ++i)
    if (!isfinite(x[i])) return 0;
  return 1;
}

static double max_abs(const double *x, int n) {
  double largest = 0.0;
  for (int i = 0; i < n; ++i)
    if (fabs(x[i]) > largest) largest = fabs(x[i]);
  return largest;
}

/* --- box QP: dense_qp.primal_dual_active_set, then dense_qp.primal_active_set ------------- */

static int primal_dual_active_set(const double *H, const double *g, const double *lower,
                                  const double *upper, const double *initial, double *x_out) {
  double diagonal[N], x[N], multiplier[N], matrix[N * N], rhs[N], kept[N];
  unsigned char at_lower[N], at_upper[N], previous[2 * N];
  int have_previous = 0;
  for (int i = 0; i < N; ++i) {
    diagonal[i] = H[i * N + i] > 1e-300 ? H[i * N + i] : 1e-300;
    x[i] = initial ? clip(initial[i], lower[i], upper[i]) : 0.0;
    at_lower[i] = at_upper[i] = 0;
  }
  hessian_times(H, x, g, multiplier);
  for (int iteration = 1; iteration <= EMPC_PDAS_MAX_ITERATIONS; ++iteration) {
    int same = have_previous;
    for (int i = 0; i < N; ++i) {
      double predictor = x[i] - multiplier[i] / diagonal[i];
      at_lower[i] = predictor < lower[i];
      at_upper[i] = predictor > upper[i];
      if (have_previous && (previous[i] != at_lower[i] || previous[N + i] != at_upper[i]))
        same = 0;
    }
    if (same) break;
    for (int i = 0; i < N; ++i) {
      previous[i] = at_lower[i];
      previous[N + i] = at_upper[i];
    }
    have_previous = 1;
    /* Rows of fixed variables become x_i = bound; the others are the stationarity rows. */
    for (int i = 0; i < N; ++i) {
      int active = at_lower[i] || at_upper[i];
      for (int j = 0; j < N; ++j) matrix[i * N + j] = active ? (i == j ? 1.0 : 0.0) : H[i * N + j];
      rhs[i] = at_upper[i] ? upper[i] : (at_lower[i] ? lower[i] : -g[i]);
    }
    memcpy(kept, rhs, sizeof kept);
    if (lu_solve(N, matrix, rhs) != 0) {
      /* dgesv leaves the right-hand side in place; Python returns clip(nan_to_num(x)). */
      for (int i = 0; i < N; ++i) {
        double v = kept[i];
        v = isnan(v) ? 0.0 : (isinf(v) ? (v > 0 ? DBL_MAX : -DBL_MAX) : v);
        x_out[i] = clip(v, lower[i], upper[i]);
      }
      return 0;
    }
    memcpy(x, rhs, sizeof x);
    hessian_times(H, x, g, multiplier);
    for (int i = 0; i < N; ++i)
      if (!(at_lower[i] || at_upper[i])) multiplier[i] = 0.0;
  }
  double tolerance = EMPC_KKT_TOLERANCE * (1.0 + max_abs(g, N));
  int success = all_finite(x, N);
  for (int i = 0; i < N && success; ++i) {
    if (!(x[i] >= lower[i] - EMPC_KKT_TOLERANCE * (1.0 + fabs(lower[i])))) success = 0;
    if (!(x[i] <= upper[i] + EMPC_KKT_TOLERANCE * (1.0 + fabs(upper[i])))) success = 0;
    if (at_lower[i] && !(multiplier[i] >= -tolerance)) success = 0;
    if (at_upper[i] && !(multiplier[i] <= tolerance)) success = 0;
  }
  for (int i = 0; i < N; ++i) x_out[i] = clip(x[i], lower[i], upper[i]);
  return success;
}

static int primal_active_set(const double *H, const double *g, const double *lower,
                             const double *upper, const double *initial, double *x) {
  const int limit = 4 * N + 10;
  unsigned char at_lower[N], at_upper[N];
  double residual[N], step[N], matrix[N * N], rhs[N], multiplier[N];
  int free_index[N];
  for (int i = 0; i < N; ++i) {
    x[i] = clip(initial[i], lower[i], upper[i]);
    at_lower[i] = x[i] <= lower[i];
    at_upper[i] = (x[i] >= upper[i]) && !at_lower[i];
  }
  for (int iteration = 1; iteration <= limit; ++iteration) {
    int n_free = 0;
    for (int i = 0; i < N; ++i)
      if (!(at_lower[i] || at_upper[i])) free_index[n_free++] = i;
    hessian_times(H, x, g, residual);
    for (int i = 0; i < N; ++i) step[i] = 0.0;
    if (n_free > 0) {
      for (int a = 0; a < n_free; ++a) {
        for (int b = 0; b < n_free; ++b) matrix[a * n_free + b] = H[free_index[a] * N + free_index[b]];
        rhs[a] = -residual[free_index[a]];
      }
      if (lu_solve(n_free, matrix, rhs) != 0) return 0;
      for (int a = 0; a < n_free; ++a) step[free_index[a]] = rhs[a];
    }
    if (!all_finite(step, N)) return 0;
    /* Largest feasible fraction of the step along the free variables. */
    double fraction = 1.0;
    int blocking = -1, blocking_at_upper = 0;
    /* The lower bounds first, then the upper ones: an upper bound blocks only when strictly
       nearer, as in dense_qp.primal_active_set. */
    for (int side = 0; side < 2; ++side) {
      const double *bound = side ? upper : lower;
      double best = INFINITY;
      int index = -1;
      for (int i = 0; i < N; ++i) {
        int is_free = !(at_lower[i] || at_upper[i]);
        int towards = side ? step[i] > EMPC_QP_STEP_TOLERANCE : step[i] < -EMPC_QP_STEP_TOLERANCE;
        if (is_free && towards) {
          double ratio = (bound[i] - x[i]) / step[i];
          if (index < 0 || ratio < best) {
            best = ratio;
            index = i;
          }
        }
      }
      if (index >= 0 && best < fraction) {
        fraction = best;
        blocking = index;
        blocking_at_upper = side;
      }
    }
    double taken = fraction > 0.0 ? fraction : 0.0;
    for (int i = 0; i < N; ++i) x[i] = x[i] + taken * step[i];
    if (blocking >= 0) {
      /* A bound blocks the step: add it to the working set and minimise again. */
      if (blocking_at_upper) {
        x[blocking] = upper[blocking];
        at_upper[blocking] = 1;
      } else {
        x[blocking] = lower[blocking];
        at_lower[blocking] = 1;
      }
      continue;
    }
    /* Subspace minimum: the multipliers of the fixed variables must have the right sign. */
    hessian_times(H, x, g, multiplier);
    int release = -1;
    double worst = 0.0;
    for (int i = 0; i < N; ++i) {
      double violation = 0.0;
      if (at_lower[i] && multiplier[i] < -EMPC_MULTIPLIER_TOLERANCE) violation += -multiplier[i];
      if (at_upper[i] && multiplier[i] > EMPC_MULTIPLIER_TOLERANCE) violation += multiplier[i];
      if (violation != 0.0 && (release < 0 || violation > worst)) {
        worst = violation;
        release = i;
      }
    }
    if (release < 0) return 1;
    at_lower[release] = 0;
    at_upper[release] = 0;
  }
  return 0;
}

/* --- general inequalities: dense_qp.solve_inequality_qp ----------------------------------- */

static int inequality_qp(const double *H, const double *g, const double *C, const double *d, int rows,
                         const double *start, double *kkt, double *x) {
  const int limit = 6 * N + 20;
  int working[MAX_ROWS], in_working[MAX_ROWS];
  int m = 0;
  double residual[N], rhs[N + MAX_ROWS];
  double scale = 1.0 + max_abs(g, N);
  memcpy(x, start, N * sizeof(double));
  for (int r = 0; r < rows; ++r) in_working[r] = 0;
  for (int iteration = 1; iteration <= limit; ++iteration) {
    int size = N + m;
    hessian_times(H, x, g, residual);
    for (int i = 0; i < size * size; ++i) kkt[i] = 0.0;
    for (int i = 0; i < N; ++i)
      for (int j = 0; j < N; ++j) kkt[i * size + j] = H[i * N + j];
    for (int a = 0; a < m; ++a)
      for (int j = 0; j < N; ++j) {
        kkt[j * size + N + a] = C[working[a] * N + j];
        kkt[(N + a) * size + j] = C[working[a] * N + j];
      }
    for (int i = 0; i < N; ++i) rhs[i] = -residual[i];
    for (int a = 0; a < m; ++a) rhs[N + a] = 0.0;
    if (lu_solve(size, kkt, rhs) != 0 || !all_finite(rhs, size)) return 0;
    const double *step = rhs, *multipliers = rhs + N;
    double fraction = 1.0, best = INFINITY;
    int blocking = -1, index = -1;
    for (int r = 0; r < rows; ++r) {
      double slope = 0.0, value = 0.0;
      for (int j = 0; j < N; ++j) {
        slope += C[r * N + j] * step[j];
        value += C[r * N + j] * x[j];
      }
      if (slope > EMPC_QP_STEP_TOLERANCE && !in_working[r]) {
        double slack = d[r] - value;
        double ratio = (slack > 0.0 ? slack : 0.0) / slope;
        if (index < 0 || ratio < best) {
          best = ratio;
          index = r;
        }
      }
    }
    if (index >= 0 && best < 1.0) {
      fraction = best;
      blocking = index;
    }
    for (int j = 0; j < N; ++j) x[j] = x[j] + fraction * step[j];
    if (blocking >= 0) {
      working[m++] = blocking;
      in_working[blocking] = 1;
      continue;
    }
    /* Full step: optimal when no multiplier of the working set is negative, else drop the most
     * negative one (first index of the minimum, as np.argmin). */
    if (m == 0) return 1;
    int drop = 0;
    for (int a = 1; a < m; ++a)
      if (multipliers[a] < multipliers[drop]) drop = a;
    if (multipliers[drop] >= -EMPC_KKT_TOLERANCE * scale) return 1;
    in_working[working[drop]] = 0;
    for (int a = drop; a < m - 1; ++a) working[a] = working[a + 1];
    --m;
  }
  return 0;
}

/* --- the NMPC pieces --------------------------------------------------------------------- */

/* mpc_problem.within_bounds: clip element by element, rate bound first, then the box. */
static void within_bounds(const problem *pb, const double *U, const double *u_prev, double *out) {
  const double *bound = pb->settings + SET_BOUND;
  for (int i = 0; i < N; ++i) out[i] = clip(U[i], -bound[i % NUS], bound[i % NUS]);
  if (!pb->has_rate) return;
  double previous[NUS];
  for (int c = 0; c < NUS; ++c) previous[c] = clip(u_prev[c], -bound[c], bound[c]);
  for (int k = 0; k < P; ++k)
    for (int c = 0; c < NUS; ++c) {
      double rate = pb->rate[k * NUS + c];
      double step = clip(out[k * NUS + c], previous[c] - rate, previous[c] + rate);
      out[k * NUS + c] = clip(step, -bound[c], bound[c]);
      previous[c] = out[k * NUS + c];
    }
}

/* The Gauss-Newton QP data at (U, X): the computation of empc_gn_qp in mpc_problem.build_functions. */
static void evaluate(const problem *pb, const double *x0, const double *U, const double *X,
                     linearisation *lin) {
  const double *weights = pb->settings + SET_WTRACK;
  const double *input_weights = pb->settings + SET_WINPUT;
  double sensitivity[NXS * N], offset[NXS], next_sensitivity[NXS * N], next_offset[NXS];
  double predicted[NXS], A[NXS * NXS], B[NXS * NUS], gradient[NXS];
  double jacobian[P * N], residual[P], error0, error, ok = 0.0;
  memset(sensitivity, 0, sizeof sensitivity);
  memset(offset, 0, sizeof offset);
  if (track_eval(x0, &error0, gradient) != 0) ok = NAN;
  double tracking0 = pb->settings[SET_Q0] * error0 * error0;
  double cost = tracking0;
  double defect_l1 = 0.0;
  for (int k = 0; k < P; ++k) {
    const double *x_k = k == 0 ? x0 : X + (k - 1) * NXS;
    if (stage_eval(x_k, U + k * NUS, predicted, A, B) != 0) ok = NAN;
    /* sensitivity <- A sensitivity + [0 .. B_k .. 0]: columns of earlier inputs come through
     * A, block k is B_k, later blocks are still zero (rows contiguous so the loops vectorise). */
    const int filled = k * NUS;
    for (int i = 0; i < NXS; ++i) {
      double defect = predicted[i] - X[k * NXS + i];
      defect_l1 += fabs(defect);
      double sum = 0.0;
      for (int j = 0; j < NXS; ++j) sum += A[i + j * NXS] * offset[j];
      next_offset[i] = sum + defect;
      double *row = next_sensitivity + i * N;
      for (int c = 0; c < N; ++c) row[c] = 0.0;
      for (int j = 0; j < NXS; ++j) {
        const double a = A[i + j * NXS];
        const double *from = sensitivity + j * N;
        for (int c = 0; c < filled; ++c) row[c] += a * from[c];
      }
      for (int c = 0; c < NUS; ++c) row[filled + c] = B[i + c * NXS];
    }
    memcpy(sensitivity, next_sensitivity, sizeof sensitivity);
    memcpy(offset, next_offset, sizeof offset);
    memcpy(lin->S + k * NXS * N, sensitivity, sizeof sensitivity);
    memcpy(lin->s + k * NXS, offset, sizeof offset);
    if (track_eval(X + k * NXS, &error, gradient) != 0) ok = NAN;
    double root = sqrt(weights[k]);
    double along = 0.0;
    for (int j = 0; j < NXS; ++j) along += gradient[j] * offset[j];
    residual[k] = root * (error + along);
    double *jacobian_row = jacobian + k * N;
    for (int c = 0; c < N; ++c) jacobian_row[c] = 0.0;
    for (int j = 0; j < NXS; ++j) {
      const double weight = gradient[j];
      const double *from = sensitivity + j * N;
      for (int c = 0; c < N; ++c) jacobian_row[c] += weight * from[c];
    }
    for (int c = 0; c < N; ++c) jacobian_row[c] *= root;
    cost += weights[k] * error * error;
  }
  double model_cost = tracking0;
  for (int k = 0; k < P; ++k) model_cost += residual[k] * residual[k];
  for (int c = 0; c < N; ++c) {
    double root = sqrt(input_weights[c]);
    double scaled = root * U[c];
    cost += scaled * scaled;
    model_cost += scaled * scaled;
    double gradient_c = root * scaled;
    for (int k = 0; k < P; ++k) gradient_c += jacobian[k * N + c] * residual[k];
    lin->g[c] = gradient_c;
    for (int r = 0; r <= c; ++r) {
      double sum = r == c ? root * root + EMPC_HESSIAN_REGULARISATION : 0.0;
      for (int k = 0; k < P; ++k) sum += jacobian[k * N + r] * jacobian[k * N + c];
      lin->H[r * N + c] = sum;
      lin->H[c * N + r] = sum;
    }
  }
  lin->cost = cost + ok;
  lin->defect_l1 = defect_l1 + ok;
  lin->model_cost = model_cost;
}

static int linearisation_finite(const linearisation *lin) {
  return isfinite(lin->cost) && isfinite(lin->defect_l1) && all_finite(lin->H, N * N) &&
         all_finite(lin->g, N);
}

/* PythonSQP.solve_qp: the SQP step du, or 0 when the QP fails. */
static int solve_qp(const problem *pb, const linearisation *lin, const double *U,
                    const double *u_prev, double *du) {
  double lower[N], upper[N];
  for (int i = 0; i < N; ++i) {
    lower[i] = pb->lower[i] - U[i];
    upper[i] = pb->upper[i] - U[i];
  }
  if (!pb->has_rate) {
    double seed[N], fast[N];
    const double *initial = NULL;
    if (pb->seed_active) { /* PythonSQP._qp_seed: start at the bounds active in the previous solve */
      for (int i = 0; i < N; ++i)
        seed[i] = pb->seed_active[i] > 0 ? upper[i] : (pb->seed_active[i] < 0 ? lower[i] : 0.0);
      initial = seed;
    }
    if (primal_dual_active_set(lin->H, lin->g, lower, upper, initial, fast)) {
      memcpy(du, fast, sizeof fast);
      return 1;
    }
    return primal_active_set(lin->H, lin->g, lower, upper, fast, du);
  }
  /* Rows [I; -I; D; -D] (rate rows only where a bound is set) of C du <= d. */
  double *C = pb->ws->C, d[MAX_ROWS], offset[N], bounded[N], start[N];
  int rows = 0;
  for (int i = 0; i < N; ++i) offset[i] = U[i] - (i >= NUS ? U[i - NUS] : u_prev[i]);
  memset(C, 0, sizeof pb->ws->C);
  for (int i = 0; i < N; ++i, ++rows) {
    C[rows * N + i] = 1.0;
    d[rows] = upper[i];
  }
  for (int i = 0; i < N; ++i, ++rows) {
    C[rows * N + i] = -1.0;
    d[rows] = -lower[i];
  }
  for (int sign = 1; sign >= -1; sign -= 2)
    for (int i = 0; i < N; ++i) {
      if (!isfinite(pb->rate[i])) continue;
      C[rows * N + i] = sign;
      if (i >= NUS) C[rows * N + i - NUS] = -sign;
      d[rows] = pb->rate[i] - sign * offset[i];
      ++rows;
    }
  /* A feasible start: the current plan projected into the bounds, as a step. */
  within_bounds(pb, U, u_prev, bounded);
  for (int i = 0; i < N; ++i) start[i] = bounded[i] - U[i];
  return inequality_qp(lin->H, lin->g, C, d, rows, start, pb->ws->kkt, du);
}

typedef struct {
  double U[N], X[NS];
  double cost;
  int status, iterations;
  double active[N];
} outcome;

/* PythonSQP.solve: Gauss-Newton SQP with an l1 exact-penalty merit function and backtracking. */
static void solve_sqp(const problem *pb, const double *x0, const double *u_prev,
                      const double *start_U, const double *start_X, int max_iterations,
                      outcome *result) {
  linearisation *lin = &pb->ws->lin[0], *trial_lin = &pb->ws->lin[1];
  double U[N], X[NS], du[N], dX[NS], trial_U[N], trial_X[NS];
  for (int i = 0; i < N; ++i) U[i] = clip(start_U[i], pb->lower[i], pb->upper[i]);
  memcpy(X, start_X, sizeof X);
  evaluate(pb, x0, U, X, lin);
  double penalty = EMPC_INITIAL_MERIT_PENALTY;
  for (int iteration = 1; iteration <= max_iterations; ++iteration) {
    result->iterations = iteration;
    memcpy(result->U, U, sizeof U);
    memcpy(result->X, X, sizeof X);
    result->cost = lin->cost;
    if (!linearisation_finite(lin)) {
      result->status = STATUS_NON_FINITE;
      return;
    }
    if (!solve_qp(pb, lin, U, u_prev, du)) {
      result->status = STATUS_QP_FAILED;
      return;
    }
    double largest_du = 0.0, largest_dX = 0.0;
    for (int r = 0; r < NS; ++r) {
      double sum = 0.0;
      for (int c = 0; c < N; ++c) sum += lin->S[r * N + c] * du[c];
      dX[r] = sum + lin->s[r];
      /* NaN must fail the test as it does in np.max (S and s are not checked for finiteness) */
      if (!(fabs(dX[r]) <= largest_dX)) largest_dX = isnan(dX[r]) ? INFINITY : fabs(dX[r]);
    }
    for (int c = 0; c < N; ++c) {
      double scaled = fabs(du[c]) / pb->upper[c]; /* the step relative to its input's bound */
      if (scaled > largest_du) largest_du = scaled;
    }
    if (largest_du < EMPC_STEP_TOLERANCE && largest_dX < EMPC_STATE_STEP_TOLERANCE) {
      for (int c = 0; c < N; ++c) {
        double value = clip(U[c] + du[c], pb->lower[c], pb->upper[c]);
        result->U[c] = value;
        result->active[c] = (value >= pb->upper[c]) - (value <= pb->lower[c]);
      }
      for (int r = 0; r < NS; ++r) result->X[r] = X[r] + dX[r];
      result->status = STATUS_CONVERGED;
      return;
    }
    /* Decrease predicted by the Gauss-Newton model of the full step; the penalty grows until the
     * merit function predicts a decrease (Nocedal & Wright 18.36). */
    double g_du = 0.0, du_H_du = 0.0;
    for (int r = 0; r < N; ++r) {
      g_du += lin->g[r] * du[r];
      double row = 0.0;
      for (int c = 0; c < N; ++c) row += lin->H[r * N + c] * du[c];
      du_H_du += du[r] * row;
    }
    double model_at_step = lin->model_cost + 2.0 * g_du + du_H_du;
    double cost_decrease = lin->cost - model_at_step;
    if (lin->defect_l1 > 0.0 && cost_decrease < 0.0) {
      double needed = -cost_decrease / ((1.0 - EMPC_PENALTY_DECREASE_SHARE) * lin->defect_l1);
      if (needed > penalty) penalty = needed;
    }
    double predicted = cost_decrease + penalty * lin->defect_l1;
    if (0.0 > predicted) predicted = 0.0; /* Python's max(predicted, 0.0) */
    double merit = lin->cost + penalty * lin->defect_l1;
    double step = 1.0;
    int accepted = 0;
    for (int backtrack = 0; backtrack < EMPC_MAX_BACKTRACKS; ++backtrack) {
      for (int c = 0; c < N; ++c) trial_U[c] = U[c] + step * du[c];
      for (int r = 0; r < NS; ++r) trial_X[r] = X[r] + step * dX[r];
      evaluate(pb, x0, trial_U, trial_X, trial_lin);
      double trial_merit = trial_lin->cost + penalty * trial_lin->defect_l1;
      if (trial_merit <= merit - EMPC_ARMIJO_FRACTION * step * predicted) { /* false for NaN */
        accepted = 1;
        break;
      }
      step *= 0.5;
    }
    if (!accepted) {
      result->status = STATUS_LINE_SEARCH_FAILED;
      return;
    }
    memcpy(U, trial_U, sizeof U);
    memcpy(X, trial_X, sizeof X);
    linearisation *swap = lin;
    lin = trial_lin;
    trial_lin = swap;
  }
  memcpy(result->U, U, sizeof U);
  memcpy(result->X, X, sizeof X);
  result->cost = lin->cost;
  result->iterations = max_iterations;
  result->status = STATUS_MAX_ITERATIONS;
}

static void setup(problem *pb, const double *settings) {
  pb->settings = settings;
  pb->has_rate = 0;
  for (int i = 0; i < N; ++i) {
    pb->upper[i] = settings[SET_BOUND + i % NUS];
    pb->lower[i] = -pb->upper[i];
    pb->rate[i] = settings[SET_RATE + i % NUS];
    if (isfinite(pb->rate[i])) pb->has_rate = 1;
  }
  pb->seed_active = NULL;
}

/* --- entry points (ctypes) ---------------------------------------------------------------- */

/* Predicted states x_1..x_p (NS) of the model from x0 under U; 1 when all finite. */
int empc_sqp_rollout(const double *x0, const double *U, double *X) {
  const double *state = x0;
  int ok = 1;
  for (int k = 0; k < P; ++k) {
    if (stage_eval(state, U + k * NUS, X + k * NXS, NULL, NULL) != 0) ok = 0;
    state = X + k * NXS;
  }
  return ok && all_finite(X, NS);
}

int empc_sqp_layout(int *sizes) {
  sizes[0] = SET_WINPUT + N;  /* settings */
  sizes[1] = ST_ACTIVE + N;   /* state */
  sizes[2] = OUT_ITER_X + NS; /* out */
  sizes[3] = INFO_CONVERGED + 1;
  sizes[4] = P;
  sizes[5] = (int)((sizeof(workspace) + sizeof(double) - 1) / sizeof(double));
  return 0;
}

/* One NMPC solve: SQP from the shifted previous plan, then from the cold guess. Returns 1 when an
 * attempt converged (the plan is in out[], the state updated), else 0 (out[] holds the last
 * iterate for the failure report and the caller tries IPOPT), -1 for non-finite inputs. */
int empc_sqp_solve(const empc_sqp_buffers *buffers, int shift, int max_iterations) {
  problem pb;
  outcome result;
  double start_U[N], start_X[NS];
  double *state = buffers->state, *out = buffers->out;
  int *info = buffers->info;
  const double *x0 = buffers->x0, *u_prev = buffers->u_prev;
  info[INFO_ATTEMPTS] = 0;
  info[INFO_CONVERGED] = 0;
  if (!all_finite(x0, NXS) || !all_finite(u_prev, NUS)) return -1;
  setup(&pb, buffers->settings);
  pb.ws = (workspace *)buffers->work;
  if (state[ST_HAS_ACTIVE] != 0.0) pb.seed_active = state + ST_ACTIVE;
  if (shift < 0) shift = 0;
  for (int attempt = 0; attempt < 2; ++attempt) {
    if (attempt == 0) {
      if (state[ST_HAS_PREVIOUS] == 0.0) continue;
      /* NMPC._warm_start: the previous plan shifted by `shift` steps, its last element held. */
      for (int i = 0; i < P; ++i) {
        int keep = i + shift < P - 1 ? i + shift : P - 1;
        memcpy(start_U + i * NUS, state + ST_U + keep * NUS, NUS * sizeof(double));
        memcpy(start_X + i * NXS, state + ST_X + keep * NXS, NXS * sizeof(double));
      }
    } else {
      /* NMPC._cold_start: zero input, the model rolled out from x0 (skipped when not finite). */
      memset(start_U, 0, sizeof start_U);
      if (!empc_sqp_rollout(x0, start_U, start_X)) continue;
    }
    solve_sqp(&pb, x0, u_prev, start_U, start_X, max_iterations, &result);
    int n = info[INFO_ATTEMPTS]++;
    info[1 + 2 * n] = result.status;
    info[2 + 2 * n] = result.iterations;
    memcpy(out + OUT_ITER_U, result.U, sizeof result.U);
    memcpy(out + OUT_ITER_X, result.X, sizeof result.X);
    out[OUT_COST] = result.cost;
    if (result.status == STATUS_CONVERGED) {
      info[INFO_CONVERGED] = 1;
      memcpy(state + ST_U, result.U, sizeof result.U);
      memcpy(state + ST_X, result.X, sizeof result.X);
      memcpy(state + ST_ACTIVE, result.active, sizeof result.active);
      state[ST_HAS_PREVIOUS] = 1.0;
      state[ST_HAS_ACTIVE] = 1.0;
      within_bounds(&pb, result.U, u_prev, out + OUT_PLAN);
      memcpy(out + OUT_X, x0, NXS * sizeof(double));
      memcpy(out + OUT_X + NXS, result.X, sizeof result.X);
      return 1;
    }
  }
  return 0;
}

/* The QP solvers alone, for tests against worker/empc/dense_qp.py (N variables; H row-major). */
int empc_sqp_box_qp(const double *H, const double *g, const double *lower, const double *upper,
                    const double *initial, double *x) {
  double fast[N];
  if (primal_dual_active_set(H, g, lower, upper, initial, fast)) {
    memcpy(x, fast, sizeof fast);
    return 1;
  }
  return primal_active_set(H, g, lower, upper, fast, x);
}

int empc_sqp_inequality_qp(const double *H, const double *g, const double *C, const double *d,
                           int rows, const double *start, double *x) {
  if (rows < 0 || rows > MAX_ROWS) return 0;
  double *kkt = malloc(sizeof(double) * (N + MAX_ROWS) * (N + MAX_ROWS));
  if (!kkt) return 0;
  int ok = inequality_qp(H, g, C, d, rows, start, kkt, x);
  free(kkt);
  return ok;
}
