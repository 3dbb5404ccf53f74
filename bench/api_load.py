"""API server under load (issue 12), the simulation flying in the same run: prints a Markdown table and the JSON.

100 imfly_quad at 1× real time behind the server `imflysim serve` runs (MAVLink endpoints, console, referee), 100
WebSocket clients on /api/stream at the full rate and 200 GET /api/nodes a second from separate processes; then a
client that reads nothing; then 1,000 clients connecting and leaving, three times. See
backend/imflysim/bench_load.py for how each figure is taken and docs/benchmarks.md for the targets.
``--workers N`` (``--in-process-shards K``) hosts the shards as `imflysim serve --workers N` does.
``--compare-workers 1,2`` runs the bench once per worker count, alternating, ``--repeats`` times, in one session,
and prints one row per run (with the load average) besides each run's table.
Usage: .venv/bin/python bench/api_load.py [--vehicles 100] [--ws-clients 100] [--rest-rps 200] [--seconds 20]
       [--churn-clients 1000] [--churn-rounds 3] [--open] [--no-referee] [--no-mavlink] [--json FILE]
       [--workers N | --compare-workers 1,2 [--repeats 2]] [--in-process-shards K]
"""

from __future__ import annotations

import argparse
import json
import os

from imflysim.bench_load import run_load_bench, targets
from imflysim.bench_workers import resolve_workers


def table(report: dict) -> str:
    load, slow, churn = report["load"], report["slow"], report["churn"]
    frames, others = load["ws_frames_per_s"], slow["others_frames_per_s"]
    rows = [
        "| figure | value | target |",
        "|---|---:|---|",
        f"| RTF (sim s / wall s, {load['seconds']:g} s window) | {load['rtf']:.3f} | ≥ 0.98 |",
        f"| REST GET /api/nodes p50 / p99 / max | {load['rest']['p50_ms']:.1f} / {load['rest']['p99_ms']:.1f} / "
        f"{load['rest']['max_ms']:.1f} ms ({load['rest']['requests']} requests) | p99 < 50 ms |",
        f"| stream frames/s per client: min / median (of {frames['target_hz']:g}) | {frames['min']:.2f} / "
        f"{frames['median']:.2f}; {frames['clients_at_95pct']}/{frames['clients']} clients ≥ 95 % "
        "| every client ≥ 95 % |",
        f"| with a client that reads nothing: others min / median | {others['min']:.2f} / {others['median']:.2f}; "
        f"{others['clients_at_95pct']}/{others['clients']} ≥ 95 %; RTF {slow['rtf']:.3f} | unchanged |",
    ]
    if slow["slow_client"]:
        first, last = slow["slow_client"][0], slow["slow_client"][-1]
        rows.append(
            f"| the slow client: frames sent / dropped, server RSS over {slow['seconds']:g} s | "
            f"{first['sent']}→{last['sent']} / {first['dropped']}→{last['dropped']}; "
            f"{slow['rss_mb']['start']:.1f}→{slow['rss_mb']['end']:.1f} MB (the referee's recent past "
            f"{slow['referee_past_mb']['start']:.1f}→{slow['referee_past_mb']['end']:.1f} MB of it, bounded) "
            "| dropped, memory flat |"
        )
    cpu = ", ".join(
        f"{name} {value:.2f}" for name, value in sorted(load["server_cpu_s_per_s"].items(), key=lambda kv: -kv[1])
    )
    rows.append(f"| server CPU s/s by thread (load window) | {cpu} | |")
    base = churn["baseline"]
    for r in churn["rounds"]:
        rows.append(
            f"| churn round {r['round'] + 1}: {churn['clients_per_round']} clients (failures {r['failures']}) "
            f"| fds {base['fds']}→{r['fds']}, tasks {base['tasks']}→{r['tasks']}, RSS {base['rss_mb']:.1f}→"
            f"{r['rss_mb']:.1f} MB, subscribers {r['subscribers']} | back to baseline |"
        )
    return "\n".join(rows)


