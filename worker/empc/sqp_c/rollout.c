/* Closed-loop rollouts of the event-triggered MPC in C: K steps of EventTriggeredMPCEnv.step in
 * one call (worker/empc/rollout.py).
 *
 * Appended after sqp.c (so the SQP solve, its layout macros and the CasADi-generated stage and
 * tracking functions are in scope) and after the CasADi C of the env's own step Functions:
 * empc_env_plant_step (the plant: the same generated code the env evaluates, so the same
 * numbers), empc_env_model_step (the MPC model's x_bar under the held input, for
 * scenario.stale_prediction = "model") and empc_rollout_nominal_step (the MPC's prediction
 * model in place of the plant, with the same cost outputs: the lookahead's "nominal" model).
 *
 * Each step mirrors EventTriggeredMPCEnv.step line by line: the forced first solve, the guard,
 * the solve (the SQP of sqp.c from the same warm-start memory; when both SQP attempts fail, the
 * caller's fallback, which runs NMPC.solve's IPOPT in Python), the plan index min(k, p-1), the
 * plant step, the stale-prediction rule for x_bar, the reward -l dt - rho_c a, divergence and
 * truncation. A rule (or a given action sequence) decides each step from the snapshot, as the
 * baseline trigger policies decide from the info dict of the step before.
 */

/* The snapshot (doubles): everything EventTriggeredMPCEnv.step reads and writes. */
#define SN_X 0                        /* plant state (the measured state: no measurement noise) */
#define SN_X_BAR (SN_X + NXS)         /* the plan's prediction of the state */
#define SN_U_PREV (SN_X_BAR + NXS)    /* input applied in the previous step */
#define SN_PLAN_U (SN_U_PREV + NUS)   /* plan in force u_0..u_{p-1} */
#define SN_PLAN_X (SN_PLAN_U + N)     /* its predicted states x_0..x_p */
#define SN_ERROR (SN_PLAN_X + NXS * (P + 1)) /* tracking error of the state (m) */
#define SN_STEPS_SINCE (SN_ERROR + 1) /* steps since the last successful solve */
#define SN_STEP_INDEX (SN_STEPS_SINCE + 1)
#define SN_DONE (SN_STEP_INDEX + 1)
#define SN_SOLVES (SN_DONE + 1)
#define SN_FAILURES (SN_SOLVES + 1)
#define SN_SQP (SN_FAILURES + 1)      /* the SQP's warm-start memory (sqp.c's state[]) */
#define SN_SIZE (SN_SQP + ST_ACTIVE + N)

/* The IPOPT fallback (NMPC.solve in Python, from the same warm-start memory): 1 when solved, the
 * plan written into plan_U, plan_X; the warm-start memory updated either way. */
typedef int (*empc_rollout_fallback)(const double *x0, const double *u_prev, int shift,
                                     double *sqp_state, double *plan_U, double *plan_X);

typedef struct {
  double *settings;              /* sqp.c's settings[] */
  void *work;                    /* sqp.c's workspace */
  empc_rollout_fallback fallback; /* NULL: a solve whose SQP attempts fail has failed */
  double dt;
  double rho_c;
  double divergence_threshold; /* scenario.divergence_threshold_m2 */
  double divergence_penalty;
  double q_tracking;
  double guard_max_error; /* guard.max_tracking_error_m (used when has_guard_error) */
  int has_guard_error;
  int guard_max_steps; /* guard.max_steps_since_event, 0 = none */
  int steps_per_episode;
  int max_iterations;
  int stale_model; /* scenario.stale_prediction == "model" */
} empc_rollout_problem;

enum {
  RULE_ALWAYS = 0,
  RULE_NEVER = 1,
  RULE_PERIOD = 2,                    /* steps 0, k, 2k, ... of the episode */
  RULE_TRACKING_ERROR = 3,            /* e^2 > threshold */
  RULE_STATE_DEVIATION = 4,           /* ||x_hat - x_bar|| (float32 entries) > threshold */
  RULE_TRACKING_ERROR_OR_STEPS = 5,   /* e^2 > threshold or k >= max_steps */
  RULE_LOOKAHEAD = 6,                 /* the cheaper of solve / skip, then rule `base` */
};

typedef struct {
  int kind;
  int period;    /* RULE_PERIOD */
  int max_steps; /* RULE_TRACKING_ERROR_OR_STEPS */
  int base;      /* RULE_LOOKAHEAD: index of the base rule in the rules array */
  int horizon;   /* RULE_LOOKAHEAD: steps of the base rule after the choice, <= 0 = to the end */
  int nominal;   /* RULE_LOOKAHEAD: simulate the MPC's model instead of the plant */
  double threshold;
} empc_rollout_rule;

