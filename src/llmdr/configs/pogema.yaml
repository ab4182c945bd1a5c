# The POGEMA benchmark's MAPF instances (Skrynnik et al., ICLR 2025) under POGEMA's rules.
# First write the sets (needs the pogema extra: pip install 'llmdr[pogema]'):
#   llmdr pogema export --out pogema-sets --sets warehouse,random,mazes
# then: LLMDR_POGEMA_SETS=pogema-sets llmdr bench pogema
# Sets: warehouse (wfi_warehouse 33x46, 32..192 agents, seeds 0..127), random and mazes
# (pogema-toolbox's validation maps 000..127, 8..64 agents); 128 steps each, as the benchmark's
# experiments/*-mapf.yaml. Published CSR, quoted: llmdr.integrations.pogema.PUBLISHED_CSR.
name: pogema
title: POGEMA benchmark MAPF sets under POGEMA semantics (on_target finish, priority collisions)
sets:
  - ${LLMDR_POGEMA_SETS:-pogema-sets}/pogema_warehouse_*agents.json
  - ${LLMDR_POGEMA_SETS:-pogema-sets}/pogema_random_*agents.json
  - ${LLMDR_POGEMA_SETS:-pogema-sets}/pogema_mazes_*agents.json
semantics: pogema
layout: map
methods:
  - learned
  - learned+llmdr(rules)
  - pogema:astar
  - pogema:astar+llmdr(rules)
