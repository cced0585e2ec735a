#!/usr/bin/env python3
"""Summarises the timing of a real-time `pace eval` run from its episodes.jsonl.

Usage: eval_rt_summary.py DIR [DIR ...]

Per run: episodes, summed episode wall time, and the distribution over episodes of
each episode's execution-thread jitter p99, hand-over p99 and cut p99 (microseconds),
plus late action ends, cycle overruns and lost trace records. Prints Markdown.
"""
import json
import sys


def pct(xs, q):
    if not xs:
        return float("nan")
    xs = sorted(xs)
    k = min(len(xs) - 1, max(0, int(round(q / 100.0 * (len(xs) - 1)))))
    return xs[k]


def main(dirs):
    print("| run | episodes | wall s (sum) | jitter p99 µs: p50 / p90 / max | hand-over p99 µs: p50 / p90 / max | cut p99 µs: p50 / max | late ends | overruns | lost |")
    print("|---|---|---|---|---|---|---|---|---|")
    for d in dirs:
        rows = []
        with open(f"{d}/episodes.jsonl") as f:
            for line in f:
                line = line.strip()
                if line:
                    rows.append(json.loads(line))
        m = [r["metrics"] for r in rows]
        jit = [x["jitter_p99_us"] for x in m if x.get("jitter_p99_us", 0) > 0]
        ho = [x["handover_p99_us"] for x in m if x.get("handover_p99_us", 0) > 0]
        cut = [x["cut_total_p99_us"] for x in m if x.get("cut_total_p99_us", 0) > 0]
        wall = sum(r["wall_s"] for r in rows)
        late = sum(x.get("actuator_late_ends", 0) for x in m)
        over = sum(x.get("cycle_overruns", 0) for x in m)
        lost = sum(x.get("trace_lost", 0) for x in m)
        def f(x):
            return "–" if x != x else f"{x:.0f}"

        print(
            f"| {d} | {len(rows)} | {wall:.0f} | {f(pct(jit, 50))} / {f(pct(jit, 90))} / {f(max(jit, default=float('nan')))} "
            f"| {f(pct(ho, 50))} / {f(pct(ho, 90))} / {f(max(ho, default=float('nan')))} "
            f"| {f(pct(cut, 50))} / {f(max(cut, default=float('nan')))} | {late} | {over} | {lost} |"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
