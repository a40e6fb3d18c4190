"""Service overhead: a 20-step walk at 60 fps in JSON through uvicorn on loopback vs the engine alone.

Prints engine-only time, end-to-end p50/p99 latency and throughput with 1 and 8 concurrent clients, the NDJSON
stream's first-frame and last-line times, and the server's resident memory with the default library loaded
before and after 1,000 walk requests.

    .venv/bin/python bench/bench_service.py [--requests 200] [--memory-requests 1000]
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

import httpx
import orjson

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


def engine_times(cache_dir: Path, footsteps: list[dict], repeats: int) -> tuple[list[float], list[float], int]:
    """(engine-only seconds, engine + orjson seconds, frame count) per repeat, in this process."""
    from engine.procedural import default_library
    from engine.walk import synthesize_walk
    from service.payloads import dumps, motion_payload

    library = default_library(cache_dir)
    synthesize_walk(library, footsteps, fps=FPS)  # warm caches
    engine, serialised = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        walk = synthesize_walk(library, footsteps, fps=FPS)
        t1 = time.perf_counter()
        dumps(motion_payload("default", walk.motion, walk.steps, walk.metrics))
        t2 = time.perf_counter()
        engine.append(t1 - t0)
        serialised.append(t2 - t0)
    return engine, serialised, walk.motion.frame_count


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
    process = subprocess.Popen(command, cwd=ROOT, env=env)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/health", timeout=1).status_code == 200:
                return process
        except httpx.HTTPError:
            time.sleep(0.1)
    process.kill()
    raise RuntimeError("server did not come up")


def run_clients(url: str, body: bytes, clients: int, per_client: int) -> tuple[list[float], float]:
    """Latencies of every request and the wall time, `clients` threads each with its own keep-alive connection."""
    latencies: list[float] = []
    lock = threading.Lock()
    headers = {"content-type": "application/json"}

    def client() -> None:
        mine = []
        with httpx.Client(timeout=60) as http:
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
    with httpx.Client(timeout=60) as http:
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=200, help="requests per concurrency level")
    parser.add_argument("--memory-requests", type=int, default=1000, help="walk requests before the second RSS reading")
    parser.add_argument("--cache-dir", type=Path, default=ROOT / "var" / "cache")
    args = parser.parse_args()

    footsteps = course()
    body = orjson.dumps({"footsteps": footsteps, "fps": FPS, "format": "json"})
    engine, serialised, frames = engine_times(args.cache_dir, footsteps, repeats=max(30, args.requests // 4))
    engine_p50 = statistics.median(engine)
    print(f"{STEPS}-step walk at {FPS} fps: {frames} frames", flush=True)
    print(f"engine only (synthesize_walk, in process):  p50 {engine_p50 * 1e3:7.2f} ms   p99 {percentile(engine, 99) * 1e3:7.2f} ms")
    print(f"engine + orjson payload (in process):       p50 {statistics.median(serialised) * 1e3:7.2f} ms", flush=True)

    port = free_port()
    with tempfile.TemporaryDirectory() as library_dir:
        env = dict(os.environ, STOPY_CACHE_DIR=str(args.cache_dir), STOPY_LIBRARY_DIR=library_dir)
        env.pop("STOPY_API_KEY", None)
        server = start_server(port, env)
        try:
            url = f"http://127.0.0.1:{port}/v1/libraries/default/walk"
            answer = httpx.post(url, content=body, headers={"content-type": "application/json"}, timeout=60)
            answer.raise_for_status()
            sent = 1
            rss_before = rss_mb(server.pid)
            print(f"JSON answer {len(answer.content) / 1024:.0f} KiB; server RSS with the default library loaded: "
                  f"{rss_before:.1f} MB\n", flush=True)
            print("| clients | requests | p50 ms | p99 ms | throughput req/s | frames/s | p50 / engine p50 |")
            print("|--------:|---------:|-------:|-------:|-----------------:|---------:|-----------------:|", flush=True)
            for clients in (1, 8):
                latencies, wall = run_clients(url, body, clients, max(1, args.requests // clients))
                sent += len(latencies) + clients  # each client also sends one warm-up request
                p50, rate = statistics.median(latencies), len(latencies) / wall
                print(
                    f"| {clients:7d} | {len(latencies):8d} | {p50 * 1e3:6.2f} | {percentile(latencies, 99) * 1e3:6.2f} "
                    f"| {rate:16.1f} | {rate * frames:8.0f} | {p50 / engine_p50:15.2f}x |",
                    flush=True,
                )
                if clients == 1:
                    one_client_ratio = p50 / engine_p50
            first, last = ndjson_arrivals(url, footsteps, 10)
            sent += 10
            print(f"\nNDJSON stream of the same walk: first frame after {statistics.median(first) * 1e3:.0f} ms, "
                  f"last line after {statistics.median(last) * 1e3:.0f} ms (p50 of 10)", flush=True)
            remaining = args.memory_requests - sent
            if remaining > 0:
                per_client = math.ceil(remaining / 4)
                run_clients(url, body, 4, per_client - 1)
                sent += 4 * per_client
            rss_after = rss_mb(server.pid)
        finally:
            server.terminate()
            server.wait(timeout=30)

    print(f"\nserver RSS: {rss_before:.1f} MB before, {rss_after:.1f} MB after {sent} walk requests "
          f"({rss_after - rss_before:+.1f} MB)")
    print(f"end-to-end / engine-only (1 client, p50): {one_client_ratio:.2f}x (target <= 2x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