def comparison(reports: list[dict]) -> str:
    """One row per run of ``--compare-workers``, in the order they ran."""
    rows = [
        "| run | workers | load average (1 min) at start | RTF | REST p50 / p99 | frames/s per client min / median "
        "| server process CPU s/s; workers' |",
        "|---:|---:|---:|---:|---:|---:|---|",
    ]
    for k, r in enumerate(reports):
        if "failed" in r:
            rows.append(f"| {k + 1} | {r['workers']} | {r['loadavg_before'][0]:.2f} | failed: {r['failed']} | | | |")
            continue
        load = r["load"]
        cpu = load["server_cpu_s_per_s"]
        workers_cpu = ", ".join(f"{cpu[n]:.2f}" for n in sorted(cpu) if n.startswith("worker ")) or "–"
        frames = load["ws_frames_per_s"]
        rows.append(
            f"| {k + 1} | {r['workers']} | {r['loadavg_before'][0]:.2f} | {load['rtf']:.3f} | "
            f"{load['rest']['p50_ms']:.1f} / {load['rest']['p99_ms']:.1f} ms | {frames['min']:.2f} / "
            f"{frames['median']:.2f} | {cpu.get('(process)', 0.0):.2f}; {workers_cpu} |"
        )
    return "\n".join(rows)


def _worker_counts(text: str) -> list[int]:
    try:
        return [resolve_workers(part.strip()) for part in text.split(",") if part.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _one_worker_count(text: str) -> int:
    try:
        return resolve_workers(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--vehicles", type=int, default=100)
    p.add_argument("--ws-clients", type=int, default=100)
    p.add_argument("--rest-rps", type=float, default=200.0)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--slow-seconds", type=float, default=30.0)
    p.add_argument("--churn-clients", type=int, default=1000)
    p.add_argument("--churn-rounds", type=int, default=3, help="0: no churn phase")
    p.add_argument("--open", action="store_true", help="no tokens")
    p.add_argument("--no-referee", action="store_true")
    p.add_argument("--no-mavlink", action="store_true", help="no endpoints (and so no console)")
    p.add_argument("--workers", type=_one_worker_count, default=1, metavar="N|auto", help="as imflysim serve's")
    p.add_argument("--in-process-shards", type=int, default=0, metavar="K", help="as imflysim serve's")
    p.add_argument(
        "--compare-workers",
        type=_worker_counts,
        default=None,
        metavar="N,M,…",
        help="run once per worker count, alternating, --repeats times (e.g. 1,2)",
    )
    p.add_argument("--repeats", type=int, default=2, help="with --compare-workers: rounds of the alternation")
    p.add_argument("--json")
    args = p.parse_args()
    if min(args.vehicles, args.ws_clients, args.churn_clients, args.repeats) < 1 or args.churn_rounds < 0:
        p.error("--vehicles, --ws-clients, --churn-clients and --repeats must be positive, --churn-rounds ≥ 0")
    if args.rest_rps <= 0 or args.seconds <= 0 or args.slow_seconds <= 0:
        p.error("--rest-rps, --seconds and --slow-seconds must be positive")
    if not 0 <= args.in_process_shards <= max(args.compare_workers or [args.workers]):
        p.error("--in-process-shards must be within 0..the worker count")
    counts = [args.workers] if args.compare_workers is None else args.compare_workers * args.repeats
    reports = []
    for workers in counts:
        loadavg = os.getloadavg()
        try:
            report = run_load_bench(
                args.vehicles,
                args.ws_clients,
                args.rest_rps,
                args.seconds,
                args.slow_seconds,
                args.churn_clients,
                args.churn_rounds,
                auth=not args.open,
                referee=not args.no_referee,
                mavlink=not args.no_mavlink,
                workers=workers,
                in_process_shards=args.in_process_shards if workers > 1 else 0,
            )
        except Exception as exc:  # noqa: BLE001 - one run that fails (a loaded machine's timeout) ends no other
            if len(counts) == 1:
                raise
            print(f"### {workers} worker(s): the run failed: {type(exc).__name__}: {exc}", flush=True)
            reports.append({"workers": workers, "loadavg_before": loadavg, "failed": f"{type(exc).__name__}"})
            continue
        reports.append(report)
        print(f"### {workers} worker(s): load average before {report['loadavg_before']}")
        print(table(report))
        print()
        for name, (value, met) in targets(report).items():
            print(f"- {name}: {value} ({'met' if met else 'NOT met'})")
        print(f"- load average before/after: {report['loadavg_before']} / {report['loadavg_after']}")
        print(flush=True)
    if len(reports) > 1:
        print(comparison(reports))
        print(f"(cores: {os.cpu_count()})")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(reports[0] if len(reports) == 1 else reports, f, indent=2)


if __name__ == "__main__":
    main()
