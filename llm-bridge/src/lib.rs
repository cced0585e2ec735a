//! Budget-bounded streaming reasoning sessions to OpenAI-compatible inference servers (vLLM, llama.cpp, SGLang, generic), their dialects, and the synthetic reasoning server.
