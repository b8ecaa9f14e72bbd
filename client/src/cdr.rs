//! The telemetry's ros2msg schemas and their little-endian CDR encoding (issue #20): one
//! form for the MCAP recording (`crate::mcap`) and the live Foxglove channels (`crate::view`),
//! so that a viewer sees the same messages live as in a file.
//!
//! Why ros2msg + CDR: it is what the MCAP project recommends, what ROS 2 tools (`ros2 bag`,
//! `rmw_zenoh`'s users) read as it is, and what Foxglove decodes without a plug-in; the schema
//! is plain text a reader needs no layout for.

use microgrip_wire::{ArmSample, Mode, TelemetrySample, arm_flags, mode_name};

/// The schema of `/gripper`, one message per tick: the gripper's fields, then each arm's as
/// a nested `ArmSample` (a viewer plots `/gripper.left.measured_um`). The nested type's
/// definition follows the separator, as `ros2 bag` writes it into MCAP.
///
/// One message a tick rather than a channel per arm: the recorder's cost is per message (the
/// MCAP writer's record, its index entry, the compressor's call), and three messages a tick
/// cost a recording 9.4 % of a core at 20 kHz against the 5 % of issue #20; with one, both
/// arms of a tick also travel together (BENCHMARKS.md, "Recording").
pub const GRIPPER_SAMPLE_SCHEMA: &str = "\
# The whole gripper at one tick of microgripd's control loop (docs/recording.md).
uint64 tick
# CLOCK_MONOTONIC of the tick's wake-up (ns), also the message's log time.
uint64 time_ns
# Periods the loop missed before this tick, and ticks this recording lost before it.
uint32 missed_before
uint32 lost_before
string mode
bool shaping
# The latched fault as microgripd says it, empty when there is none; then its codes.
string fault
uint8 fault_arm
uint16 fault_code
int32 fault_detail
float64 opening_um
float64 opening_setpoint_um
microgrip_msgs/ArmSample left
microgrip_msgs/ArmSample right
================================================================================
MSG: microgrip_msgs/ArmSample
# One arm of the loop at the tick.
float64 setpoint_um
float64 reference_um
float64 measured_um
float64 command_v
float64 feedforward_v
float64 adc_v
float64 dac_v
uint32 flags
bool limited_high
bool limited_low
bool sample_held
bool shaped
bool at_envelope
";

pub const GRIPPER_SAMPLE_TYPE: &str = "microgrip_msgs/msg/GripperSample";
/// The one topic of a recording and of the live Foxglove channels.
pub const GRIPPER_TOPIC: &str = "/gripper";

/// Little-endian CDR (the encapsulation ROS 2 writes), each primitive aligned to its size
/// from the end of the 4-byte encapsulation header.
struct Cdr<'a>(&'a mut Vec<u8>);

impl Cdr<'_> {
    fn start(buf: &mut Vec<u8>) -> Cdr<'_> {
        buf.clear();
        buf.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
        Cdr(buf)
    }

    fn align(&mut self, n: usize) {
        while !(self.0.len() - 4).is_multiple_of(n) {
            self.0.push(0);
        }
    }

    fn u64(&mut self, x: u64) {
        self.align(8);
        self.0.extend_from_slice(&x.to_le_bytes());
    }

    fn f64(&mut self, x: f64) {
        self.align(8);
        self.0.extend_from_slice(&x.to_le_bytes());
    }

    fn u32(&mut self, x: u32) {
        self.align(4);
        self.0.extend_from_slice(&x.to_le_bytes());
    }

    fn i32(&mut self, x: i32) {
        self.align(4);
        self.0.extend_from_slice(&x.to_le_bytes());
    }

    fn u16(&mut self, x: u16) {
        self.align(2);
        self.0.extend_from_slice(&x.to_le_bytes());
    }

    fn u8(&mut self, x: u8) {
        self.0.push(x);
    }

    fn bool(&mut self, x: bool) {
        self.0.push(x as u8);
    }

    /// Length with its terminating NUL, the bytes, the NUL.
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
    }
}

fn encode_arm(c: &mut Cdr<'_>, a: &ArmSample) {
    for x in [
        a.setpoint_um,
        a.reference_um,
        a.measured_um,
        a.command_v,
        a.feedforward_v,
        a.adc_v,
        a.dac_v,
    ] {
        c.f64(x);
    }
    c.u32(a.flags);
    // The schema's bools are `arm_flags::NAMES` in order (checked by a test below).
    for (bit, _) in arm_flags::NAMES {
        c.bool(a.flags & bit != 0);
    }
}

