#!/usr/bin/env python3
"""The same GGUF and prompt through llama.cpp (llama-cpp-python built from PyPI's source), for the
ratio in docs/benchmarks.md. Also compares llama.cpp's token ids with ours.

  instructnav debug llm-bench --backend config/backends/gemma3-270m.toml --prompt-out /tmp/p.json
  python scripts/llama-cpp-bench.py models/weights/gemma3-270m/gemma-3-270m-q4_k_m.gguf /tmp/p.json
"""
import json
import sys
import time

from llama_cpp import Llama

model, prompt_file = sys.argv[1], sys.argv[2]
threads = int(sys.argv[3]) if len(sys.argv) > 3 else 2
p = json.load(open(prompt_file))
llm = Llama(model_path=model, n_threads=threads, n_threads_batch=threads, n_ctx=2048,
            n_batch=512, verbose=False)
ids = llm.tokenize(p["prompt"].encode(), add_bos=True, special=True)
same = ids == p["ids"]
first_diff = next((i for i, (a, b) in enumerate(zip(ids, p["ids"])) if a != b), None)
rates = []
for _ in range(3):
    llm.reset()
    t0 = time.perf_counter()
    llm.eval(ids)
    tp = time.perf_counter() - t0
    t0 = time.perf_counter()
    n = p["gen_tokens"]
    for _ in range(n):
        tok = llm.sample(temp=0.0)
        llm.eval([tok])
    tg = time.perf_counter() - t0
    rates.append((len(ids) / tp, n / tg))
rates.sort()
print(json.dumps({
    "engine": "llama.cpp (llama-cpp-python)",
    "threads": threads,
    "prompt_tokens": len(ids),
    "prompt_tok_s": sorted(r[0] for r in rates)[1],
    "gen_tok_s": sorted(r[1] for r in rates)[1],
    "same_token_ids_as_ours": same,
    "first_differing_token": first_diff,
}))
