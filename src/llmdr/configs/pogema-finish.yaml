# The POGEMA benchmark's MAPF instances under POGEMA's default MAPF task: on_target "finish" (an agent
# leaves the map on reaching its target) and collision_system "priority" (agents move in index order:
# one may only follow a lower-indexed agent). Stricter than the benchmark's own protocol (the pogema
# config), so the published numbers are not like for like here and are not quoted.
# Sets: write them first with llmdr pogema export --out pogema-sets (see the pogema config).
name: pogema-finish
title: POGEMA benchmark MAPF sets under POGEMA's default task (on_target finish, priority collisions)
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
  - lacam
