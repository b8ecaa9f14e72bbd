//! The in-process simulated plant as a backend (the default). Its time is the simulation's:
//! each exchange advances the plant by one tick.

use super::{Backend, BackendClock, IoError, IoRanges};
use microgrip_plant_sim::gripper::{GripperPlant, GripperPlantParams};

pub struct SimBackend {
    plant: GripperPlant,
    ranges: IoRanges,
    /// The outputs as last written (a card holds them between exchanges).
    written_dac_v: [f64; 2],
}

impl SimBackend {
    pub fn open(p: &GripperPlantParams) -> Self {
        let r = |c: &microgrip_plant_sim::arm::Converter| (-c.range_v, c.range_v);
        SimBackend {
            plant: GripperPlant::new(*p),
            ranges: IoRanges {
                input_v: [r(&p.arms[0].adc), r(&p.arms[1].adc)],
                output_v: [r(&p.arms[0].dac), r(&p.arms[1].dac)],
            },
            written_dac_v: [0.0; 2],
        }
    }

    /// The simulated truth (true deflections, opening, contact force), for tests and tools.
    pub fn plant(&self) -> &GripperPlant {
        &self.plant
    }

    /// A stalled loop, for tests and tools: the plant goes on for `ticks` periods with the
    /// outputs as last written, as a card's converters do while nobody exchanges.
    pub fn hold_outputs(&mut self, ticks: u64) {
        for _ in 0..ticks {
            self.plant.write(self.written_dac_v);
        }
    }
}

impl Backend for SimBackend {
    fn name(&self) -> &'static str {
        "sim"
    }

    fn clock(&self) -> BackendClock {
        BackendClock::Simulated
    }

    fn ranges(&self) -> IoRanges {
        self.ranges
    }

    /// Samples the sensors at this tick's instant, then applies `dac_v` until the next one
    /// (`GripperPlant::exchange`): a card's timing, so the simulated loop has the delay the
    /// design assumes. (Applying first and sampling after made it a tick faster than any card:
    /// the feedforward's reference then lagged the plant and the integral wound up against it.)
    #[inline]
    fn exchange(&mut self, dac_v: [f64; 2]) -> Result<[f64; 2], IoError> {
        let r = self.plant.exchange(dac_v);
        self.written_dac_v = dac_v;
        Ok([r[0].adc_v, r[1].adc_v])
    }

    fn park(&mut self) -> Result<(), IoError> {
        // The simulated outputs hold until the next exchange; parking sets them to 0 V.
        self.written_dac_v = [0.0; 2];
        self.plant.write([0.0, 0.0]);
        Ok(())
    }

    fn close(&mut self) -> Result<(), IoError> {
        self.park()
    }
}
