# Scale: the warehouse at 128, 256 and 512 agents and 256x256 random maps (obstacle density 0.2,
# a fresh map per instance) at 256, 512 and 1,024 agents, 10 generated instances per size (seeded:
# every run and every worker draws the same ones; no data directory needed). "base" is the config's
# policy (default: learned, the shipped model). Timings per size: python benchmarks/scale.py.
# On a Ray cluster: llmdr bench scale --ray auto (see the README).
name: scale
title: Scale - the warehouse at 128-512 agents and 256x256 random maps at 256-1,024 agents
sets:
  - generate: warehouse-10-20-10-2-1
    agents: [128, 256, 512]
    instances: 10
    seed: 0
    max_steps: 512
  - generate: random-256-256-0.2
    agents: [256, 512, 1024]
    instances: 10
    seed: 0
    max_steps: 1024
layout: map
methods:
  - base
  - base+llmdr(rules)
  - pibt
  - lacam:time=30
