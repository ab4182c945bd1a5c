# Paper Table 1: base models alone and with LLMDR on the warehouse map, 300 instances per size.
# Add your own base models as more pairs, e.g. dhc:PATH/TO/dhc.pth and dhc:PATH/TO/dhc.pth+llmdr(rules)
# (or onnx:MODEL.onnx, dcc:CKPT, python:MODULE:FACTORY); swap rules for llm: model=..., prompt=paper.
name: table1
title: Base models alone and with LLMDR on the warehouse map (paper Table 1)
sets:
  - paper300/warehouse_*
layout: map
methods:
  - learned
  - learned+llmdr(rules)
  - greedy
  - greedy+llmdr(rules)
  - pibt
  - lacam
