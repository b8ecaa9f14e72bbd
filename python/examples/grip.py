"""Close the gripper by 5 um, wait until it settles, open it again: python3 grip.py [GRIPPER]"""

import sys

import microgrip

g = microgrip.connect(sys.argv[1] if len(sys.argv) > 1 else "default")
g.set_mode(microgrip.Mode.HAC_LAC)
ack = g.set_opening_um(95.0)
s = g.wait_settled(0.05, timeout_s=1.0)
print(f"opening {s.sample.opening_um:.3f} um, command applied at tick {ack.effective_tick}")
g.set_opening_um(100.0)
