"""The LLM deadlock detector: prompts, parser, clients (OpenAI-compatible and local GGUF),
cache, traces, gate, scope (one prompt per deadlock neighbourhood) and accounting. Importing this package does not import the openai SDK.

Build one from settings::

    from llmdr.llm import LLMSettings, build_detector
    detector = build_detector(LLMSettings(model="gpt-4o", prompt="digest", gate="rules"))
    episode = llmdr.run_episode(instance, RunConfig(detector=detector.spec), detector=detector)
"""

from llmdr.llm.breaker import CircuitBreaker
from llmdr.llm.cache import CachedClient, ReplyCache
from llmdr.llm.detector import LLMDetector
from llmdr.llm.errors import CircuitOpenError, LLMConfigError, LLMError, LLMUnavailableError, ReplyParseError
from llmdr.llm.gate import Gate, OpenGate, RuleGate
from llmdr.llm.local import GgufClient
from llmdr.llm.openai_client import OpenAIClient
from llmdr.llm.parser import parse_groups
from llmdr.llm.pricing import PriceTable, load_prices
from llmdr.llm.prompts import DIGEST, PAPER, PROMPTS, PromptTemplate, get_prompt, render
from llmdr.llm.retry import RetryPolicy
from llmdr.llm.scope import FleetScope, NeighbourhoodScope, Scope, neighbourhoods
from llmdr.llm.settings import (
    LLMSettings,
    build_client,
    build_detector,
    detector_from_options,
    detector_from_spec,
    is_llm_spec,
    key_secrets,
    usage_line,
)
from llmdr.llm.trace import TraceWriter, read_trace
from llmdr.llm.types import Completion, LLMClient, Message, SamplingParams

__all__ = [
    "DIGEST", "PAPER", "PROMPTS", "CachedClient", "CircuitBreaker", "CircuitOpenError", "Completion", "Gate", "GgufClient", "LLMClient", "LLMConfigError",
    "FleetScope", "LLMDetector", "LLMError", "LLMSettings", "LLMUnavailableError", "Message", "NeighbourhoodScope",
    "OpenAIClient", "OpenGate", "PriceTable", "PromptTemplate", "ReplyCache", "ReplyParseError", "RetryPolicy",
    "RuleGate", "SamplingParams", "Scope", "TraceWriter", "build_client", "build_detector", "detector_from_options",
    "detector_from_spec", "get_prompt", "is_llm_spec", "key_secrets", "load_prices", "neighbourhoods", "parse_groups",
    "read_trace", "render", "usage_line",
]