typedef struct {
  const empc_rollout_problem *pb;
  const empc_rollout_rule *rules;
  double *cache; /* per rule: the lookahead's branch cache (cache_block doubles), or NULL */
  long simulated; /* env steps simulated, lookahead branches included */
} rollout_context;

/* The lookahead's branch cache. With the horizon to the episode's end, the branch a lookahead
 * chose at step t is, from its second step on, the base rule followed from s_{t+1}: exactly one
 * of the two branches the decision at t+1 simulates. Each rule keeps the record of its last
 * chosen branch (the snapshot after every step, the step costs, the requested actions); when
 * the state it decides at is bit for bit the record's state after `offset + 1` steps, that
 * branch's cost to go is summed from the record (the same costs in the same order, so the same
 * value) and only the other branch is simulated. Any other state simulates both. */
#define CACHE_VALID 0
#define CACHE_WHICH 1  /* which of the two records holds the chosen branch */
#define CACHE_OFFSET 2 /* the record's step whose resulting state the next decision meets */
#define CACHE_COUNT 3  /* steps in that record */
#define CACHE_MODE 4   /* simulated model of the record (nominal or plant) */
#define CACHE_HEADER 5

static size_t record_size(int steps) { return (size_t)steps * (SN_SIZE + 2); }

static size_t cache_block(int steps) { return CACHE_HEADER + 2 * record_size(steps); }

typedef struct {
  double *states;  /* [steps][SN_SIZE]: the snapshot after each step */
  double *costs;   /* [steps] */
  double *actions; /* [steps]: the requested action of each step */
} branch_record;

static branch_record record_of(double *block, int which, int steps) {
  branch_record record;
  record.states = block + CACHE_HEADER + which * record_size(steps);
  record.costs = record.states + (size_t)steps * SN_SIZE;
  record.actions = record.costs + steps;
  return record;
}

typedef int (*casadi_step)(const casadi_real **arg, casadi_real **res, casadi_int *iw,
                           casadi_real *w, int mem);

/* One of the generated step Functions: (x, u) -> (out0, out1). */
static void call_step(casadi_step function, const double *x, const double *u, double *out0,
                      double *out1) {
  const casadi_real *arg[EMPC_ROLLOUT_SZ_ARG];
  casadi_real *res[EMPC_ROLLOUT_SZ_RES];
  casadi_int iw[EMPC_ROLLOUT_SZ_IW + 1];
  casadi_real w[EMPC_ROLLOUT_SZ_W + 1];
  arg[0] = x;
  arg[1] = u;
  res[0] = out0;
  res[1] = out1;
  function(arg, res, iw, w, 0);
}

/* NMPC.solve from the snapshot's measured state: 1 solved (plan stored), 0 failed. */
static int solve_into(const empc_rollout_problem *pb, double *sn) {
  double out[OUT_ITER_X + NS];
  int info[INFO_CONVERGED + 1];
  empc_sqp_buffers buffers;
  int shift = (int)sn[SN_STEPS_SINCE];
  buffers.settings = pb->settings;
  buffers.state = sn + SN_SQP;
  buffers.x0 = sn + SN_X;
  buffers.u_prev = sn + SN_U_PREV;
  buffers.out = out;
  buffers.info = info;
  buffers.work = pb->work;
  int code = empc_sqp_solve(&buffers, shift, pb->max_iterations);
  if (code == 1) {
    memcpy(sn + SN_PLAN_U, out + OUT_PLAN, N * sizeof(double));
    memcpy(sn + SN_PLAN_X, out + OUT_X, NXS * (P + 1) * sizeof(double));
    return 1;
  }
  if (code == 0 && pb->fallback)
    return pb->fallback(sn + SN_X, sn + SN_U_PREV, shift, sn + SN_SQP, sn + SN_PLAN_U,
                        sn + SN_PLAN_X) == 1;
  return 0; /* non-finite input (-1), or no fallback */
}

/* EventTriggeredMPCEnv._guard_fires at the decision state. */
static int guard_fires(const empc_rollout_problem *pb, const double *sn) {
  if (pb->guard_max_steps > 0 && sn[SN_STEPS_SINCE] >= pb->guard_max_steps) return 1;
  return pb->has_guard_error && fabs(sn[SN_ERROR]) >= pb->guard_max_error;
}

