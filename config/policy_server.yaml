# ros2 run sculpt_policy policy_server --ros-args --params-file config/policy_server.yaml
# Every parameter, with its description and range: sculpt_policy/service.py (ServerParameters).
# policies: "name=spec" (sculpt_policy/registry.py). A diffusion checkpoint takes its sampler
# per policy without editing its config.json: "name=DIR?sampler=ddpm" (all train steps, the
# paper's DDPM-100), "name=DIR?sampler=ddim&steps=K" (1 <= K <= train steps), "&consensus=K"
# (K chunks in one batch, the densest executed); without options, config.json's (compact: one
# consistency pass x 16, refined by two teacher passes, its stops checked by DDIM-8 x 8; the
# paper's DDPM-100 x 8: "DIR?sampler=ddpm&consensus=8&resample=each"). Unknown options, a
# sampler other than ddpm/ddim/consistency, steps with ddpm other than the train steps, or
# options on a baseline stop the node with the reason.
# An ACT checkpoint: "?latent=prior" (style latent from its prior; "&consensus=K" picks among K)
# and any checkpoint "?ensemble=M" (ACT's temporal ensembling: one grasp a call). "heuristic"
# picks its radial or linear mode by the goal.
# E.g. ["compact=models/compact", "compact_fast=models/compact?sampler=ddim&steps=10"].
policy_server:
  ros__parameters:
    policies: ["compact=models/compact", "heuristic=heuristic", "heuristic_linear=heuristic:linear"]
    default_policy: compact
    min_points: 64
    max_points: 200000
    cell_config: cell.yaml       # workspace limits (answers never leave them) and base frame
    base_frame: ""               # "" = the cell's base frame; "*" accepts any (state and goal must agree)
    max_coordinate: 10.0         # m: a cloud point farther from the base origin is refused
    device: cpu                  # cpu | cuda
    torch_threads: 1             # share the CPU with the other nodes
    warmup: true
    diagnostics_period: 1.0      # s between /diagnostics messages (policies, latency, requests)
    latency_window: 100          # latency p50 over this many answered requests
    latency_warn: 1.0            # s: p50 above -> WARN
    latency_error: 10.0          # s: p50 above -> ERROR
    rejection_window: 60.0       # s: WARN while a request was rejected (ERROR: a prediction failed) within it
