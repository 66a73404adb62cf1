"""Replay throughput as users see it: bulk vs per-message bag decoding, and `tplat replay` wall clock vs data time.

usage: python benchmarks/bench_replay.py [--bag BAG ...] [--repeat N]
Side by side in one run, per bag:
  * decoding the estimators' topics: the bulk path (load_bag: whole chunks, numpy per layout)
    against the per-message path (mcap's record reader and cdr.decode per message), and the ratio;
  * `tplat replay BAG --json` in a fresh process: wall clock from process start (the JSON's
    real_time_factor), its stages, and the peak RSS of the process, on the ahead-of-time kernels
    and on numba alone (TPLAT_NO_AOT=1), alternating, and the ratio.
Make a long bag first for the issue's targets, e.g. `tplat sim sine --duration 300 --out out/sine300`.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from tplat_sensing.bag.data import load_bag
from tplat_sensing.bag.reader import BagReader


def per_message_decode(bag: str) -> int:
    """The old path: every message through mcap's StreamReader and cdr.decode."""
    n = 0
    for m in BagReader(bag).messages():
        if m.topic.endswith(("amplifier/samples", "camera/pose", "camera/dea_lengths")):
            m.decode()
            n += 1
    return n


_CHILD = """import re, sys
from tplat_sim.cli import main
rc = main(sys.argv[1:])
with open("/proc/self/status") as fh:  # VmHWM: this process's peak RSS (ru_maxrss carries the parent's over fork)
    print("VMHWM_KB", re.search(r"VmHWM:\\s+(\\d+)", fh.read()).group(1), file=sys.stderr)
sys.exit(rc)
"""


def replay_process(bag: str, *, numba_only: bool = False) -> dict:
    """``tplat replay BAG --json`` in a fresh process; ``numba_only``: without the ahead-of-time kernels."""
    env = {k: v for k, v in os.environ.items() if k != "TPLAT_NO_AOT"}
    if numba_only:
        env["TPLAT_NO_AOT"] = "1"
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _CHILD, "replay", bag, "--json", "--no-progress"],
                          capture_output=True, text=True, check=True, env=env)  # fmt: skip
    wall = time.perf_counter() - t0
    res = json.loads(proc.stdout)
    hwm = [int(line.split()[1]) for line in proc.stderr.splitlines() if line.startswith("VMHWM_KB")]
    return {**res, "outer_wall_s": wall, "peak_rss_mb": hwm[0] / 1024 if hwm else float("nan")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bag", nargs="+", default=["bags/sine"])
    ap.add_argument("--repeat", type=int, default=3, help="best of N (default 3)")
    args = ap.parse_args()
    load_bag(args.bag[0], truth=False)  # load the compiled walker once
    for bag in args.bag:
        bulk = per = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            data = load_bag(bag, truth=False)
            bulk = min(bulk, time.perf_counter() - t0)
        t0 = time.perf_counter()
        n = per_message_decode(bag)
        per = time.perf_counter() - t0
        runs, numba_runs = [], []
        for _ in range(args.repeat):  # alternating, so that the host's drift falls on both
            runs.append(replay_process(bag))
            numba_runs.append(replay_process(bag, numba_only=True))
        best = min(runs, key=lambda r: r["wall_s"])
        best_numba = min(numba_runs, key=lambda r: r["wall_s"])
        st = best["stages_s"]
        print(f"{bag}: {data.duration:.0f} s of data, {n} messages of the estimators' topics, {Path(bag).stat().st_size / 1e6 if Path(bag).is_file() else sum(f.stat().st_size for f in Path(bag).glob('*.mcap')) / 1e6:.0f} MB")  # fmt: skip
        print(f"  decode: bulk {bulk:7.3f} s   per-message {per:7.3f} s   ratio {per / bulk:5.1f}x")
        print(f"  tplat replay (best of {args.repeat}): wall {best['wall_s']:.2f} s from process start = "
              f"{1 / best['real_time_factor']:.0f}x faster than real time; peak RSS {max(r['peak_rss_mb'] for r in runs):.0f} MB")  # fmt: skip
        print(f"    start-up {st['startup']:.2f}  io {st['io']:.2f}  RLS {st['actuator']:.2f}  EKF {st['estimator']:.2f}  "
              f"scoring {st['evaluation']:.2f} s; estimators alone {1 / best['compute_real_time_factor']:.0f}x")  # fmt: skip
        print(f"  on numba alone (TPLAT_NO_AOT=1): wall {best_numba['wall_s']:.2f} s, start-up "
              f"{best_numba['stages_s']['startup']:.2f} s, peak RSS {max(r['peak_rss_mb'] for r in numba_runs):.0f} MB; "
              f"the ahead-of-time kernels {best_numba['wall_s'] / best['wall_s']:.2f}x faster")  # fmt: skip


if __name__ == "__main__":
    main()
