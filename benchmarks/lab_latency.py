"""The lab's latency: from a change sent over its websocket to the PNG frame back, at 256² on the
built-in ShadedCylinder, for a lighting change (the prepared Renderer re-used) and a trackball
turn (the visibility traced again), against issue 15's targets: ≤ 50 ms and ≤ 150 ms at the
95th percentile. Measured through Starlette's test client, in one process: the server's work
(edit, render, PNG) and the websocket's, not the browser's decoding of the PNG.

It is a benchmark, not a test: it prints what it measured and never fails on a target.

    python benchmarks/lab_latency.py [--count N]
"""

import argparse
import time

import numpy as np
from starlette.testclient import TestClient

import phongfit
from phongfit.tools.lab.server import make_app

TARGETS_MS = {"lighting change": 50.0, "trackball turn": 150.0}


def measure(count: int) -> dict[str, np.ndarray]:
    """Seconds per round trip, `count` of each kind, after one warm-up of each."""
    with TestClient(make_app(phongfit.default_scene()), base_url="http://127.0.0.1:8000") as client:
        session = client.post("/api/session").json()["session"]
        with client.websocket_connect(f"ws://127.0.0.1:8000/ws?session={session}") as ws:
            ws.receive_bytes()
            changes = {
                "lighting change": lambda k: {
                    "op": "set",
                    "path": "objects.0.material.shininess",
                    "value": 5.0 + k % 50,
                },
                "trackball turn": lambda k: {"op": "turn", "dx": 7, "dy": 3},
            }
            times = {}
            for name, change in changes.items():
                ws.send_json(change(-1))
                ws.receive_bytes()
                seconds = []
                for k in range(count):
                    start = time.perf_counter()
                    ws.send_json(change(k))
                    ws.receive_bytes()
                    seconds.append(time.perf_counter() - start)
                times[name] = np.asarray(seconds)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=40, help="changes of each kind (default: 40)")
    args = parser.parse_args()
    print(f"phongfit lab latency, 256x256 ShadedCylinder, {args.count} changes of each kind")
    print(f"{'change':<18} {'p50 ms':>8} {'p95 ms':>8} {'target p95':>11}  met")
    for name, seconds in measure(args.count).items():
        p50, p95 = np.percentile(1000 * seconds, [50, 95])
        target = TARGETS_MS[name]
        print(f"{name:<18} {p50:>8.1f} {p95:>8.1f} {target:>8.0f} ms  {'yes' if p95 <= target else 'no'}")


if __name__ == "__main__":
    main()
