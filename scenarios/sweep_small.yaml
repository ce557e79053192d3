# A small sweep for smoke tests and quick comparisons: 2 methods × 2 occlusion levels × 2 trials.
name: sweep_small
description: sampler-geom-completed vs uncle-grasp at α = 0 and 0.4, two trials each
scenario: greenhouse
methods: [sampler-geom-completed, uncle-grasp]
alphas: [0.0, 0.4]
trials: 2
fruit_per_trial: 5
base_seed: 7
profile: fruit_aware
timeout_s: 600
retries: 1
