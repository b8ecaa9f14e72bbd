"""The Python module's side of tests/command_latency.rs: `n` set-opening commands to gripper
NAME, the same openings and naps as the Rust client's there, each printed as one JSON line:
[CLOCK_MONOTONIC before the call (ns), effective_tick, sent_ns, received_ns, handed_ns, opening].

usage: latency.py NAME N
"""
import json
import sys
import time

import microgrip

name, n = sys.argv[1], int(sys.argv[2])
g = microgrip.connect(name)
out = []
for k in range(n):
    opening = 98.0 if k % 2 == 0 else 99.0
    t = time.monotonic_ns()
    ack = g.set_opening_um(opening)
    out.append([t, ack.effective_tick, ack.sent_ns, ack.received_ns, ack.handed_ns, opening])
    # Not in phase with the ticks (as the Rust client's naps).
    time.sleep((700 + (k * 37) % 300) / 1e6)
print("\n".join(json.dumps(r) for r in out))
