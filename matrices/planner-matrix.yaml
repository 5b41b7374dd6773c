# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json
# The paper's complete planner matrix (appendix table `planner_matrix_full`): 16 planner
# settings x 4 tasks x 3 goal-INTACT checkpoints (training seeds 0, 42, 3072, paper preset)
# x 3 evaluation seeds x 100 episodes, official protocol = 576 evaluation jobs.
# "Plan" rules start from the Direct plan; trust variants use weight 1; the guarded rules
# keep the Direct plan and the best observed sequence across refits. Meant for GPUs.
name: planner-matrix
store: runs/planner-matrix
tables:
  - "tab:planner_matrix_full (the 576-job planner matrix)"
executor:
  ray: {address: null}
tasks: [pusht, cube, reacher, tworoom]
data: {seed: 0}
train:
  preset: paper
  axes:
    seed: [0, 42, 3072]
    objective: [goal_intact]
  resources: {cpus: 4, gpus: 1}
eval:
  epochs: last
  protocol: [official]
  eval_seed: [0, 1, 42]
  episodes: 100
  planners:
    direct: {}                                                    # 0 candidates, 0 cost calls
    particles_k128_i1: {planner: actor_particles, samples: 128, iterations: 1}
    particles_k128_i3: {planner: actor_particles, samples: 128, iterations: 3}
    plan_cem_s005: {planner: plan_cem, sigma0: 0.05}              # K128-I3, 16 elites
    plan_cem_s010: {planner: plan_cem, sigma0: 0.10}
    plan_cem_s025: {planner: plan_cem, sigma0: 0.25}
    plan_cem_s050: {planner: plan_cem, sigma0: 0.50}
    plan_cem_s100: {planner: plan_cem, sigma0: 1.00}
    plan_l2_s050: {planner: plan_cem, sigma0: 0.50, trust: l2, trust_weight: 1.0}
    plan_nll_s050: {planner: plan_cem, sigma0: 0.50, trust: actor_nll, trust_weight: 1.0}
    guarded_a: {planner: guarded, variant: A}                     # 384 sampled per solve
    guarded_b: {planner: guarded, variant: B}                     # K256-I3
    guarded_c: {planner: guarded, variant: C}                     # K128-I5, smoothed refits
    guarded_d: {planner: guarded, variant: D}                     # actor std + L2 trust
    pure_cem_k128_i3: {planner: pure_cem, samples: 128, iterations: 3, elites: 16}
    pure_cem_k300_i30: {planner: pure_cem, samples: 300, iterations: 30, elites: 30}  # 9,000
  resources: {cpus: 1, gpus: 0.25}
