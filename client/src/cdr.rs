//! The telemetry's ros2msg schemas and their little-endian CDR encoding (issue #20): one
//! form for the MCAP recording (`crate::mcap`) and the live Foxglove channels (`crate::view`),
//! so that a viewer sees the same messages live as in a file.
//!
//! Why ros2msg + CDR: it is what the MCAP project recommends, what ROS 2 tools (`ros2 bag`,
//! `rmw_zenoh`'s users) read as it is, and what Foxglove decodes without a plug-in; the schema
//! is plain text a reader needs no layout for.

use microgrip_wire::{ArmSample, TelemetrySample, arm_flags, mode_name};

/// The schema of `/left` and `/right`.
pub const ARM_SAMPLE_SCHEMA: &str = "\
# One arm of microgripd's control loop at one tick (docs/recording.md).
uint64 tick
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

/// The schema of `/gripper`.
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
";

pub const ARM_SAMPLE_TYPE: &str = "microgrip_msgs/msg/ArmSample";
pub const GRIPPER_SAMPLE_TYPE: &str = "microgrip_msgs/msg/GripperSample";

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

pub fn encode_arm(buf: &mut Vec<u8>, tick: u64, a: &ArmSample) {
    let mut c = Cdr::start(buf);
    c.u64(tick);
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

pub fn encode_gripper(buf: &mut Vec<u8>, s: &TelemetrySample, missed: u64, lost: u64) {
    let mut c = Cdr::start(buf);
    c.u64(s.tick);
    c.u64(s.time_ns);
    c.u32(missed.min(u32::MAX as u64) as u32);
    c.u32(lost.min(u32::MAX as u64) as u32);
    c.string(&mode_name(s.mode));
    c.bool(s.shaping != 0);
    c.string(&s.fault().map_or(String::new(), |f| f.to_string()));
    c.u8(s.fault_arm);
    c.u16(s.fault_code);
    c.i32(s.fault_detail);
    c.f64(s.opening_um);
    c.f64(s.opening_setpoint_um);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_arm_schemas_bools_are_the_wire_flags_in_order() {
        let bools: Vec<&str> = ARM_SAMPLE_SCHEMA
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
        // The last field, opening_setpoint_um, ends the message at an 8-byte boundary.
        assert_eq!(body.len() % 8, 0);
        let opening_at = body.len() - 16;
        assert_eq!(
            f64::from_le_bytes(body[opening_at..opening_at + 8].try_into().unwrap()),
            1.5
        );
    }
}
