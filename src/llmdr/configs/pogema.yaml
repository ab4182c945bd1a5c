# The POGEMA benchmark's MAPF instances (Skrynnik et al., ICLR 2025) under the benchmark's own MAPF
# protocol: on_target "nothing" (an agent stays on its target) and collision_system "soft", 128 steps,
# as its experiments/*-mapf.yaml. That protocol is llmdr's dhc rules step for step (tests/test_pogema.py
# runs a real POGEMA environment and llmdr's on the same random joint actions), so the published CSR
# quoted beside ours (llmdr.integrations.pogema.PUBLISHED_CSR) is like for like.
# POGEMA's default task (on_target "finish", priority collisions): the pogema-finish config.
# First write the sets (needs the pogema extra: pip install 'llmdr[pogema]'):
#   llmdr pogema export --out pogema-sets --sets warehouse,random,mazes
# then: LLMDR_POGEMA_SETS=pogema-sets llmdr bench pogema
# Sets: warehouse (wfi_warehouse 33x46, 32..192 agents, seeds 0..127), random and mazes
# (pogema-toolbox's validation maps 000..127, 8..64 agents); 128 steps each.
name: pogema
title: POGEMA benchmark MAPF sets under the benchmark's protocol (on_target nothing, soft collisions = llmdr's dhc rules)
sets:
  - ${LLMDR_POGEMA_SETS:-pogema-sets}/pogema_warehouse_*agents.json
  - ${LLMDR_POGEMA_SETS:-pogema-sets}/pogema_random_*agents.json
  - ${LLMDR_POGEMA_SETS:-pogema-sets}/pogema_mazes_*agents.json
semantics: dhc
layout: map
methods:
  - learned
  - learned+llmdr(rules)
  - pogema:astar
  - pogema:astar+llmdr(rules)
  - lacam
