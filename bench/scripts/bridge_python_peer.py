"""Peer for bridge_overhead: the Python `openai` client streaming the same synthetic
server. Args: BASE_URL TOKENS REPS PROMPT. Prints JSON with the median wall time."""
import json
import sys
import time

import openai

base, tokens, reps, prompt = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
client = openai.OpenAI(base_url=base + "/v1", api_key="none")
times = []
for i in range(reps + 1):
    t = time.perf_counter()
    n = 0
    stream = client.completions.create(model="pace-synthetic", prompt=prompt, max_tokens=tokens, stream=True,
                                       stream_options={"include_usage": True, "continuous_usage_stats": True})
    for chunk in stream:
        if chunk.choices and chunk.choices[0].text:
            n += 1
    dt = time.perf_counter() - t
    assert n == tokens, (n, tokens)
    if i > 0:
        times.append(dt)
times.sort()
print(json.dumps({"median_s": times[len(times) // 2], "reps": reps, "openai_version": openai.__version__}))
