#!/usr/bin/env python3
"""The same GGUF and prompt token ids through llama.cpp's own server code (the PyPI wheel
`xllamacpp`, llama.cpp prebuilt with its CPU kernels chosen at run time: the build a new user gets),
for the ratio in docs/benchmarks.md. Prompt and generation rates are the server's own timings;
3 passes, prompt cache off, greedy, the generation length of ours.

  instructnav debug llm-bench --backend config/backends/gemma3-270m.toml --json --prompt-out /tmp/p.json
  /var/tmp/instructnav-xllamacpp/bin/python scripts/xllamacpp-bench.py \
      models/weights/gemma3-270m/gemma-3-270m-q4_k_m.gguf /tmp/p.json 2
(scripts/llama-server makes that virtual environment on first use.)
"""
import json
import os
import sys

import xllamacpp

model, prompt_file = sys.argv[1], sys.argv[2]
threads = int(sys.argv[3]) if len(sys.argv) > 3 else 2
p = json.load(open(prompt_file))
params = xllamacpp.CommonParams()
params.model.path = model
params.n_ctx = 2048
params.cpuparams.n_threads = threads
params.cpuparams_batch.n_threads = threads
params.hostnames = ["127.0.0.1"]
params.port = 0
server = xllamacpp.Server(params)
for k in range(3):
    r = server.handle_completions({"prompt": p["ids"], "n_predict": p["gen_tokens"], "temperature": 0,
                                   "cache_prompt": False, "ignore_eos": True})
    t = r["timings"]
    print(json.dumps({"pass": k, "prompt_n": t["prompt_n"], "prompt_tok_s": round(t["prompt_per_second"], 1),
                      "gen_n": t["predicted_n"], "gen_tok_s": round(t["predicted_per_second"], 1)}), flush=True)
os._exit(0)  # the server's threads do not stop on their own
