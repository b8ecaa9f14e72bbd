//! The in-process simulated plant as a backend (the default). Its time is the simulation's:
//! each exchange advances the plant by one tick.

use super::{Backend, BackendClock, IoError, IoRanges};
use microgrip_plant_sim::gripper::{GripperPlant, GripperPlantParams};

pub struct SimBackend {
    plant: GripperPlant,
    ranges: IoRanges,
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
        }
    }

    /// The simulated truth (true deflections, opening, contact force), for tests and tools.
    pub fn plant(&self) -> &GripperPlant {
        &self.plant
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

    /// Applies `dac_v` for one tick (the plant advances to the next sampling instant), then
    /// samples the sensors there.
    #[inline]
    fn exchange(&mut self, dac_v: [f64; 2]) -> Result<[f64; 2], IoError> {
        self.plant.write(dac_v);
        let r = self.plant.read();
        Ok([r[0].adc_v, r[1].adc_v])
    }

    fn park(&mut self) -> Result<(), IoError> {
        // The simulated outputs hold until the next exchange; parking sets them to 0 V.
        self.plant.write([0.0, 0.0]);
        Ok(())
    }

    fn close(&mut self) -> Result<(), IoError> {
        self.park()
    }
}