/* One EventTriggeredMPCEnv.step(requested): returns the cost (-reward), sets *executed. */
static double env_step(const empc_rollout_problem *pb, double *sn, int requested, int nominal,
                       int *executed_out) {
  int executed = sn[SN_STEP_INDEX] == 0.0 ? 1 : requested; /* step 0: forced */
  if (!executed && (pb->guard_max_steps > 0 || pb->has_guard_error))
    executed = guard_fires(pb, sn);
  if (executed) {
    sn[SN_SOLVES] += 1.0;
    if (solve_into(pb, sn))
      sn[SN_STEPS_SINCE] = 0.0;
    else
      sn[SN_FAILURES] += 1.0;
  }
  int steps = (int)sn[SN_STEPS_SINCE];
  double u[NUS], x_next[NXS], scalars[3], bar_next[NXS], model_check = 0.0;
  memcpy(u, sn + SN_PLAN_U + NUS * (steps < P - 1 ? steps : P - 1), sizeof u);
  call_step(nominal ? empc_rollout_nominal_step : empc_env_plant_step, sn + SN_X, u, x_next,
            scalars);
  double stage = scalars[0], error = scalars[1];
  steps += 1;
  sn[SN_STEPS_SINCE] = steps;
  int within_plan = steps <= P;
  int terminated = 0;
  double reward = -stage * pb->dt - pb->rho_c * executed;
  int rolled_forward = !within_plan && pb->stale_model;
  int finite = isfinite(scalars[2]);
  if (finite && rolled_forward) {
    call_step(empc_env_model_step, sn + SN_X_BAR, u, bar_next, &model_check);
    finite = isfinite(model_check);
  }
  if (!finite) {
    /* The plant left the model's domain: diverged, the last finite state kept. */
    stage = pb->q_tracking * pb->divergence_threshold;
    reward = -stage * pb->dt - pb->rho_c * executed - pb->divergence_penalty;
    terminated = 1;
  } else {
    memcpy(sn + SN_X, x_next, sizeof x_next);
    if (within_plan)
      memcpy(sn + SN_X_BAR, sn + SN_PLAN_X + steps * NXS, NXS * sizeof(double));
    else if (rolled_forward)
      memcpy(sn + SN_X_BAR, bar_next, sizeof bar_next);
    else
      memcpy(sn + SN_X_BAR, sn + SN_PLAN_X + P * NXS, NXS * sizeof(double));
    sn[SN_ERROR] = error;
    if (error * error > pb->divergence_threshold) {
      reward -= pb->divergence_penalty;
      terminated = 1;
    }
  }
  memcpy(sn + SN_U_PREV, u, sizeof u);
  sn[SN_STEP_INDEX] += 1.0;
  int truncated = !terminated && sn[SN_STEP_INDEX] >= pb->steps_per_episode;
  sn[SN_DONE] = (terminated || truncated) ? 1.0 : 0.0;
  *executed_out = executed;
  return -reward;
}

static int decide(rollout_context *ctx, const double *sn, int rule, int nominal, double *costs);

/* Steps of the closed loop under `rule` (the first action `first` when >= 0); the costs summed
 * in step order. Each step is written to `record` when non-NULL; *taken: the steps taken. */
static double simulate(rollout_context *ctx, double *sn, int rule, int first, int steps,
                       int nominal, const branch_record *record, int *taken) {
  double total = 0.0;
  int executed, i;
  for (i = 0; i < steps && sn[SN_DONE] == 0.0; ++i) {
    int action = i == 0 && first >= 0 ? first : decide(ctx, sn, rule, nominal, NULL);
    double cost = env_step(ctx->pb, sn, action, nominal, &executed);
    total += cost;
    ctx->simulated += 1;
    if (record) {
      memcpy(record->states + (size_t)i * SN_SIZE, sn, SN_SIZE * sizeof(double));
      record->costs[i] = cost;
      record->actions[i] = action;
    }
  }
  *taken = i;
  return total;
}

/* The lookahead rule: both choices, each followed by the base rule; 1 when solving is cheaper
 * (ties skip). costs[0], costs[1]: the two cost-to-go values (skip, solve) when non-NULL. */
static int lookahead(rollout_context *ctx, const double *sn, int index, int nominal,
                     double *costs) {
  const empc_rollout_rule *rule = ctx->rules + index;
  const int episode = ctx->pb->steps_per_episode;
  double branch[SN_SIZE], value[2] = {0.0, 0.0};
  int taken[2] = {0, 0};
  int remaining = episode - (int)sn[SN_STEP_INDEX];
  int to_end = rule->horizon <= 0 || rule->horizon + 1 >= remaining;
  int steps = to_end ? remaining : rule->horizon + 1;
  int mode = nominal || rule->nominal;
  double *block = ctx->cache && to_end ? ctx->cache + (size_t)index * cache_block(episode) : NULL;
  int known = -1, which = 0;
  if (block && block[CACHE_VALID] != 0.0 && (int)block[CACHE_MODE] == mode) {
    which = (int)block[CACHE_WHICH];
    int offset = (int)block[CACHE_OFFSET], count = (int)block[CACHE_COUNT];
    branch_record cached = record_of(block, which, episode);
    if (offset + 1 < count &&
        memcmp(cached.states + (size_t)offset * SN_SIZE, sn, SN_SIZE * sizeof(double)) == 0) {
      known = (int)cached.actions[offset + 1];
      for (int i = offset + 1; i < count; ++i) value[known] += cached.costs[i];
    }
  }
  for (int action = 0; action < 2; ++action) {
    if (action == known) continue;
    /* Reusing: the other record is free; else both records are overwritten. */
    branch_record record = {NULL, NULL, NULL};
    if (block) record = record_of(block, known >= 0 ? 1 - which : action, episode);
    memcpy(branch, sn, sizeof branch);
    value[action] = simulate(ctx, branch, rule->base, action, steps, mode, block ? &record : NULL,
                             taken + action);
  }
  int chosen = value[1] < value[0];
  if (block) {
    if (chosen == known) {
      block[CACHE_OFFSET] += 1.0;
    } else {
      block[CACHE_WHICH] = known >= 0 ? 1 - which : chosen;
      block[CACHE_OFFSET] = 0.0;
      block[CACHE_COUNT] = taken[chosen];
      block[CACHE_MODE] = mode;
      block[CACHE_VALID] = 1.0;
    }
  }
  if (costs) {
    costs[0] = value[0];
    costs[1] = value[1];
  }
  return chosen;
}

