# Our extensions of the paper's LLMDR loop, measured one at a time on the paper's instances:
# the paper's loop (paper: true), the paper's loop plus one extension, and every extension (the default).
# "base" is the config's policy (default: learned, the shipped model); the detector is the rule engine.
name: extensions
title: The paper's LLMDR loop, plus one extension at a time, and all of them (warehouse, 64 agents)
sets:
  - paper100/warehouse_64agents
layout: params
methods:
  - spec: base+llmdr(rules)
    paper: true
  - spec: base+llmdr(rules)
    paper: true
    early_replan: true
  - spec: base+llmdr(rules)
    paper: true
    resolve_steps: 4
  - spec: base+llmdr(rules)
    paper: true
    block_cost: 10
  - spec: base+llmdr(rules)
    paper: true
    escalate: true
  - spec: base+llmdr(rules)
    paper: true
    escalate: true
    complete: true
  - spec: base+llmdr(rules)
    paper: true
    pace: true
  - spec: base+llmdr(rules)
    label: base+llmdr(rules; all extensions)
