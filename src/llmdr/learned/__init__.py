"""Learned base policies: llmdr's own ONNX policy, DHC/DCC architectures, bring-your-own models.

Importing this package is cheap: onnxruntime is imported when an ONNX model is loaded,
torch only by the modules that need it (``local_net``, ``export``, ``training``,
``dhc``, ``dcc``, ``torch_policy``), which the core never imports.
"""
