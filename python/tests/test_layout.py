"""The ctypes mirrors against docs/wire.md (generated from the Rust records): every record's
size, alignment and type name, every field's offset and size, every code and flag."""

import ctypes
import os
import re
import unittest

from microgrip import wire

WIRE_MD = os.path.join(os.path.dirname(__file__), "..", "..", "docs", "wire.md")


def parse():
    with open(WIRE_MD) as f:
        text = f.read()
    records = {}
    for m in re.finditer(
        r"^## `(\w+)` \(type name `([^`]+)`, size (\d+), alignment (\d+)\)\n\n(.*?)(?=\n## |\Z)",
        text,
        re.S | re.M,
    ):
        name, tname, size, align, body = m.groups()
        fields = re.findall(r"^\| `(\w+)` \| (\d+) \| (\d+) \| `[^`]+` \|$", body, re.M)
        records[name] = (tname, int(size), int(align), [(f, int(o), int(s)) for f, o, s in fields])
    codes = {}
    for table in re.finditer(r"^\| ([^|]+?) \| (code|bit value) \|\n\| --- \| ---: \|\n((?:\|.*\|\n)+)", text, re.M):
        title = table.group(1).strip()
        rows = re.findall(r"^\| `([^`]+)` \| (\d+) \|$", table.group(3), re.M)
        codes[title] = {n: int(v) for n, v in rows}
    version = int(re.search(r"Wire version: \*\*(\d+)\*\*", text).group(1))
    return records, codes, version


class Layout(unittest.TestCase):
    def test_every_record_matches(self):
        records, _, _ = parse()
        self.assertEqual(sorted(records), sorted(r.__name__ for r in wire.RECORDS))
        for r in wire.RECORDS:
            tname, size, align, fields = records[r.__name__]
            self.assertEqual(r.type_name(), tname)
            self.assertEqual(ctypes.sizeof(r), size, r.__name__)
            self.assertEqual(ctypes.alignment(r), align, r.__name__)
            mine = [(n, getattr(r, n).offset, getattr(r, n).size) for n, _ in r._fields_]
            self.assertEqual(mine, fields, r.__name__)

    def test_every_code_matches(self):
        _, codes, version = parse()
        self.assertEqual(version, wire.WIRE_VERSION)

        def named(e):
            return {m.wire_name: int(m) for m in e}

        self.assertEqual(codes["mode"], named(wire.Mode))
        self.assertEqual(codes["command kind"], {m.name: int(m) for m in wire.CommandKind})
        self.assertEqual(codes["shaping"], named(wire.Shaping))
        self.assertEqual(codes["fault (`fault_code`; 0 = none)"], named(wire.FaultCode))
        self.assertEqual(codes["rejection reason (`Reply::reason`; 0 = accepted)"], named(wire.Reason))
        self.assertEqual(codes["real-time flag (`State::rt_flags`)"], wire.RT_FLAGS)
        required = codes["required real-time flag (`rt_flags::REQUIRED`: `State::realtime` is 1 when all are set)"]
        self.assertEqual(sum(required.values()), wire.RT_REQUIRED)
        self.assertEqual(codes["arm flag (`ArmSample::flags`)"], wire.ARM_FLAGS)
        self.assertEqual(codes["lifecycle (`State::lifecycle`)"], named(wire.Lifecycle))

    def test_an_unknown_code_is_shown_as_unknown(self):
        self.assertEqual(wire.name_of(wire.Reason, 200, "reason"), "unknown reason 200")
        self.assertEqual(str(wire.Fault(17, 1, 0)), "unknown fault 17 (left)")
        self.assertEqual(str(wire.Fault(1, 2, 0)), "stale-sample (right)")


if __name__ == "__main__":
    unittest.main()