static int decide(rollout_context *ctx, const double *sn, int index, int nominal, double *costs) {
  const empc_rollout_rule *rule = ctx->rules + index;
  double error = sn[SN_ERROR];
  switch (rule->kind) {
  case RULE_ALWAYS:
    return 1;
  case RULE_NEVER:
    return 0;
  case RULE_PERIOD:
    return (long)sn[SN_STEP_INDEX] % rule->period == 0;
  case RULE_TRACKING_ERROR:
    return error * error > rule->threshold;
  case RULE_TRACKING_ERROR_OR_STEPS:
    return error * error > rule->threshold || sn[SN_STEPS_SINCE] >= rule->max_steps;
  case RULE_STATE_DEVIATION: {
    /* ThresholdTrigger: x_hat and x_bar at float32 precision, the difference in double. */
    double sum = 0.0;
    for (int i = 0; i < NXS; ++i) {
      double d = (double)(float)sn[SN_X + i] - (double)(float)sn[SN_X_BAR + i];
      sum += d * d;
    }
    return sqrt(sum) > rule->threshold;
  }
  case RULE_LOOKAHEAD:
    return lookahead(ctx, sn, index, nominal, costs);
  default:
    return 0;
  }
}

/* --- entry points (ctypes) ---------------------------------------------------------------- */

int empc_rollout_layout(int *sizes) {
  sizes[0] = SN_SIZE;
  sizes[1] = (int)sizeof(empc_rollout_problem);
  sizes[2] = (int)sizeof(empc_rollout_rule);
  sizes[3] = SN_SQP;
  return 0;
}

/* Doubles of the branch cache of `rules` rules (zeroed by the caller; kept between calls). */
long empc_rollout_cache_size(const empc_rollout_problem *pb, int rules) {
  return (long)rules * (long)cache_block(pb->steps_per_episode);
}

/* Up to `steps` env steps from the snapshot `sn` (updated in place): the action of step i is
 * actions[i] when `actions` is non-NULL, else rule `rule` of `rules`. Per step: costs[i]
 * (-reward) and executed[i] (the executed trigger). Returns the steps taken (fewer when the
 * episode ends); *simulated counts every simulated step, lookahead branches included. `cache`:
 * the lookahead branch cache (empc_rollout_cache_size doubles) or NULL. */
int empc_rollout_run(const empc_rollout_problem *pb, double *sn, const empc_rollout_rule *rules,
                     int rule, const int *actions, int steps, int nominal, double *costs,
                     int *executed, long *simulated, double *cache) {
  rollout_context ctx;
  ctx.pb = pb;
  ctx.rules = rules;
  ctx.cache = cache;
  ctx.simulated = 0;
  int taken = 0;
  for (; taken < steps && sn[SN_DONE] == 0.0; ++taken) {
    int action = actions ? actions[taken] : decide(&ctx, sn, rule, nominal, NULL);
    costs[taken] = env_step(pb, sn, action, nominal, executed + taken);
    ctx.simulated += 1;
  }
  *simulated = ctx.simulated;
  return taken;
}

/* The decision of rule `rule` at the snapshot (unchanged); for a lookahead rule also the two
 * cost-to-go values (skip, solve) in costs[0..1]. */
int empc_rollout_decide(const empc_rollout_problem *pb, const double *sn,
                        const empc_rollout_rule *rules, int rule, int nominal, double *costs,
                        long *simulated, double *cache) {
  rollout_context ctx;
  ctx.pb = pb;
  ctx.rules = rules;
  ctx.cache = cache;
  ctx.simulated = 0;
  int action = decide(&ctx, sn, rule, nominal, costs);
  *simulated = ctx.simulated;
  return action;
}
