"""How often this machine stops a running process: the floor under any live latency figure.

usage: python benchmarks/bench_host_stalls.py [--seconds 30]
A busy loop reads the clock and records every gap longer than 2 ms. Such a gap
is time the process was not running, through host scheduling, CPU steal or
interrupts, since the loop itself takes well under a microsecond per turn. Then
1 ms sleeps, the pacing pattern of the hardware node, and their oversleep
percentiles. A live chain cannot have a p99 latency below what the host does
to a busy loop in 1 % of its time. Run it next to `tplat soak`.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args()
    t_end = time.perf_counter() + args.seconds
    last = time.perf_counter()
    gaps = []
    while True:
        now = time.perf_counter()
        if now - last > 0.002:
            gaps.append(now - last)
        last = now
        if now > t_end:
            break
    g = np.asarray(gaps) * 1e3
    n_sleep = int(args.seconds * 500)
    over = np.empty(n_sleep)
    for i in range(n_sleep):
        t0 = time.perf_counter()
        time.sleep(0.001)
        over[i] = (time.perf_counter() - t0 - 0.001) * 1e3
    res = {
        "busy_loop_seconds": args.seconds,
        "gaps_over_2ms": len(g), "gaps_over_10ms": int(np.sum(g > 10)), "gaps_over_30ms": int(np.sum(g > 30)),
        "max_gap_ms": float(g.max()) if len(g) else 0.0, "stalled_fraction": float(g.sum() / 1e3 / args.seconds),
        "sleep_1ms_oversleep_ms": {q: float(np.percentile(over, float(q))) for q in ("50", "99", "99.9")}
        | {"max": float(over.max())},
    }  # fmt: skip
    print(f"busy loop {args.seconds:g} s: {res['gaps_over_2ms']} gaps > 2 ms, {res['gaps_over_10ms']} > 10 ms, "
          f"{res['gaps_over_30ms']} > 30 ms, max {res['max_gap_ms']:.1f} ms; stalled {100 * res['stalled_fraction']:.2f} %")  # fmt: skip
    o = res["sleep_1ms_oversleep_ms"]
    print(
        f"1 ms sleeps: oversleep p50 {o['50']:.3f} ms, p99 {o['99']:.3f} ms, p99.9 {o['99.9']:.3f} ms, max {o['max']:.1f} ms"
    )
    print(json.dumps(res))


if __name__ == "__main__":
    main()
