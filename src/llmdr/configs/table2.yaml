# Paper Table 2: the base policy and LLMDR with two language models on the four maps, 100 instances each.
# Each LLM column uses the hosted model when $OPENAI_API_KEY is set; otherwise a local OpenAI-compatible
# server ($LLMDR_LOCAL_BASE_URL, model $LLMDR_LOCAL_MODEL) if one answers; otherwise the rule engine.
# The report says which one ran. "base" is the config's policy (default: learned, the shipped model);
# set e.g. "policy: dcc:PATH/TO/dcc.pth" to reproduce the paper's DCC rows. The column
# base+llmdr(rules; paper) runs the paper's loop exactly (paper: true; see configs/extensions.yaml).
name: table2
title: The base policy and its LLMDR variants with two language models (paper Table 2)
sets:
  - paper100/random32_*
  - paper100/random64_*
  - paper100/den312d_*
  - paper100/warehouse_*
layout: map
methods:
  - base
  - spec: base+llmdr(rules)
    paper: true
  - spec: "base+llmdr(llm: model=gpt-3.5-turbo, prompt=paper, scope=fleet)"
    label: base+llmdr(gpt-3.5-turbo)
    fallback:
      - "llm: model=${LLMDR_LOCAL_MODEL:-local}, base_url=${LLMDR_LOCAL_BASE_URL:-http://localhost:8000/v1}, prompt=paper, scope=fleet"
      - rules
  - spec: "base+llmdr(llm: model=gpt-4o, prompt=paper, scope=fleet)"
    label: base+llmdr(gpt-4o)
    fallback:
      - "llm: model=${LLMDR_LOCAL_MODEL:-local}, base_url=${LLMDR_LOCAL_BASE_URL:-http://localhost:8000/v1}, prompt=paper, scope=fleet"
      - rules
  - lacam
