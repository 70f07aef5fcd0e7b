"""Benchmark of the live view's front (live/front.py): what relaying a viewer through it costs,
against the same viewer on the Foxglove SDK's server directly, in the same run (the machine's
speed drifts).

One process holds the SDK's server (one channel), the front before it and one websockets client;
each round measures, direct and through the front:
* latency: one message logged, the time until the client has it (median and p99 of --pings);
* throughput: --messages messages of --size bytes logged at once, the rate the client gets them
  and this process's CPU per message (server, front and client together).

Run: .venv/bin/python bench/bench_front.py [--rounds R] [--pings N] [--messages N] [--size B]
"""

import argparse
import struct
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / 'test'))
import foxglove  # noqa: E402
from foxglove import Channel, Schema  # noqa: E402
from foxglove_client import FoxgloveClient  # noqa: E402

from robosalmon_ros.live.front import Front  # noqa: E402

TOPIC = '/fish/odom'


def latencies(client: FoxgloveClient, channel: Channel, pings: int) -> list[float]:
    out = []
    for i in range(pings):
        payload = struct.pack('<I', i) + b'x' * 60
        start = time.perf_counter()
        channel.log(payload)
        while True:
            frame = client.ws.recv(timeout=5.0)
            if isinstance(frame, bytes) and frame[0] == 1 and frame[13:] == payload:
                break
        out.append(time.perf_counter() - start)
    return out


def throughput(client: FoxgloveClient, channel: Channel, n: int, size: int
               ) -> tuple[float, float, int]:
    """(messages a second received, CPU seconds per message, messages received)."""
    body = b'y' * (size - 4)
    marker = struct.pack('<I', 0xFFFFFFFF) + body
    cpu0, t0 = time.process_time(), time.perf_counter()
    for i in range(n):
        channel.log(struct.pack('<I', i) + body)
    channel.log(marker)
    got = 0
    while True:
        frame = client.ws.recv(timeout=10.0)
        if isinstance(frame, bytes) and frame[0] == 1:
            if frame[13:] == marker:
                break
            got += 1
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    return got / wall, cpu / max(got, 1), got


def round_of(url: str, channel: Channel, args: argparse.Namespace) -> dict[str, float]:
    with FoxgloveClient(url, connect_timeout_s=10) as client:
        client.until(lambda: TOPIC in client.channels, 10, 'the channel')
        client.subscribe(TOPIC)
        time.sleep(0.2)
        lat = latencies(client, channel, args.pings)
        rate, cpu, got = throughput(client, channel, args.messages, args.size)
    return {'p50_ms': 1e3 * float(np.median(lat)), 'p99_ms': 1e3 * float(np.percentile(lat, 99)),
            'rate': rate, 'cpu_us': 1e6 * cpu, 'got': got}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--pings', type=int, default=300)
    parser.add_argument('--messages', type=int, default=5000)
    parser.add_argument('--size', type=int, default=720, help='bytes (an odom in CDR: 720)')
    args = parser.parse_args()
    context = foxglove.Context()
    server = foxglove.start_server(name='bench', host='127.0.0.1', port=0, context=context,
                                   message_backlog_size=args.messages + 10)
    channel = Channel(TOPIC, schema=Schema(name='x', encoding='jsonschema', data=b'{}'),
                      message_encoding='json', context=context)
    front = Front('127.0.0.1', 0, server.port, (), lambda line: None)
    rows: dict[str, list[dict[str, float]]] = {'direct': [], 'front': []}
    try:
        print(f'{"round":>5s} {"way":>7s} {"p50 ms":>7s} {"p99 ms":>7s} {"msg/s":>9s} '
              f'{"CPU us/msg":>10s} {"received":>8s}')
        for r in range(1, args.rounds + 1):
            for way, port in (('direct', server.port), ('front', front.port)):
                row = round_of(f'ws://127.0.0.1:{port}', channel, args)
                rows[way].append(row)
                print(f'{r:5d} {way:>7s} {row["p50_ms"]:7.3f} {row["p99_ms"]:7.3f} '
                      f'{row["rate"]:9.0f} {row["cpu_us"]:10.1f} {row["got"]:8.0f}')
    finally:
        front.stop()
        server.stop()
    med = {way: {k: float(np.median([row[k] for row in rs])) for k in rs[0]}
           for way, rs in rows.items()}
    d, f = med['direct'], med['front']
    print(f'median direct: p50 {d["p50_ms"]:.3f} ms, {d["rate"]:.0f} msg/s, '
          f'{d["cpu_us"]:.1f} us CPU a message')
    print(f'median front:  p50 {f["p50_ms"]:.3f} ms, {f["rate"]:.0f} msg/s, '
          f'{f["cpu_us"]:.1f} us CPU a message')
    added_ms = f['p50_ms'] - d['p50_ms']
    print(f'front/direct: latency x{f["p50_ms"] / d["p50_ms"]:.2f} (+{added_ms:.3f} ms), '
          f'rate x{f["rate"] / d["rate"]:.2f}, CPU a message x{f["cpu_us"] / d["cpu_us"]:.2f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
