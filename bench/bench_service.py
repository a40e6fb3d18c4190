"""Service overhead: a 20-step walk at 60 fps in JSON through uvicorn on loopback vs the engine alone.

Prints engine-only time, end-to-end p50/p99 latency and throughput with 1 and 8 concurrent clients, the NDJSON
stream's first-frame and last-line times, the live WebSocket's reply to each footstep, and the server's resident
memory with the default library loaded before and after 1,000 walk requests. Then eight clients' throughput against
`stopy serve --workers N` for N = 1, 2 and the CPU count, in alternating rounds.

    .venv/bin/python bench/bench_service.py [--requests 100] [--memory-requests 1000] [--worker-rounds 3]

Engine-only and one-client requests alternate, so both see the same machine load.
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx2
import orjson
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

STEPS = 20
FPS = 60


def course(step_count: int = STEPS, stride_m: float = 0.65, width_m: float = 0.2) -> list[dict]:
    """step_count steps need step_count + 2 footprints: straight ahead, left feet at +X."""
    return [
        {
            "foot": "left" if i % 2 == 0 else "right",
            "position": [width_m / 2 if i % 2 == 0 else -width_m / 2, 0.0, i * stride_m],
            "yaw_deg": 0.0,
        }
        for i in range(step_count + 2)
    ]


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, math.ceil(q / 100 * len(ordered)) - 1))]


def interleaved_times(cache_dir: Path, footsteps: list[dict], url: str, body: bytes, rounds: int):
    """Engine-only time in this process and end-to-end time of one client, alternating so both see the same load.

    -> (engine seconds, engine + orjson seconds, end-to-end seconds, frame count).
    """
    from engine.procedural import default_library
    from engine.walk import synthesize_walk
    from service.payloads import dumps, motion_payload

    library = default_library(cache_dir)
    synthesize_walk(library, footsteps, fps=FPS)  # warm caches
    engine, serialised, end_to_end = [], [], []
    headers = {"content-type": "application/json"}
    with httpx2.Client(timeout=60) as http:
        http.post(url, content=body, headers=headers).raise_for_status()
        for _ in range(rounds):
            t0 = time.perf_counter()
            walk = synthesize_walk(library, footsteps, fps=FPS)
            t1 = time.perf_counter()
            dumps(motion_payload("default", walk.motion, walk.steps, walk.metrics))
            t2 = time.perf_counter()
            response = http.post(url, content=body, headers=headers)
            response.raise_for_status()
            _ = response.content
            t3 = time.perf_counter()
            engine.append(t1 - t0)
            serialised.append(t2 - t0)
            end_to_end.append(t3 - t2)
    return engine, serialised, end_to_end, walk.motion.frame_count


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def start_server(port: int, env: dict[str, str]) -> subprocess.Popen:
    command = [sys.executable, "-m", "uvicorn", "--factory", "service.app:create_app", "--port", str(port),
               "--host", "127.0.0.1", "--log-level", "warning", "--no-access-log"]
    return wait_for_health(subprocess.Popen(command, cwd=ROOT, env=env), port)


def wait_for_health(process: subprocess.Popen, port: int) -> subprocess.Popen:
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        try:
            if httpx2.get(f"http://127.0.0.1:{port}/health", timeout=1).status_code == 200:
                return process
        except httpx2.HTTPError:
            time.sleep(0.1)
    process.kill()
    raise RuntimeError("server did not come up")


def run_clients(url: str, body: bytes, clients: int, per_client: int, fresh: bool = False) -> tuple[list[float], float]:
    """Latencies of every request and the wall time, `clients` threads each with its own keep-alive connection
    (`fresh`: a new connection for every request)."""
    latencies: list[float] = []
    lock = threading.Lock()
    headers = {"content-type": "application/json"}
    limits = httpx2.Limits(max_keepalive_connections=0) if fresh else httpx2.Limits()

    def client() -> None:
        mine = []
        with httpx2.Client(timeout=60, limits=limits) as http:
            http.post(url, content=body, headers=headers).raise_for_status()  # connect + warm
            for _ in range(per_client):
                t0 = time.perf_counter()
                response = http.post(url, content=body, headers=headers)
                response.raise_for_status()
                _ = response.content
                mine.append(time.perf_counter() - t0)
        with lock:
            latencies.extend(mine)

    threads = [threading.Thread(target=client) for _ in range(clients)]
    t0 = time.perf_counter()
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return latencies, time.perf_counter() - t0


def ndjson_arrivals(url: str, footsteps: list[dict], repeats: int) -> tuple[list[float], list[float]]:
    """Seconds to the first frame line and to the last line of a streamed (NDJSON) walk."""
    body = orjson.dumps({"footsteps": footsteps, "fps": FPS, "format": "ndjson"})
    first, last = [], []
    with httpx2.Client(timeout=60) as http:
        for _ in range(repeats):
            t0 = time.perf_counter()
            first_at = None
            with http.stream("POST", url, content=body, headers={"content-type": "application/json"}) as response:
                for line in response.iter_lines():
                    if first_at is None and line.startswith('{"type":"frame"'):
                        first_at = time.perf_counter() - t0
            first.append(first_at)
            last.append(time.perf_counter() - t0)
    return first, last


def live_latencies(port: int, footsteps: list[dict], cache_dir: Path) -> tuple[list[float], list[float]]:
    """Per footstep after the first two: seconds from sending it over the live WebSocket to its step's reply, and
    the engine alone (`WalkSynthesizer.add` in this process) for the same footstep, alternating."""
    from websockets.sync.client import connect

    from engine.procedural import default_library
    from engine.walk import WalkSynthesizer

    library = default_library(cache_dir)
    over_socket, engine = [], []
    with connect(f"ws://127.0.0.1:{port}/v1/libraries/default/live", open_timeout=30) as ws:
        ws.send(orjson.dumps({"type": "start", "footsteps": footsteps[:2], "fps": FPS}).decode())
        for _ in range(2):  # the header, the first step
            ws.recv(timeout=30)
        local = WalkSynthesizer(library, fps=FPS)
        for footstep in footsteps[:2]:
            local.add(footstep)
        for footstep in footsteps[2:]:
            t0 = time.perf_counter()
            ws.send(orjson.dumps({"type": "footstep", "footstep": footstep}).decode())
            reply = orjson.loads(ws.recv(timeout=30))
            over_socket.append(time.perf_counter() - t0)
            assert reply["type"] == "step", reply
            t0 = time.perf_counter()
            local.add(footstep)
            engine.append(time.perf_counter() - t0)
        ws.send('{"type": "end"}')
        ws.recv(timeout=30)
    return over_socket, engine


def row(clients: int, latencies: list[float], wall: float, frames: int, engine_p50: float) -> str:
    p50, rate = statistics.median(latencies), len(latencies) / wall
    return (
        f"| {clients:7d} | {len(latencies):8d} | {p50 * 1e3:6.1f} | {percentile(latencies, 99) * 1e3:6.1f} "
        f"| {rate:16.2f} | {rate * frames:8.0f} | {p50 / engine_p50:15.2f}x |"
    )


def start_cli_server(port: int, env: dict[str, str], workers: int) -> subprocess.Popen:
    """`stopy serve --workers N` as a user runs it; waits for /health."""
    command = [sys.executable, "-m", "service.cli", "serve", "--port", str(port), "--workers", str(workers),
               "--log-level", "warning"]
    return wait_for_health(subprocess.Popen(command, cwd=ROOT, env=env), port)


def tree_rss_mb(pid: int) -> float:
    """Resident memory of a process and its worker processes (not multiprocessing's resource tracker)."""
    total = rss_mb(pid)
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == pid and b"resource_tracker" not in cmdline:
            total += rss_mb(int(stat.parent.name))
    return total


def workers_table(args, body: bytes, env: dict[str, str], frames: int) -> None:
    """Eight clients' throughput against 1, 2, ... worker processes, in alternating rounds (medians)."""
    counts = sorted({1, 2, os.cpu_count() or 2})
    kinds = {"keep-alive": False, "fresh": True}
    rates = {(n, k): [] for n in counts for k in kinds}
    p50s = {(n, k): [] for n in counts for k in kinds}
    memory: dict[int, float] = {}
    for _ in range(args.worker_rounds):
        for workers in counts:
            port = free_port()
            server = start_cli_server(port, env, workers)
            try:
                url = f"http://127.0.0.1:{port}/v1/libraries/default/walk"
                for kind, fresh in kinds.items():
                    latencies, wall = run_clients(url, body, 8, max(1, args.requests // 8), fresh)
                    rates[workers, kind].append(len(latencies) / wall)
                    p50s[workers, kind].append(statistics.median(latencies))
                memory[workers] = tree_rss_mb(server.pid)
            finally:
                server.terminate()
                server.wait(timeout=30)
    print(f"\n`stopy serve --workers N`, eight clients on keep-alive connections or a fresh connection a request, "
          f"{args.worker_rounds} alternating rounds: median (lowest-highest); {os.cpu_count()} CPU cores, the clients "
          "on them too")
    print("| workers | connections | walks/s | frames/s | p50 ms | vs 1 worker | RSS MB (all processes) |")
    print("|--------:|:------------|--------:|---------:|-------:|------------:|-----------------------:|")
    for workers in counts:
        for kind in kinds:
            got = rates[workers, kind]
            rate = statistics.median(got)
            spread = f"{rate:5.1f} ({min(got):.0f}-{max(got):.0f})"
            print(f"| {workers:7d} | {kind:11s} | {spread} | {rate * frames:8.0f} "
                  f"| {statistics.median(p50s[workers, kind]) * 1e3:6.1f} "
                  f"| {rate / statistics.median(rates[1, kind]):10.2f}x | {memory[workers]:22.0f} |", flush=True)
    print("(the kernel hands each new connection to one worker: a few keep-alive clients may all land on one)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=100, help="requests per concurrency level")
    parser.add_argument("--memory-requests", type=int, default=1000, help="walk requests before the second RSS reading")
    parser.add_argument("--worker-rounds", type=int, default=3, help="rounds of the workers table (0: skip it)")
    parser.add_argument("--cache-dir", type=Path, default=ROOT / "var" / "cache")
    args = parser.parse_args()

    footsteps = course()
    body = orjson.dumps({"footsteps": footsteps, "fps": FPS, "format": "json"})
    port = free_port()
    url = f"http://127.0.0.1:{port}/v1/libraries/default/walk"
    with tempfile.TemporaryDirectory() as library_dir:
        env = dict(os.environ, STOPY_CACHE_DIR=str(args.cache_dir), STOPY_LIBRARY_DIR=library_dir)
        env.pop("STOPY_API_KEY", None)
        server = start_server(port, env)
        try:
            rss_before = rss_mb(server.pid)
            with threadpool_limits(limits=1, user_api="blas"):  # the engine alone as the service runs it
                engine, serialised, one_client, frames = interleaved_times(args.cache_dir, footsteps, url, body, args.requests)
            sent = args.requests + 1
            engine_p50 = statistics.median(engine)
            size_kb = len(httpx2.post(url, content=body, headers={"content-type": "application/json"}, timeout=60).content) / 1024
            sent += 1
            print(f"{STEPS}-step walk at {FPS} fps: {frames} frames, JSON answer {size_kb:.0f} KiB")
            print(f"engine only (synthesize_walk, in process): p50 {engine_p50 * 1e3:6.1f} ms  p99 {percentile(engine, 99) * 1e3:6.1f} ms")
            print(f"engine + orjson payload (in process):      p50 {statistics.median(serialised) * 1e3:6.1f} ms")
            print(f"server RSS with the default library loaded: {rss_before:.1f} MB\n")
            print("| clients | requests | p50 ms | p99 ms | throughput req/s | frames/s | p50 / engine p50 |")
            print("|--------:|---------:|-------:|-------:|-----------------:|---------:|-----------------:|")
            # the 1-client row: requests alternated with the engine-only runs; its wall time is the requests' own
            print(row(1, one_client, sum(one_client), frames, engine_p50), flush=True)
            latencies, wall = run_clients(url, body, 8, max(1, args.requests // 8))
            sent += len(latencies) + 8  # each client also sends one warm-up request
            print(row(8, latencies, wall, frames, engine_p50), flush=True)
            first, last = ndjson_arrivals(url, footsteps, 10)
            sent += 10
            print(f"\nNDJSON stream of the same walk: first frame after {statistics.median(first) * 1e3:.0f} ms, "
                  f"last line after {statistics.median(last) * 1e3:.0f} ms (p50 of 10)", flush=True)
            live, live_engine = live_latencies(port, course(60), args.cache_dir)
            print(f"live WebSocket, a footstep at a time ({len(live)} after the first two): its step's reply after "
                  f"p50 {statistics.median(live) * 1e3:.1f} ms, p99 {percentile(live, 99) * 1e3:.1f} ms; the engine alone "
                  f"p50 {statistics.median(live_engine) * 1e3:.1f} ms "
                  f"({statistics.median(live) / statistics.median(live_engine):.2f}x)", flush=True)
            remaining = args.memory_requests - sent
            if remaining > 0:
                per_client = math.ceil(remaining / 4)
                run_clients(url, body, 4, per_client - 1)
                sent += 4 * per_client
            rss_after = rss_mb(server.pid)
        finally:
            server.terminate()
            server.wait(timeout=30)

    print(f"server RSS: {rss_before:.1f} MB before, {rss_after:.1f} MB after {sent} walk requests "
          f"({rss_after - rss_before:+.1f} MB)")
    ratio = statistics.median(one_client) / engine_p50
    print(f"end-to-end / engine-only (1 client, p50): {ratio:.2f}x (target <= 2x)")
    if args.worker_rounds > 0:
        with tempfile.TemporaryDirectory() as library_dir:
            workers_table(args, body, dict(env, STOPY_LIBRARY_DIR=library_dir), frames)
    return 0


if __name__ == "__main__":
    sys.exit(main())
