# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json
# The latent-linearity stress test (appendix `linearity_control`, table
# `linearity_control`): a separate four-frame PushT isolation with lr 1e-4, batch 256,
# inverse weight 0.1 and SIGReg 0.09, seeds 3072-3074; only the linearity term changes.
# The control is physical-inverse LeWM without the term. Direct and pure CEM 30x10.
name: paper-linearity
store: runs/paper-linearity
tables:
  - "tab:linearity_control (latent-linearity stress test)"
tasks: [pusht]
data: {seed: 0, resources: {cpus: 8}}
train:
  preset: paper
  overrides: {lr: 0.0001, frames: 4}
  variants:
    inverse_control: {base: inverse, sigreg_weight: 0.09}
    flexible_001: {base: inverse, sigreg_weight: 0.09, linearity_weight: 0.01}
    strict_001: {base: inverse, sigreg_weight: 0.09, linearity_weight: 0.01,
                 linearity_kind: strict}
    strict_003: {base: inverse, sigreg_weight: 0.09, linearity_weight: 0.03,
                 linearity_kind: strict}
    flexible_030: {base: inverse, sigreg_weight: 0.09, linearity_weight: 0.3}
  axes:
    seed: [3072, 3073, 3074]
    objective: [inverse_control, flexible_001, strict_001, strict_003, flexible_030]
  resources: {cpus: 8, gpus: 1}
eval:
  protocol: [official]
  eval_seed: [0, 1, 42]
  episodes: 100
  planners:
    direct: {}
    pure_cem: {samples: 30, iterations: 10, elites: 3}
  except:
    - {objective: flexible_030, planner: pure_cem}   # not run in the paper's table
  resources: {cpus: 2, gpus: 0.25}
