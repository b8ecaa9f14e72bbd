"""Records full-rate telemetry to a .npy file (a numpy structured array, one row per tick, the
fields of TelemetrySample): python3 record.py GRIPPER SECONDS OUT.npy"""

import argparse
import json
import sys
import time

import numpy as np

import microgrip

parser = argparse.ArgumentParser(
    description="Record full-rate telemetry to a .npy file (one row per tick, the fields of TelemetrySample).",
    epilog="Exit codes: 0 recorded without loss, 1 batches were lost, 2 usage, 4 no daemon.",
)
parser.add_argument("gripper", help="the gripper's name (the daemon's ipc.name, e.g. default)")
parser.add_argument("seconds", type=float, help="how long to record (s)")
parser.add_argument("out", help="the .npy file to write")
args = parser.parse_args()
gripper, seconds, out = args.gripper, args.seconds, args.out
if not seconds > 0:
    parser.error(f"seconds must be positive, got {seconds}")
try:
    g = microgrip.connect(gripper)
except microgrip.DaemonNotRunning as e:
    print(f"record.py: {e}", file=sys.stderr)
    sys.exit(4)
t = g.telemetry()
parts = []
end = time.monotonic() + seconds
while time.monotonic() < end:
    parts.append(t.read_numpy())
    time.sleep(0.002)
parts.append(t.read_numpy())
a = np.concatenate(parts)
np.save(out, a)
print(json.dumps({"samples": int(len(a)), "lost_batches": int(t.lost_batches)}))
sys.exit(1 if t.lost_batches else 0)