/// One `GripperSample` of tick `s` into `buf` (cleared first), with the periods the loop
/// missed and the ticks the recording lost before it.
pub fn encode_gripper(buf: &mut Vec<u8>, s: &TelemetrySample, missed: u64, lost: u64) {
    let mut c = Cdr::start(buf);
    c.u64(s.tick);
    c.u64(s.time_ns);
    c.u32(missed.min(u32::MAX as u64) as u32);
    c.u32(lost.min(u32::MAX as u64) as u32);
    // A known mode's name without a String a tick.
    match Mode::from_code(s.mode) {
        Some(m) => c.string(m.name()),
        None => c.string(&mode_name(s.mode)),
    }
    c.bool(s.shaping != 0);
    match s.fault() {
        Some(f) => c.string(&f.to_string()),
        None => c.string(""),
    }
    c.u8(s.fault_arm);
    c.u16(s.fault_code);
    c.i32(s.fault_detail);
    c.f64(s.opening_um);
    c.f64(s.opening_setpoint_um);
    encode_arm(&mut c, &s.left);
    encode_arm(&mut c, &s.right);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_arm_schemas_bools_are_the_wire_flags_in_order() {
        let arm = GRIPPER_SAMPLE_SCHEMA
            .split_once("MSG: microgrip_msgs/ArmSample\n")
            .expect("the nested definition")
            .1;
        let bools: Vec<&str> = arm
            .lines()
            .filter_map(|l| l.strip_prefix("bool "))
            .collect();
        let names: Vec<String> = arm_flags::NAMES
            .iter()
            .map(|(_, n)| n.replace('-', "_"))
            .collect();
        assert_eq!(bools, names);
    }

    /// The CDR layout by hand for one gripper message: every field at its aligned offset.
    #[test]
    fn the_gripper_message_is_little_endian_cdr_with_aligned_fields() {
        let s = TelemetrySample {
            tick: 7,
            time_ns: 350_000,
            mode: 2,
            opening_um: 1.5,
            ..TelemetrySample::default()
        };
        let mut s = s;
        s.left.measured_um = 2.5;
        s.right.dac_v = -3.0;
        s.right.flags = arm_flags::SHAPED;
        let mut buf = Vec::new();
        encode_gripper(&mut buf, &s, 2, 3);
        assert_eq!(&buf[..4], &[0, 1, 0, 0]);
        let body = &buf[4..];
        assert_eq!(u64::from_le_bytes(body[0..8].try_into().unwrap()), 7);
        assert_eq!(u64::from_le_bytes(body[8..16].try_into().unwrap()), 350_000);
        assert_eq!(u32::from_le_bytes(body[16..20].try_into().unwrap()), 2);
        assert_eq!(u32::from_le_bytes(body[20..24].try_into().unwrap()), 3);
        let name = mode_name(2);
        let len = u32::from_le_bytes(body[24..28].try_into().unwrap()) as usize;
        assert_eq!(len, name.len() + 1);
        assert_eq!(&body[28..28 + name.len()], name.as_bytes());
        assert_eq!(body[28 + name.len()], 0);
        // shaping, then the empty fault string aligned to 4.
        let at = 28 + len;
        assert_eq!(body[at], 0);
        let fault_len_at = (at + 1).next_multiple_of(4);
        assert_eq!(
            u32::from_le_bytes(body[fault_len_at..fault_len_at + 4].try_into().unwrap()),
            1
        );
        // The arms close the message, each 7 float64, the flags and 5 bools (65 bytes) from
        // an 8-byte boundary: the right one ends it, the left one starts 72 bytes before.
        let f64_at = |at: usize| f64::from_le_bytes(body[at..at + 8].try_into().unwrap());
        let right_at = body.len() - 65;
        assert_eq!(right_at % 8, 0);
        let left_at = right_at - 72;
        assert_eq!(f64_at(left_at + 2 * 8), 2.5, "left measured_um");
        assert_eq!(f64_at(right_at + 6 * 8), -3.0, "right dac_v");
        assert_eq!(
            u32::from_le_bytes(body[right_at + 56..right_at + 60].try_into().unwrap()),
            arm_flags::SHAPED
        );
        let shaped = arm_flags::NAMES
            .iter()
            .position(|(bit, _)| *bit == arm_flags::SHAPED)
            .unwrap();
        assert_eq!(body[right_at + 60 + shaped], 1);
        assert_eq!(body[left_at + 60 + shaped], 0);
        // The gripper's last fields, the opening and its setpoint, just before the left arm.
        assert_eq!(f64_at(left_at - 16), 1.5);
    }
}
