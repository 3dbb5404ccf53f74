"""Run the simulation benchmark matrix and print Markdown tables (docs/benchmarks.md).

1. Core vs bare JSBSim (foundation issue): `imflysim bench --no-autopilot` for 14,
   100 and 500 vehicles of each of our models (the core alone), and with the autopilots.
2. Core with every node streaming MAVLink telemetry to a listening GCS (autopilot
   issue): the same sizes with `--telemetry`.
3. With `--api-load`, also the API server under load (issue 12; bench/api_load.py, `imflysim bench
   --api-load`): 100 quadrotors at 1x, 100 stream clients, 200 REST requests a second, a client that
   reads nothing, 1,000 clients connecting and leaving.
Each row is one `run_bench` call: the variants alternate in `--rounds` short rounds and
the ratios are medians of the per-round ratios (quartiles in brackets). Simulated seconds
scale with the swarm so every variant flies the same vehicle·seconds.
Usage: .venv/bin/python bench/run_all.py [--vehicles 14,100,500] [--models imfly_fw,imfly_quad]
       [--rounds 12] [--budget 1400] [--no-telemetry | --no-autopilot] [--api-load] [--json FILE]
"""

from __future__ import annotations

import argparse
import json

from imflysim.bench import run_bench


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--models", default="imfly_fw,imfly_quad")
    p.add_argument("--vehicles", default="14,100,500")
    p.add_argument("--rounds", "--repeats", dest="rounds", type=int, default=12)
    p.add_argument("--budget", type=float, default=1400.0, help="vehicle·seconds of flight per timing")
    p.add_argument("--no-telemetry", action="store_true")
    p.add_argument("--no-autopilot", action="store_true", help="the core alone (implies --no-telemetry)")
    p.add_argument("--api-load", action="store_true", help="also the API server under load (bench/api_load.py)")
    p.add_argument("--json")
    args = p.parse_args()
    rows = []
    print(
        "| model | vehicles | sim s | bare RTF | core RTF | core+MAVLink RTF | core/bare | core+MAVLink/bare "
        "| datagrams/s | I/O thread CPU s/s | streamer CPU s/s |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")

    def ratio(d: dict | None) -> str:
        return f"{d['median']:.3f} [{d['q1']:.2f}–{d['q3']:.2f}]" if d else "–"

    for model in args.models.split(","):
        for n in map(int, args.vehicles.split(",")):
            seconds = max(2.0, args.budget / n)
            r = run_bench(
                n,
                model,
                seconds,
                args.rounds,
                telemetry=not (args.no_telemetry or args.no_autopilot),
                autopilot=not args.no_autopilot,
            )
            rows.append(r)
            tele = r.get("core_with_telemetry")
            io = r.get("telemetry", {})
            print(
                f"| {model} | {n} | {r['sim_seconds']:.1f} | {r['bare_jsbsim']['real_time_factor']:.1f} | "
                f"{r['core']['real_time_factor']:.1f} | {tele['real_time_factor'] if tele else float('nan'):.1f} | "
                f"{ratio(r['ratio_core_to_bare_detail'])} | "
                f"{ratio(r.get('ratio_core_with_telemetry_to_bare_detail'))} | "
                f"{io.get('datagrams_sent_per_s', 0):.0f} | {io.get('mavlink_io_cpu_s_per_s', 0):.3f} | "
                f"{io.get('streamer_cpu_s_per_s', 0):.3f} |",
                flush=True,
            )
    if args.api_load:
        from api_load import table  # bench/
        from imflysim.bench_load import run_load_bench, targets

        report = run_load_bench()
        rows.append({"api_load": report})
        print()
        print(table(report))
        for name, (value, met) in targets(report).items():
            print(f"- {name}: {value} ({'met' if met else 'NOT met'})")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
