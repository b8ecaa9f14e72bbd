"""The Python client against a real microgripd on the simulated plant (the binary from
MICROGRIP_BIN_DIR, as `cargo test --release --workspace` builds it; tests/python.rs runs
these): a 5 um step and its settled opening, typed rejections, full-rate telemetry into numpy
without loss, and the wire version refusal."""

import math
import os
import subprocess
import time
import unittest

import microgrip
from microgrip import wire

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
        self.assertEqual(wire.Mode(s.sample.mode), microgrip.Mode.HAC_LAC)
        self.assertIsNone(s.sample.fault())
        self.assertEqual(s.wire_version, wire.WIRE_VERSION)

    def test_a_shaped_step_goes_through_the_feedforward(self):
        g = self.g
        g.set_mode(microgrip.Mode.RST)
        g.set_opening_um(100.0)
        g.wait_settled(0.05, 2.0)
        g.set_opening_um(95.0, shaping=wire.Shaping.ON)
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
        self.assertEqual(g.state().sample.mode, wire.Mode.RST)
        g.set_mode("hac-lac")
        self.assertEqual(g.state().sample.mode, wire.Mode.HAC_LAC)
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
        self.assertEqual(t.lost, 0)
        self.assertTrue((np.diff(a["tick"].astype(np.int64)) == 1).all(), "every tick, in order")
        self.assertTrue(np.isfinite(a["left"]["measured_um"]).all())

    def test_a_client_of_another_wire_version_is_refused(self):
        real = wire.WIRE_VERSION
        try:
            wire.WIRE_VERSION = 99
            with self.assertRaises(microgrip.VersionMismatch) as e:
                microgrip.connect(self.name)
        finally:
            wire.WIRE_VERSION = real
        msg = str(e.exception)
        self.assertIn(f"version {real}", msg)
        self.assertIn("version 99", msg)
        self.assertEqual((e.exception.daemon, e.exception.client), (real, 99))

    def test_no_daemon_is_daemon_not_running(self):
        with self.assertRaises(microgrip.DaemonNotRunning):
            microgrip.connect(f"nobody-{os.getpid()}")


@unittest.skipUnless(BIN_DIR, "MICROGRIP_BIN_DIR (the directory of microgripd) is not set")
class AgainstADeployedDaemon(unittest.TestCase):
    """A daemon in a domain directory (as deployed): the wheel cannot speak its service type,
    and the client says so at once instead of failing as if the daemon hung."""

    def test_a_deployed_gripper_is_refused_with_what_to_use(self):
        root = os.path.join(os.path.dirname(__file__), "..", "..")
        name = f"pyd-{os.getpid()}"
        domain = f"/dev/shm/mg-pydomain-{os.getpid()}"
        os.makedirs(domain, exist_ok=True)
        os.chmod(domain, 0o2770)
        with open(os.path.join(root, "config", "sim.ron")) as f:
            text = f.read()
        marker = '        name: "default",\n'
        self.assertIn(marker, text)
        text = text.replace(
            marker, f'        name: "{name}",\n        domain: Dir("{domain}"),\n', 1
        )
        cfg = os.path.join(domain, "..", f"mg-pydomain-{os.getpid()}.ron")
        with open(cfg, "w") as f:
            f.write(text)
        daemon = subprocess.Popen(
            [os.path.join(BIN_DIR, "microgripd"), "--config", cfg, "--status-interval-s", "60"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        old = os.environ.get("MICROGRIP_DOMAIN")
        os.environ["MICROGRIP_DOMAIN"] = domain
        try:
            start = time.monotonic()
            while not os.path.exists(os.path.join(domain, f"{name}.domain")):
                self.assertIsNone(daemon.poll(), "the daemon exited")
                self.assertLess(time.monotonic() - start, 20, "no domain file")
                time.sleep(0.05)
            with self.assertRaises(microgrip.DomainUnsupported) as e:
                microgrip.connect(name)
            self.assertIn("gripctl or the Rust client", str(e.exception))
            self.assertIn(domain, str(e.exception))
        finally:
            if old is None:
                del os.environ["MICROGRIP_DOMAIN"]
            else:
                os.environ["MICROGRIP_DOMAIN"] = old
            daemon.terminate()
            daemon.wait(10)
            os.remove(cfg)
            subprocess.run(["rm", "-rf", domain])


if __name__ == "__main__":
    unittest.main()
