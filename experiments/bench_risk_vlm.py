"""Benchmark of a real model as the risk estimator: its levels against the label table.

    python -m experiments.bench_risk_vlm [--base-url URL --model NAME] [--threads N] [--stride K] [--limit K] [--json PATH]

One object per label-table category, labelled with the category name, each alone on the table
(scene context: size and mass from the scenario categories where they exist, else a neutral
8 x 8 x 10 cm, 300 g box; nothing next to it). Without ``--base-url`` it starts the local model
(llama-cpp-python's server with Gemma 3 270M, the ``local-vlm`` extra) on loopback.

Prints, for the VLM alone and through the fallback chain ``vlm,table`` (what
``--estimator vlm,table`` runs): exact and within-one-level agreement with the table, mean signed
level difference (model - table), time per object, requests, and the confusion matrix.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from dataclasses import replace

from casco_robot.scenarios import CATEGORIES, make_object
from casco_robot.scene import Goal, MovableObject, Pose, Scene, Shape
from risk.errors import VLMError
from risk.estimators import FallbackChain, LabelTableEstimator
from risk.labels import LabelTable
from risk.local import LocalModelServer
from risk.vlm import VLMConfig, VLMEstimator

SPACING_M = 0.5  # objects this far apart have no neighbours in the scene context


def category_objects(table: LabelTable) -> list[MovableObject]:
    known = {c.label: c for c in CATEGORIES}
    out = []
    for i, c in enumerate(table.categories):
        name = f"{c.name.replace(' ', '_')}_{i}"
        x, y = SPACING_M * (i % 8), SPACING_M * (i // 8)
        if c.name in known:
            o = make_object(name, known[c.name], x, y)
            o = replace(o, risk_level=None)
        else:
            o = MovableObject(name, c.name, [Shape.box((0.04, 0.04, 0.05))], Pose.of((x, y, 0.05)), 0.3)
        out.append(o)
    return out


def agreement(pairs: list[tuple[int, int]]) -> dict:
    """pairs: (table level, model level)."""
    n = len(pairs)
    conf = [[0] * 5 for _ in range(5)]
    for t, m in pairs:
        conf[t][m] += 1
    return {
        "n": n,
        "exact": sum(t == m for t, m in pairs) / n if n else float("nan"),
        "within_one": sum(abs(t - m) <= 1 for t, m in pairs) / n if n else float("nan"),
        "mean_signed_diff": statistics.fmean(m - t for t, m in pairs) if n else float("nan"),
        "confusion": conf,
    }


def run_vlm(objects: list[MovableObject], table: LabelTable, config: VLMConfig) -> dict:
    est = VLMEstimator(config)
    pairs, times, failures, rows = [], [], [], []
    for o in objects:
        scene = Scene("bench-risk-vlm", [], [o], (0.0,) * 7, Goal.joints([0.0] * 7))
        t0 = time.perf_counter()
        try:
            a = est.assess_object(o, scene)
        except VLMError as e:
            failures.append(str(e))
            continue
        finally:
            times.append(time.perf_counter() - t0)
        tl = int(table.category(o.label).level)
        pairs.append((tl, int(a.level)))
        rows.append({"label": o.label, "table": tl, "model": int(a.level), "rationale": a.rationale})
    return {
        **agreement(pairs),
        "times": times,
        "requests": est.requests,
        "failures": failures,
        "rows": rows,
        "response_format": est.client.response_format,
    }


def run_chain(objects: list[MovableObject], table: LabelTable, config: VLMConfig) -> dict:
    scene = Scene("bench-risk-vlm-chain", [], objects, (0.0,) * 7, Goal.joints([0.0] * 7))
    vlm = VLMEstimator(config)
    chain = FallbackChain([vlm, LabelTableEstimator(table)])
    t0 = time.perf_counter()
    try:
        rep = chain.assess(scene)
    except VLMError as e:
        return {"n": 0, "error": str(e), "wall_s": time.perf_counter() - t0, "requests": vlm.requests}
    wall = time.perf_counter() - t0
    pairs = [(int(table.category(o.label).level), int(a.level)) for o, a in zip(objects, rep.assessments)]
    sources = {s: sum(a.source == s for a in rep.assessments) for s in ("vlm", "table", "default")}
    return {
        **agreement(pairs),
        "wall_s": wall,
        "per_object_s": wall / len(objects),
        "requests": vlm.requests,
        "sources": sources,
    }


def print_result(title: str, r: dict) -> None:
    print(f"\n{title}")
    if r.get("error"):
        print(f"  failed: {r['error']}")
        return
    print(
        f"  objects {r['n']}, exact agreement {r['exact']:.1%}, within one level {r['within_one']:.1%}, mean (model - table) {r['mean_signed_diff']:+.2f}"
    )
    if "times" in r:
        t = r["times"]
        print(
            f"  time per object: mean {statistics.fmean(t):.2f} s, median {statistics.median(t):.2f} s, max {max(t):.2f} s; "
            f"{r['requests']} requests, {len(r['failures'])} failures, response format {r['response_format']}"
        )
        for f in r["failures"]:
            print(f"    {f}")
    else:
        print(
            f"  wall {r['wall_s']:.1f} s, {r['per_object_s']:.2f} s/object, {r['requests']} requests, sources {r['sources']}"
        )
    print("  confusion (rows: table level 0-4, columns: model level 0-4):")
    for lv, row in enumerate(r["confusion"]):
        print(f"    {lv}: " + " ".join(f"{v:3d}" for v in row))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.bench_risk_vlm", description=__doc__.split("\n")[0])
    p.add_argument("--base-url", help="an already running text-only server (default: start the local model)")
    p.add_argument("--model", help="model name on --base-url")
    p.add_argument("--threads", type=int, default=None, help="llama.cpp threads for the local model")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds per request")
    p.add_argument("--limit", type=int, default=None, help="only the first K categories (a smoke run)")
    p.add_argument(
        "--stride",
        type=int,
        default=1,
        help="every K-th category (the table is sorted by level, so this keeps every level)",
    )
    p.add_argument("--json", help="also write the figures to this JSON file")
    args = p.parse_args(argv)
    table = LabelTable.load()
    objects = category_objects(table)[:: args.stride][: args.limit]
    load0 = os.getloadavg()[0]

    def bench(config: VLMConfig) -> dict:
        return {"vlm": run_vlm(objects, table, config), "vlm,table": run_chain(objects, table, config)}

    if args.base_url:
        if not args.model:
            p.error("--base-url needs --model")
        config = VLMConfig(base_url=args.base_url, model=args.model, images=False, timeout_s=args.timeout)
        out, startup = bench(config), None
    else:
        with LocalModelServer(n_threads=args.threads) as server:
            out, startup = bench(server.config(timeout_s=args.timeout)), server.startup_s
            config = server.config()
    print(
        f"model {config.model} at {config.base_url} (text only), {len(objects)} label-table categories, "
        f"load average {load0:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
        + (f", server up in {startup:.1f} s" if startup else "")
    )
    print_result("VLM alone (--estimator vlm)", out["vlm"])
    print_result("fallback chain (--estimator vlm,table)", out["vlm,table"])
    disagree = [r for r in out["vlm"]["rows"] if r["table"] != r["model"]]
    print("\nlargest disagreements (table -> model):")
    for r in sorted(disagree, key=lambda r: -abs(r["table"] - r["model"]))[:8]:
        print(f"  {r['label']:20s} {r['table']} -> {r['model']}  {r['rationale']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"model": config.model, "categories": len(objects), **out}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
