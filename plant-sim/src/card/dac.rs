//! The card's analog outputs as a DAC applies them: every write takes effect at the time it
//! was made, however late the card process gets to it.
//!
//! The host's writes arrive through the register log ([`super::shm::CardShm::write_ao`]); the
//! card process reads them when it wakes and steps its plant through the time since its last
//! wake. A [`DacSchedule`] holds the writes read but not yet reached by the plant's time, in
//! the order they were made, so that each plant step sees the voltage a real converter would
//! have held then.

use super::shm::{AO_LOG, CardShm};

/// One channel's writes not yet applied, oldest first: a ring as long as the register log,
/// so that it holds every write the log can hand over in one wake. Allocated once.
pub struct DacSchedule {
    time_ns: Box<[u64; AO_LOG]>,
    volts: Box<[f64; AO_LOG]>,
    /// Index of the oldest write held.
    first: usize,
    len: usize,
    /// The last write taken from the log (its number; 0 before any).
    consumed: u64,
    /// The voltage the channel holds now (0 V at start).
    value_v: f64,
    /// Writes the log had already dropped when they were read, since the start.
    pub lost: u64,
}

impl DacSchedule {
    /// A channel at 0 V that starts after write number `consumed` of the log (earlier writes
    /// are history).
    pub fn new(consumed: u64) -> DacSchedule {
        DacSchedule {
            time_ns: Box::new([0; AO_LOG]),
            volts: Box::new([0.0; AO_LOG]),
            first: 0,
            len: 0,
            consumed,
            value_v: 0.0,
            lost: 0,
        }
    }

    /// Takes the writes of channel `chan` made since the last call from the register log.
    pub fn take_writes(&mut self, shm: &CardShm, chan: u32) {
        let mut consumed = self.consumed;
        let lost = shm.ao_writes_since(chan, consumed, |n, t, v| {
            consumed = n;
            self.push(t, v);
        });
        self.consumed = consumed;
        self.lost += lost;
    }

    fn push(&mut self, t_ns: u64, v: f64) {
        if self.len == AO_LOG {
            // Only when the plant's time has not reached a whole log of writes: the oldest
            // takes effect at once, as it would have before the newer ones.
            self.value_v = self.volts[self.first];
            self.first = (self.first + 1) % AO_LOG;
            self.len -= 1;
        }
        let k = (self.first + self.len) % AO_LOG;
        self.time_ns[k] = t_ns;
        self.volts[k] = v;
        self.len += 1;
    }

    /// The voltage the channel holds at `t_ns`: every write made up to then applied.
    pub fn value_at(&mut self, t_ns: u64) -> f64 {
        while self.len > 0 && self.time_ns[self.first] <= t_ns {
            self.value_v = self.volts[self.first];
            self.first = (self.first + 1) % AO_LOG;
            self.len -= 1;
        }
        self.value_v
    }

    /// Writes held, not yet reached by the plant's time.
    pub fn pending(&self) -> usize {
        self.len
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::card::shm::{CardMapping, alive_path, shm_path};

    /// A fresh register file of its own, removed after the test.
    struct Registers {
        map: CardMapping,
        device: String,
    }

    impl Registers {
        fn shm(&self) -> &CardShm {
            self.map.shm()
        }
    }

    impl Drop for Registers {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(shm_path(&self.device));
            let _ = std::fs::remove_file(alive_path(&self.device));
        }
    }

    fn registers(tag: &str) -> Registers {
        let device = format!("/dev/comedi-dac-{tag}-{}", std::process::id());
        Registers {
            map: CardMapping::create(&device).unwrap(),
            device,
        }
    }

    #[test]
    fn a_card_that_wakes_20_ms_late_applies_every_write_made_meanwhile_at_its_time() {
        let map = registers("late");
        let shm = map.shm();
        let mut dac = DacSchedule::new(shm.ao[0].head.load(std::sync::atomic::Ordering::Acquire));
        // 20 ms of a 20 kHz loop's writes while the card process did not run: a ramp.
        let period_ns = 50_000u64;
        let t0 = 1_000_000_000u64;
        let writes = 400u64;
        for k in 0..writes {
            shm.write_ao(0, k as f64 * 0.01, 0, t0 + k * period_ns);
        }
        dac.take_writes(shm, 0);
        assert_eq!(dac.lost, 0, "writes lost");
        assert_eq!(dac.pending(), writes as usize);
        // The plant then steps through those 20 ms: at each instant the DAC holds the last
        // write made by then, the first ones included.
        assert_eq!(dac.value_at(t0 - 1), 0.0, "before the first write");
        for k in 0..writes {
            let v = dac.value_at(t0 + k * period_ns + period_ns / 2);
            assert!((v - k as f64 * 0.01).abs() < 1e-12, "write {k}: {v}");
        }
        assert_eq!(dac.pending(), 0);
    }

    #[test]
    fn writes_older_than_the_log_are_counted_as_lost_never_silently_dropped() {
        let map = registers("lost");
        let shm = map.shm();
        let mut dac = DacSchedule::new(0);
        let extra = 10u64;
        for k in 0..AO_LOG as u64 + extra {
            shm.write_ao(1, 1.0, 0, 1000 + k);
        }
        dac.take_writes(shm, 1);
        assert_eq!(dac.lost, extra);
        assert_eq!(dac.pending(), AO_LOG);
        // Read again: nothing new, nothing more lost.
        dac.take_writes(shm, 1);
        assert_eq!((dac.lost, dac.pending()), (extra, AO_LOG));
    }
}
