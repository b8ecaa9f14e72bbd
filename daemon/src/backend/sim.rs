//! The in-process simulated plant as a backend (the default).

use super::{Backend, BackendError};
use microgrip_plant_sim::gripper::{GripperPlant, GripperPlantParams};

pub struct SimBackend {
    plant: GripperPlant,
}

impl SimBackend {
    pub fn new(p: GripperPlantParams) -> Self {
        SimBackend {
            plant: GripperPlant::new(p),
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

    #[inline]
    fn read(&mut self) -> Result<[f64; 2], BackendError> {
        let r = self.plant.read();
        Ok([r[0].adc_v, r[1].adc_v])
    }

    #[inline]
    fn write(&mut self, dac_v: [f64; 2]) -> Result<(), BackendError> {
        self.plant.write(dac_v);
        Ok(())
    }
}
