"""Benchmark of `capdet-mc solve --strategy nowait` (guidance only) on the paper scenario.

Prints, measured in one run on the same maneuvers (N1 = N2 = 101 unless --nodes):
  1. median wall time per maneuver with the default backend (clarabel),
  2. ipopt / clarabel time ratio (target >= 5x),
  3. total guidance time / time inside the conic solver for clarabel (target <= 1.5x),
and the forward-simulation (verification) time separately. Single process; pin it to one core with
`taskset -c 0` for the issue's "one core" figure.
"""

from __future__ import annotations

import argparse
import statistics
import time

from capdet_mc.config import load_scenario, with_overrides
from capdet_mc.maneuver.solve import solve_maneuver


def run(backend: str, samples: int, nodes: int, rate: float, verify: bool = False) -> list[dict]:
    out = []
    base = load_scenario()
    for i in range(samples):
        sc = with_overrides(base, {"guidance.backend": backend, "maneuver.sample": i, "target.rate_deg_s": rate,
                                   "guidance.step1.nodes": nodes, "guidance.step2.nodes": nodes,
                                   "verify.forward_simulation": verify})
        t0 = time.perf_counter()
        r = solve_maneuver(sc)
        wall = time.perf_counter() - t0
        st = r.summary.model_dump()["steps"]
        solver = sum((st[k] or {}).get("solver_time") or 0.0 for k in ("step1", "step2"))
        out.append({"wall": wall, "solver": solver, "status": r.summary.status,
                    "verify": r.summary.timing.get("verify", 0.0)})
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=7)
    ap.add_argument("--nodes", type=int, default=101)
    ap.add_argument("--rate", type=float, default=3.0)
    args = ap.parse_args()
    solve_maneuver(with_overrides(load_scenario(), {"verify.forward_simulation": False}))  # warm caches
    cl = run("clarabel", args.samples, args.nodes, args.rate)
    ip = run("ipopt", args.samples, args.nodes, args.rate)
    med_cl = statistics.median(r["wall"] for r in cl)
    med_ip = statistics.median(r["wall"] for r in ip)
    ratio_solver = statistics.median(r["wall"] / max(r["solver"], 1e-9) for r in cl)
    ver = run("clarabel", min(2, args.samples), args.nodes, args.rate, verify=True)
    print(f"maneuvers: {args.samples} per backend, N1 = N2 = {args.nodes}, rate {args.rate} deg/s, nowait")
    print("statuses clarabel:", [r["status"] for r in cl], " ipopt:", [r["status"] for r in ip])
    feas = [r["wall"] for r in cl if r["status"] == "feasible"]
    print(f"1. median solve (clarabel, guidance only): {med_cl:.3f} s per maneuver (target < 0.5 s); "
          f"feasible ones only: {statistics.median(feas) if feas else float('nan'):.3f} s")
    print(f"2. ipopt / clarabel: {med_ip / med_cl:.2f}x (target >= 5x)")
    print(f"3. clarabel total / inside the conic solver: {ratio_solver:.2f}x (target <= 1.5x)")
    print(f"   verification (open + closed-loop simulation): median {statistics.median(r['verify'] for r in ver):.2f} s")


if __name__ == "__main__":
    main()
