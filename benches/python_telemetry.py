"""Full-rate telemetry into numpy from the Python module for a while (issue #19's target: 20 kHz
for 10 minutes, 0 samples lost), keeping nothing: every tick counted and checked to follow the
one before, and the reader's own CPU time.

usage: PYTHONPATH=<the installed module> python3 benches/python_telemetry.py GRIPPER SECONDS
Prints one JSON object; exits 1 if a batch was lost or a tick missing.
"""
import json
import sys
import time

import numpy as np

import microgrip

gripper, seconds = sys.argv[1], float(sys.argv[2])
g = microgrip.connect(gripper)
t = g.telemetry()
samples, gaps, last = 0, 0, None
cpu0, start = time.process_time(), time.monotonic()
while time.monotonic() - start < seconds:
    a = t.read_numpy()
    if len(a):
        ticks = a["tick"].astype(np.int64)
        if last is not None and ticks[0] != last + 1:
            gaps += 1
        gaps += int((np.diff(ticks) != 1).sum())
        last = int(ticks[-1])
        samples += len(a)
    time.sleep(0.01)
wall, cpu = time.monotonic() - start, time.process_time() - cpu0
print(json.dumps({
    "seconds": round(wall, 1),
    "samples": samples,
    "rate_hz": round(samples / wall),
    "lost_batches": t.lost_batches,
    "tick_gaps": gaps,
    "cpu_percent_of_one_core": round(100 * cpu / wall, 2),
}))
sys.exit(1 if t.lost_batches or gaps else 0)
