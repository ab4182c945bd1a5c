# Paper Table 1: base models alone and with LLMDR on the warehouse map, 300 instances per size.
# The columns keep the paper's order (PRIMAL, DHC, DHC+LLMDR, DCC, DCC+LLMDR, SACHA, EPH*, EPH*+LLMDR),
# then ours (learned), greedy, pibt and lacam. The plain names primal, dhc, dcc, sacha and eph load
# llmdr's own weights (src/llmdr/data/<arch>.onnx): each paper's architecture, weights trained by llmdr's
# imitation learning, not the authors' weights; eph is EPH* (no inference tricks, no ensemble), as in the
# paper's Table 1. The paper has no PRIMAL+LLMDR and no SACHA+LLMDR column; we run them anyway.
# `llmdr report` prints the paper's own Table 1 numbers beside ours, marked as quoted.
# The authors' checkpoints run as dhc:PATH/TO/dhc.pth and dhc:PATH/TO/dhc.pth+llmdr(rules) (also
# dcc:CKPT, sacha:CKPT, eph:CKPT, primal:CKPT converted, onnx:MODEL.onnx, python:MODULE:FACTORY).
# The paper's LLMDR columns ran a language model: for that, add e.g.
#   - spec: "dcc+llmdr(llm: model=gpt-4o, prompt=paper, scope=fleet)"
#     label: dcc+llmdr(gpt-4o)
#     fallback: [rules]
# (with no endpoint it falls back to the rule engine and shares the dcc+llmdr(rules) runs).
name: table1
title: Base models alone and with LLMDR on the warehouse map (paper Table 1)
sets:
  - paper300/warehouse_*
layout: map
methods:
  - primal
  - primal+llmdr(rules)
  - dhc
  - dhc+llmdr(rules)
  - dcc
  - dcc+llmdr(rules)
  - sacha
  - sacha+llmdr(rules)
  - eph
  - eph+llmdr(rules)
  - learned
  - learned+llmdr(rules)
  - greedy
  - greedy+llmdr(rules)
  - pibt
  - lacam
