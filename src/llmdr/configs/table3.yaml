# Paper Table 3: detection window length (DWL) and execution plan length (EPL), warehouse, 64 agents.
# The paper ran DCC+LLMDR with gpt-4o; set "policy:" and the detector (llm: model=gpt-4o, prompt=paper) to match.
# The last entry runs the paper's loop exactly (paper: true) at DWL 4, EPL 16; the others run every extension.
name: table3
title: Detection window length (DWL) and execution plan length (EPL) of LLMDR (paper Table 3)
sets:
  - paper100/warehouse_64agents
layout: params
methods:
  - spec: base+llmdr(rules)
    detection_window: [2, 4, 8]
    plan_length: [16]
  - spec: base+llmdr(rules)
    detection_window: [4]
    plan_length: [8, 16, 32]
  - spec: base+llmdr(rules)
    paper: true
    detection_window: [4]
    plan_length: [16]
