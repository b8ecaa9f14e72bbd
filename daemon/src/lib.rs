//! microgripd: the real-time control daemon of the piezo microgripper.

pub mod backend;
