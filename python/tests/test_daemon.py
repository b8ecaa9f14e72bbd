"""The Python module against a real microgripd on the simulated plant (the binary from
MICROGRIP_BIN_DIR, as `cargo test --release --workspace` builds it; tests/python.rs builds the
module with maturin and runs these): a 5 um step and its settled opening, typed rejections,
full-rate telemetry into numpy without loss, the records read through the wire layout."""

import math
import os
import subprocess
import time
import unittest

import microgrip

BIN_DIR = os.environ.get("MICROGRIP_BIN_DIR")


@unittest.skipUnless(BIN_DIR, "MICROGRIP_BIN_DIR (the directory of microgripd) is not set")
class AgainstTheDaemon(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.name = f"py-{os.getpid()}"
        cls.daemon = subprocess.Popen(
            [os.path.join(BIN_DIR, "microgripd"), "--name", cls.name, "--allow-non-rt",
             "--status-interval-s", "60"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        start = time.monotonic()
        while True:
            try:
                cls.g = microgrip.connect(cls.name)
                return
            except (microgrip.DaemonNotRunning, microgrip.DaemonGone):
                # Not serving yet, or serving but not yet ticking (a loaded machine sets up
                # slowly): wait while the process lives, up to 20 s.
                if cls.daemon.poll() is not None or time.monotonic() - start > 20:
                    cls.tearDownClass()
                    raise
                time.sleep(0.05)
            except BaseException:
                # tearDownClass does not run when setUpClass fails: never leave a daemon behind.
                cls.tearDownClass()
                raise

    @classmethod
    def tearDownClass(cls):
        if cls.daemon.poll() is None:
            cls.daemon.terminate()
            try:
                cls.daemon.wait(10)
            except subprocess.TimeoutExpired:
                cls.daemon.kill()
                cls.daemon.wait()

    def test_a_5_um_step_settles(self):
        g = self.g
        g.set_mode(microgrip.Mode.HAC_LAC)
        g.set_opening_um(100.0)
        g.wait_settled(0.05, 2.0)
        ack = g.set_opening_um(95.0)
        s = g.wait_settled(0.05, 2.0)
        self.assertLess(abs(s.sample.opening_um - 95.0), 0.05)
        self.assertGreater(s.sample.tick, ack.effective_tick)
        self.assertEqual(microgrip.Mode(s.sample.mode), microgrip.Mode.HAC_LAC)
        self.assertEqual(s.sample.mode_name, "hac-lac")
        self.assertIsNone(s.sample.fault())
        self.assertEqual(s.wire_version, microgrip.WIRE_VERSION)
        # The settling time of this command, from the tick it took effect.
        ack = g.set_opening_um(97.0)
        settled = g.wait_settled_after(ack, 0.05, 2.0)
        self.assertGreater(settled.settling_ticks, 0)
        self.assertAlmostEqual(settled.settling_s, settled.settling_ticks / s.rate_hz)

    def test_a_shaped_step_goes_through_the_feedforward(self):
        g = self.g
        g.set_mode(microgrip.Mode.RST)
        g.set_opening_um(100.0)
        g.wait_settled(0.05, 2.0)
        g.set_opening_um(95.0, shaping=microgrip.Shaping.ON)
        s = g.wait_settled(0.05, 2.0)
        self.assertLess(abs(s.sample.opening_um - 95.0), 0.05)
        self.assertEqual(s.sample.shaping, 1)

    def test_bad_commands_are_rejected_with_their_reason(self):
        g = self.g
        for call, reason in [
            (lambda: g.set_opening_um(math.nan), "not-finite"),
            (lambda: g.set_opening_um(50.0), "out-of-range"),
            (lambda: g.set_mode(17), "unknown-mode"),
            (lambda: g.set_opening_um(95.0, speed_um_s=-1.0), "bad-speed"),
        ]:
            with self.assertRaises(microgrip.Rejected) as e:
                call()
            self.assertEqual(e.exception.reason, reason)
            self.assertIsInstance(e.exception, microgrip.ClientError)
        # The refusal names the range it broke, as the Rust client does.
        with self.assertRaises(microgrip.Rejected) as e:
            g.set_opening_um(50.0)
        self.assertEqual(e.exception.limit, (50.0, 90.0, 110.0))
        self.assertIn("the opening 50 um is outside the configured stroke: 90 to 110 um", str(e.exception))
        # The loop keeps controlling.
        self.assertIsNone(g.state().sample.fault())

    def test_modes_by_name_and_a_state_that_reads_like_gripctl_json(self):
        import json

        g = self.g
        g.set_mode("rst")
        self.assertEqual(g.state().sample.mode, microgrip.Mode.RST)
        g.set_mode("hac-lac")
        self.assertEqual(g.state().sample.mode, microgrip.Mode.HAC_LAC)
        with self.assertRaises(ValueError) as e:
            g.set_mode("pid")
        self.assertIn("hac-lac", str(e.exception))
        s = g.state()
        r = repr(s)
        self.assertTrue(r.startswith("State(tick=") and "mode=hac-lac" in r and "fault=none" in r, r)
        mine = s.to_dict()
        out = subprocess.run(
            [os.path.join(BIN_DIR, "gripctl"), "--gripper", self.name, "status", "--json"],
            capture_output=True, check=True, text=True,
        )
        theirs = json.loads(out.stdout)
        self.assertEqual(sorted(mine), sorted(theirs))
        self.assertEqual(sorted(mine["left"]), sorted(theirs["left"]))
        for k in ["mode", "lifecycle", "fault", "realtime", "rt_flags", "rt_missing", "rate_hz",
                  "daemon_pid", "wire_version", "cpu", "rest_gap_um"]:
            self.assertEqual(mine[k], theirs[k], k)
        self.assertEqual(mine["mode"], "hac-lac")
        self.assertIsInstance(mine["rt_flags"], list)

    def test_record_py_without_arguments_prints_its_usage(self):
        here = os.path.dirname(os.path.abspath(__file__))
        out = subprocess.run(
            ["python3", os.path.join(here, "..", "examples", "record.py")],
            capture_output=True, text=True,
        )
        self.assertEqual(out.returncode, 2, out.stderr)
        self.assertIn("usage:", out.stderr)
        self.assertNotIn("Traceback", out.stderr)

    def test_telemetry_streams_into_numpy_without_loss(self):
        t = self.g.telemetry()
        got = []
        start = time.monotonic()
        while sum(len(a) for a in got) < 4000 and time.monotonic() - start < 5:
            got.append(t.read_numpy())
            time.sleep(0.002)
        import numpy as np

        a = np.concatenate(got)
        self.assertGreaterEqual(len(a), 4000)
        self.assertEqual(t.lost_batches, 0)
        self.assertTrue((np.diff(a["tick"].astype(np.int64)) == 1).all(), "every tick, in order")
        self.assertTrue(np.isfinite(a["left"]["measured_um"]).all())

    def test_every_field_of_the_records_is_an_attribute_and_a_numpy_column(self):
        # The fields come from the wire layout (docs/wire.md), not from a list in Python.
        layout = {name: fields for name, _, _, fields in microgrip.layout()}
        s = self.g.state()
        records = {"State": s, "TelemetrySample": s.sample, "ArmSample": s.sample.left}
        for name, record in records.items():
            visible = [f for f, _, _, _ in layout[name] if not f.startswith("_")]
            self.assertEqual(sorted(dir(record)), sorted(visible), name)
            for f in visible:
                getattr(record, f)
        with self.assertRaises(AttributeError):
            s.sample.no_such_field
        # The bytes are the shared-memory record's; numpy reads them with the same layout.
        import numpy as np

        row = np.frombuffer(s.sample.to_bytes(), dtype=microgrip.telemetry_dtype())[0]
        self.assertEqual(row["tick"], s.sample.tick)
        self.assertEqual(row["left"]["measured_um"], s.sample.left.measured_um)
        self.assertEqual(row["right"]["flags"], s.sample.right.flags)
        self.assertEqual(s.sample.fields()["left"]["setpoint_um"], s.sample.left.setpoint_um)

    def test_the_vocabularies_are_the_daemons(self):
        self.assertEqual(microgrip.Mode.HAC_LAC.wire_name, "hac-lac")
        self.assertEqual(microgrip.Reason(2).wire_name, "out-of-range")
        with self.assertRaises(ValueError) as e:
            self.g.set_opening_um(95.0, shaping="sometimes")
        self.assertIn("default, off, on", str(e.exception))

    def test_no_daemon_is_daemon_not_running(self):
        with self.assertRaises(microgrip.DaemonNotRunning):
            microgrip.connect(f"nobody-{os.getpid()}")


if __name__ == "__main__":
    unittest.main()
