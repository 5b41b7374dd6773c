# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json
# The planner matrix at laptop scale: the same 16 planner settings as planner-matrix.yaml on
# TwoRoom, two goal-INTACT laptop checkpoints (training seeds 0, 42; 3 of the preset's 8
# epochs, as in laptop.yaml) x 3 evaluation seeds x 30 episodes = 96 evaluation jobs.
# Sized for about 20 minutes on 2 cores: measured on a weakly trained checkpoint (episodes
# mostly run their 50 steps), all 16 settings cost ~8 s of one core per episode (pure CEM
# 300x30 ~1.8 s, Guarded B ~0.7 s, Direct ~0.02 s); a trained model ends episodes sooner.
name: planner-matrix-laptop
store: runs/planner-matrix-laptop
executor:
  ray: {address: null}
tasks: [tworoom]
data: {seed: 0}
train:
  preset: laptop
  overrides: {epochs: 3}
  axes:
    seed: [0, 42]
    objective: [goal_intact]
  resources: {cpus: 1}
eval:
  epochs: last
  protocol: [official]
  eval_seed: [0, 1, 42]
  episodes: 30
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
  resources: {cpus: 1}
