"""Benchmarks (not part of the test suite). Prints a table and writes results/bench.json.

    python bench.py                 # every section
    python bench.py --sections encoder

Sections so far: `encoder` (latency of MessageEncoder per message, cached and uncached, and batch
throughput, on the shipped checkpoints). Each figure is measured in this run, on this machine.
"""

from __future__ import annotations

import json
import os
import platform
import time
from dataclasses import dataclass

import torch
import tyro

from envs.messages import INTENTS, load_corpus, write_json_atomic


@dataclass
class Args:
    sections: tuple[str, ...] = ("encoder",)
    """which benchmarks to run"""
    repeats: int = 200
    """timed calls per latency figure"""
    batch: int = 256
    """messages per call for the batch-throughput figure"""
    out: str = "results/bench.json"
    """where the results go (merged with what is there)"""


def bench_encoder(args: Args) -> dict:
    from envs.encoder import MessageEncoder

    results = {}
    for domain in INTENTS:
        encoder = MessageEncoder(domain)
        texts = [t for s in load_corpus(domain)["intents"].values() for t in s["test"]]
        encoder.encode_one(texts[0])  # warm-up: first call pays lazy initialisation
        start = time.perf_counter()
        for k in range(args.repeats):  # a new message every call: SBERT + VAE
            encoder.encode_one(f"{texts[k % len(texts)]} ({k})")
        uncached = (time.perf_counter() - start) / args.repeats
        start = time.perf_counter()
        for k in range(args.repeats * 10):  # messages already seen: a dictionary lookup
            encoder.encode_one(texts[0])
        cached = (time.perf_counter() - start) / (args.repeats * 10)
        batch = [f"{texts[k % len(texts)]} [{k}]" for k in range(args.batch)]
        start = time.perf_counter()
        encoder.encode(batch)
        throughput = args.batch / (time.perf_counter() - start)
        results[domain] = {
            "checkpoint": os.path.relpath(encoder.path),
            "uncached_ms_per_message": round(uncached * 1e3, 3),
            "cached_us_per_message": round(cached * 1e6, 2),
            "batch_messages_per_s": round(throughput, 1),
            "batch_size": args.batch,
        }
    return results


if __name__ == "__main__":
    args = tyro.cli(Args)
    sections = {"encoder": bench_encoder}
    unknown = set(args.sections) - set(sections)
    if unknown:
        raise SystemExit(f"unknown sections {sorted(unknown)}; known: {sorted(sections)}")
    report = json.load(open(args.out)) if os.path.exists(args.out) else {}
    report["machine"] = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                         "torch_threads": torch.get_num_threads(), "python": platform.python_version()}
    for name in args.sections:
        print(f"== {name}", flush=True)
        report[name] = sections[name](args)
        for key, row in report[name].items():
            print(f"  {key:8s} " + "  ".join(f"{k}={v}" for k, v in row.items()))
    write_json_atomic(args.out, report)
    print(f"wrote {args.out}")
