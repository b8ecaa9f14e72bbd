"""Records full-rate telemetry to a .npy file (a numpy structured array, one row per tick, the
fields of TelemetrySample): python3 record.py GRIPPER SECONDS OUT.npy"""

import json
import sys
import time

import numpy as np

import microgrip

gripper, seconds, out = sys.argv[1], float(sys.argv[2]), sys.argv[3]
g = microgrip.connect(gripper)
t = g.telemetry()
parts = []
end = time.monotonic() + seconds
while time.monotonic() < end:
    parts.append(t.read_numpy())
    time.sleep(0.002)
parts.append(t.read_numpy())
a = np.concatenate(parts)
np.save(out, a)
print(json.dumps({"samples": int(len(a)), "lost_batches": int(t.lost)}))
sys.exit(1 if t.lost else 0)
